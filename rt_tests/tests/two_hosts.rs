//! Two hosts on one machine: two network namespaces joined by a veth pair,
//! each with its own mount namespace whose /dev/shm and /tmp/iceoryx2 are
//! fresh tmpfs (so each has its own iceoryx2 domain: nothing is shared but
//! the veth). Host A runs the daemon, the servo and the robot's link; host
//! B the remote link and the clients. B moves the arm, pushes a model and
//! records; then the veth goes down in the middle of a remote move: A's
//! link holds the arm, and only B's `resume`, after the link is back,
//! moves it again.
//!
//! Needs root (CI has it) and `ip`, `unshare`, `nsenter`; where any is
//! missing the test says so and passes without running. Traffic goes only
//! over the veth inside the namespaces the test made (10.213.x.0/24) and
//! the namespaces' loopback; multicast scouting is off in the links.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use apprentice_rt_tests::*;

/// Runs `cmd args`, returning whether it succeeded and its stderr.
fn run(cmd: &str, args: &[&str]) -> Result<(), String> {
    match Command::new(cmd).args(args).output() {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "{cmd} {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("{cmd}: {e}")),
    }
}

/// The two network namespaces and the veth between them; removed on drop.
struct Net {
    ns: [String; 2],
    veth: [String; 2],
    addr: [String; 2],
}

impl Net {
    /// Creates them, or says why it cannot.
    fn create() -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".to_string());
        }
        for tool in ["ip", "unshare", "nsenter"] {
            if Command::new(tool).arg("--version").output().is_err() {
                return Err(format!("`{tool}` is not installed"));
            }
        }
        let id = std::process::id();
        let subnet = id % 250 + 1;
        let net = Self {
            ns: [format!("apx{id}a"), format!("apx{id}b")],
            veth: [format!("apx{id}va"), format!("apx{id}vb")],
            addr: [format!("10.213.{subnet}.1"), format!("10.213.{subnet}.2")],
        };
        // From here on, Drop removes whatever was made.
        for ns in &net.ns {
            run("ip", &["netns", "add", ns])?;
        }
        run(
            "ip",
            &[
                "link",
                "add",
                &net.veth[0],
                "type",
                "veth",
                "peer",
                "name",
                &net.veth[1],
            ],
        )?;
        for i in 0..2 {
            let (ns, veth) = (&net.ns[i], &net.veth[i]);
            run("ip", &["link", "set", veth, "netns", ns])?;
            run(
                "ip",
                &[
                    "-n",
                    ns,
                    "addr",
                    "add",
                    &format!("{}/24", net.addr[i]),
                    "dev",
                    veth,
                ],
            )?;
            run("ip", &["-n", ns, "link", "set", veth, "up"])?;
            run("ip", &["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(net)
    }

    /// Sets A's end of the veth down (`false`) or up.
    fn set_link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        run(
            "ip",
            &["-n", &self.ns[0], "link", "set", &self.veth[0], state],
        )
        .unwrap();
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end in it, and the pair.
        for ns in &self.ns {
            let _ = run("ip", &["netns", "del", ns]);
        }
    }
}

/// A host: a process that holds a mount namespace (inside a network
/// namespace) with its own /dev/shm and /tmp/iceoryx2; every process of
/// the host is started in its namespaces with `nsenter`.
struct Host {
    holder: Child,
}

impl Host {
    fn open(netns: &str) -> Self {
        let mut holder = Command::new("ip")
            .args([
                "netns",
                "exec",
                netns,
                "unshare",
                "--mount",
                "--propagation",
                "private",
            ])
            .args([
                "sh",
                "-c",
                "mount -t tmpfs tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && \
                 mount -t tmpfs tmpfs /tmp/iceoryx2 && echo up && exec sleep 3600",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the namespace holder");
        let mut line = String::new();
        let stdout = holder.stdout.take().expect("holder stdout");
        BufReader::new(stdout).read_line(&mut line).unwrap();
        assert_eq!(line.trim(), "up", "the holder of {netns} did not start");
        Self { holder }
    }

    /// The workspace binary `binary_name` with `args` in this host's
    /// namespaces.
    fn command(&self, binary_name: &str, args: &[&str]) -> Command {
        self.program(&binary(binary_name).display().to_string(), args)
    }

    /// `program args` (found on PATH) in this host's namespaces.
    fn program(&self, program: &str, args: &[&str]) -> Command {
        let pid = self.holder.id().to_string();
        let mut c = Command::new("nsenter");
        c.args(["-t", &pid, "-m", "-n", "--"])
            .arg(program)
            .args(args)
            .env_remove("APPRENTICE_BUS_PREFIX");
        c
    }

    fn start(&self, name: &'static str, args: &[&str]) -> Proc {
        Proc::spawn(name, self.command(name, args))
    }

    /// The CLI, to completion.
    fn cli(&self, args: &[&str]) -> Output {
        self.command("apprentice", args)
            .stdin(Stdio::null())
            .output()
            .expect("run apprentice")
    }

    /// The CLI with `--json`: exit code and its one JSON object.
    fn cli_json(&self, args: &[&str]) -> (Option<i32>, serde_json::Value) {
        let mut a = args.to_vec();
        a.push("--json");
        let out = self.cli(&a);
        let stdout = String::from_utf8_lossy(&out.stdout);
        let v = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
            panic!(
                "apprentice {args:?} did not print one JSON object ({e}): stdout {stdout:?}, \
                 stderr {:?}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        (out.status.code(), v)
    }

    /// Polls `apprentice status --json` until `pred` holds; panics with
    /// `what` after `timeout` (a hang guard).
    fn wait_status(
        &self,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let start = Instant::now();
        loop {
            // No daemon (yet, or not reachable): no JSON, the reason on stderr.
            let out = self.cli(&["status", "--json"]);
            let v = serde_json::from_slice::<serde_json::Value>(&out.stdout);
            if let Ok(v) = &v
                && out.status.success()
                && pred(v)
            {
                return v.clone();
            }
            assert!(
                start.elapsed() < timeout,
                "timed out waiting for {what}; last status: {out:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        let _ = self.holder.kill();
        let _ = self.holder.wait();
    }
}

/// A move from B, retried while it fails with `LinkDown` (the links'
/// first heartbeat round trip, or the link coming back).
fn move_from_b(b: &Host, xyz: &str, speed: &str) -> (Option<i32>, serde_json::Value) {
    let start = Instant::now();
    loop {
        let (code, v) = b.cli_json(&["move", "--xyz", xyz, "--speed", speed]);
        if v["error"] != "link_down" {
            return (code, v);
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "LinkDown for 30 s: {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `apprentice <kind>` (hold, resume) from B, retried while `LinkDown`.
fn simple_from_b(b: &Host, kind: &str) -> Output {
    let start = Instant::now();
    loop {
        let out = b.cli(&[kind]);
        if !String::from_utf8_lossy(&out.stderr).contains("link_down") {
            return out;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "LinkDown for 30 s: {out:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Runs clients/python/examples/zenoh_joint_states.py on `b` against
/// `endpoint` and compares what it decoded with A's status. Skipped, with
/// a message, where `python3` has no eclipse-zenoh (.ci/run installs it).
fn zenoh_python_reads_joint_states(a: &Host, b: &Host, endpoint: &str) {
    let probe = Command::new("python3")
        .args(["-c", "import zenoh"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!(
            "SKIPPED the eclipse-zenoh check: python3 has no `zenoh` (pip install \
             eclipse-zenoh==1.10.2)"
        );
        return;
    }
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../clients/python/examples/zenoh_joint_states.py"
    );
    let out = b
        .program(
            "python3",
            &[
                script,
                "--connect",
                endpoint,
                "--count",
                "50",
                "--timeout",
                "30",
            ],
        )
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let states: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(states.len(), 50, "{out:?}");
    let seqs: Vec<u64> = states.iter().map(|s| s["seq"].as_u64().unwrap()).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "seq not increasing: {seqs:?}"
    );
    // The arm at rest: the decoded joints are A's measured ones.
    let on_a = a.cli_json(&["status"]).1;
    let measured = on_a["q_measured_rad"].as_array().unwrap();
    let last = &states[states.len() - 1];
    assert_eq!(last["joint_count"], 7, "{last}");
    let q = last["q_rad"].as_array().unwrap();
    assert_eq!(q.len(), measured.len(), "{last} vs {on_a}");
    for (x, y) in q.iter().zip(measured) {
        let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
        assert!(
            (x - y).abs() < 1e-6,
            "decoded {q:?}, A measures {measured:?}"
        );
    }
    eprintln!("eclipse-zenoh on B decoded 50 joint states: {last}");
}

#[test]
fn a_remote_host_moves_the_arm_over_a_veth_and_a_cut_link_holds_it() {
    let net = match Net::create() {
        Ok(n) => n,
        Err(why) => {
            eprintln!("SKIPPED: two network namespaces cannot be made here: {why}");
            return;
        }
    };
    let (a, b) = (Host::open(&net.ns[0]), Host::open(&net.ns[1]));
    let endpoint = format!("tcp/{}:7447", net.addr[0]);
    let cfg = config_file(&unique_prefix("twohosts"), 50);
    let _daemon = a.start("apprentice-daemon", &["--config", cfg.to_str().unwrap()]);
    let _servo = a.start(
        "apprentice-sim-servo",
        &["--fifo-priority", "70", "--cpu-affinity", "1"],
    );
    let _link_a = a.start(
        "apprentice-link",
        &["--role", "robot", "--listen", &endpoint],
    );
    let _link_b = b.start(
        "apprentice-link",
        &["--role", "remote", "--connect", &endpoint],
    );

    // The daemon's status reaches B, fresh in B's clock.
    let ready = |v: &serde_json::Value| v["mode"] != "starting";
    a.wait_status("the daemon ready on A", Duration::from_secs(30), ready);
    b.wait_status("A's status on B", Duration::from_secs(30), ready);

    // The independent check: a Python Zenoh peer on B (eclipse-zenoh from
    // PyPI, nothing of ours) decodes the joint states from the layout in
    // docs/SCHEMAS.md, straight off A's link.
    zenoh_python_reads_joint_states(&a, &b, &endpoint);

    // B moves the arm.
    let (code, v) = move_from_b(&b, "0.45,0.2,0.4", "0.1");
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["arrived"], true, "{v}");

    // B pushes a task model: it crosses, and A's daemon adopts it.
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../clients/cli/models/pick_place.toml"
    );
    let (code, v) = b.cli_json(&["model", "push", model, "--id", "next"]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["outcome"], "adopted", "{v}");
    let on_a = a.cli_json(&["status"]).1;
    assert_eq!(on_a["model_id"], v["model_id"], "A's daemon: {on_a}");

    // B's monitor sees A's loops; B's recorder records A's joint states
    // and statuses from B's bus.
    let (code, v) = b.cli_json(&["monitor", "--once"]);
    assert_eq!(code, Some(0), "{v}");
    let file = std::env::temp_dir().join(format!("twohosts{}.mcap", std::process::id()));
    let out = b.cli(&[
        "record",
        "-o",
        file.to_str().unwrap(),
        "--force",
        "--services",
        "joint_state",
        "status",
        "--duration",
        "2",
    ]);
    assert!(out.status.success(), "{out:?}");
    let bytes = std::fs::read(&file).unwrap();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    eprintln!("B's recording of 2 s: {counts:?}");
    let count = |topic: &str| counts.get(topic).copied().unwrap_or(0);
    assert!(count("/apprentice/joint_state") > 250, "{counts:?}");
    // The status comes at 10 Hz.
    assert!(count("/apprentice/status") >= 10, "{counts:?}");
    let _ = std::fs::remove_file(&file);

    // A remote move under way, and the link cut in its middle.
    let mut moving = b
        .command(
            "apprentice",
            &[
                "move",
                "--xyz",
                "0.45,-0.25,0.35",
                "--speed",
                "0.06",
                "--json",
            ],
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let st = a.wait_status("the remote move under way", Duration::from_secs(20), |v| {
        v["motion_state"] == "moving"
    });
    let id = st["motion_id"].clone();
    std::thread::sleep(Duration::from_millis(500));
    net.set_link(false);
    let cut = Instant::now();
    let held = a.wait_status("the hold after the cut", Duration::from_secs(10), |v| {
        v["mode"] == "hold"
    });
    let hold_ms = cut.elapsed().as_millis();
    eprintln!("cut link: A holds {hold_ms} ms after `ip link set down` (peer.timeout_ms 500)");
    assert_eq!(held["motion_id"], id, "{held}");
    assert_ne!(held["motion_state"], "arrived", "{held}");
    let _ = moving.kill();
    let _ = moving.wait();

    // While cut: B's commands fail with LinkDown; A has stopped (the
    // stop takes under 0.1 s at this speed) and stays still.
    std::thread::sleep(Duration::from_millis(300));
    let before = a.cli_json(&["status"]).1;
    let out = b.cli(&["resume"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("link_down"),
        "{out:?}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let after = a.cli_json(&["status"]).1;
    assert_eq!(after["mode"], "hold", "{after}");
    assert_eq!(
        before["q_command_rad"], after["q_command_rad"],
        "the arm moved while the link was cut"
    );

    // The link back: held until B says resume, then B moves the arm again.
    net.set_link(true);
    let (code, v) = move_from_b(&b, "0.45,0.2,0.4", "0.1");
    assert_ne!(code, Some(0), "a move while held: {v}");
    assert_eq!(v["error"], "on_hold", "{v}");
    let out = simple_from_b(&b, "resume");
    assert!(out.status.success(), "{out:?}");
    let (code, v) = move_from_b(&b, "0.45,0.2,0.4", "0.1");
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["arrived"], true, "{v}");
}
