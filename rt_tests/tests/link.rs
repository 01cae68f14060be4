//! `apprentice-link` between two buses on this host (two iceoryx2 prefixes
//! stand for two hosts; the namespaces test of issue 22 is not built yet),
//! over a Zenoh session on loopback with multicast scouting off.

use std::time::{Duration, Instant};

use apprentice_link::stage;
use apprentice_rt_tests::*;
use shm_schemas::{
    CommandKind, CommandRequest, CommandResponse, DaemonMode, ErrorCode, JointCommandMode,
    JointState, MotionState, PosePath, services,
};

/// A TCP port on loopback nothing listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn link_args(prefix: &str, role: &str, endpoint_flag: &str, endpoint: &str) -> Vec<String> {
    [
        "--role",
        role,
        "--bus-prefix",
        prefix,
        endpoint_flag,
        endpoint,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn start_link(prefix: &str, role: &str, endpoint_flag: &str, endpoint: &str) -> Proc {
    Proc::start(
        "apprentice-link",
        &link_args(prefix, role, endpoint_flag, endpoint),
    )
}

/// As [`start_link`], returning once the link's session and routes exist.
fn start_link_ready(prefix: &str, role: &str, endpoint_flag: &str, endpoint: &str) -> Proc {
    let ready = std::env::temp_dir().join(format!("{prefix}{role}.ready"));
    let _ = std::fs::remove_file(&ready);
    let mut args = link_args(prefix, role, endpoint_flag, endpoint);
    args.extend(["--ready-file".to_string(), ready.display().to_string()]);
    let p = Proc::start("apprentice-link", &args);
    let start = Instant::now();
    while !ready.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "{role} link not ready"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = std::fs::remove_file(&ready);
    p
}

fn kind(kind: CommandKind) -> CommandRequest {
    CommandRequest {
        kind: kind as u32,
        ..CommandRequest::default()
    }
}

/// Sends `req` from `probe` until the link has a clock estimate of its
/// peer (the first heartbeat round trip): `LinkDown` until then.
fn request_when_linked(probe: &mut Probe, req: CommandRequest) -> CommandResponse {
    let start = Instant::now();
    loop {
        let r = probe.request(req);
        if r.error != ErrorCode::LinkDown as u32 {
            return r;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "LinkDown for 20 s: {r:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Whether the last two joint commands are equal: the arm at rest.
fn at_rest(commands: &[shm_schemas::JointCommand]) -> bool {
    commands.len() >= 2 && {
        let (x, y) = (commands[commands.len() - 2], commands[commands.len() - 1]);
        x.q_rad == y.q_rad
    }
}

/// Commands from the remote host: B's link is the command server of B's
/// bus and forwards each request to A's daemon (a Zenoh query, answered
/// through A's link as a local client). Without the robot's link they fail
/// at once with `LinkDown`; linked, a remote request gets the daemon's own
/// checks (a request stamped 2 s ago is `StaleRequest`: its stamp was
/// translated into A's clock) and moves the arm. When B's link freezes
/// mid-move (SIGSTOP: no heartbeats, a lost link) A's link holds the arm
/// on its behalf; nothing moves until B, linked again, says `resume`.
#[test]
fn remote_commands_pass_the_daemons_checks_and_a_lost_link_holds_the_arm() {
    let a = unique_prefix("linkca");
    let b = unique_prefix("linkcb");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let link_b = start_link_ready(&b, "remote", "--connect", &endpoint);
    let mut on_b = Probe::new(&b);
    let r = on_b.request(kind(CommandKind::Resume));
    assert_eq!(r.error, ErrorCode::LinkDown as u32, "{r:?}");
    assert_eq!(r.detail_value, -1.0, "no heartbeat ever: {r:?}");

    let cfg = config_file(&a, 50);
    let _daemon = start_daemon(&a, &["--config", cfg.to_str().unwrap()]);
    let _servo = start_servo(&a, &[]);
    let mut on_a = Probe::new(&a);
    on_a.wait_ready();
    let _link_a = start_link_ready(&a, "robot", "--listen", &endpoint);
    on_b.wait_ready();

    // The daemon's checks, across the link.
    let mut stale = kind(CommandKind::Resume);
    stale.seq = 1_000;
    let r = loop {
        stale.seq += 1;
        stale.stamp_ns = apprentice_daemon::rt::monotonic_ns() - 2_000_000_000;
        let r = on_b.request_as_is(stale);
        if r.error != ErrorCode::LinkDown as u32 {
            break r;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(r.error, ErrorCode::StaleRequest as u32, "{r:?}");
    assert!(
        (2.0..2.5).contains(&r.detail_value),
        "age of a 2 s old remote request, s: {r:?}"
    );
    assert_eq!(r.request_seq, stale.seq, "the response names B's seq");
    let r = request_when_linked(&mut on_b, slow_move_request([0.4, 0.0, 2.0]));
    assert_eq!(r.error, ErrorCode::OutsideWorkspace as u32, "{r:?}");

    // A remote move, under way on A.
    let r = request_when_linked(&mut on_b, slow_move_request([0.45, 0.25, 0.35]));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    let id = r.motion_id;
    on_a.wait_status("remote motion under way", Duration::from_secs(20), |s| {
        s.motion_id == id && s.motion_state == MotionState::Moving as u32
    });
    on_a.watch(Duration::from_millis(300));

    // B's link freezes: A's link hears no heartbeat and holds.
    link_b.signal(libc::SIGSTOP);
    let frozen = Instant::now();
    let held = on_a.wait_status("hold after the lost link", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    eprintln!(
        "lost link: hold {} ms after the freeze (peer.timeout_ms 500)",
        frozen.elapsed().as_millis()
    );
    assert_eq!(held.motion_id, id);
    assert_ne!(held.motion_state, MotionState::Arrived as u32, "{held:?}");
    // The stop kept the limits, and the arm stays still.
    let limits = apprentice_daemon::robot::RobotModel::builtin("panda")
        .unwrap()
        .limits;
    check_command_steps(
        &on_a.commands,
        &limits.velocity_rad_s.as_slice()[..7],
        8.0,
        0.004,
    )
    .unwrap();
    let start = Instant::now();
    while !at_rest(&on_a.commands) {
        assert!(start.elapsed() < Duration::from_secs(5), "not at rest");
        on_a.watch(Duration::from_millis(20));
    }
    on_a.commands.clear();
    on_a.watch(Duration::from_millis(500));
    let first = on_a.commands.first().copied().expect("commands while held");
    for c in &on_a.commands {
        assert_eq!(c.mode, JointCommandMode::Hold as u32);
        assert_eq!(
            c.q_rad, first.q_rad,
            "the arm moved while the link was lost"
        );
    }

    // B's link back: a move is refused (on hold) until B resumes.
    link_b.signal(libc::SIGCONT);
    let r = request_when_linked(&mut on_b, slow_move_request([0.45, -0.25, 0.35]));
    assert_eq!(r.error, ErrorCode::OnHold as u32, "{r:?}");
    let r = request_when_linked(&mut on_b, kind(CommandKind::Resume));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    let r = request_when_linked(&mut on_b, slow_move_request([0.45, -0.25, 0.35]));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    let id = r.motion_id;
    on_a.wait_status(
        "the remote move after the resume",
        Duration::from_secs(20),
        |s| s.motion_id == id && s.motion_state == MotionState::Moving as u32,
    );
    let r = request_when_linked(&mut on_b, kind(CommandKind::Hold));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
}

/// Host A runs the daemon, the servo and the robot's link; host B only
/// the remote link. B sees the daemon's status and the servo's joint
/// states; a writer on B that pushes joint states into the joint state's
/// stage (what the tunnel carries) never reaches A's joint state, which
/// goes out only.
#[test]
fn the_link_carries_the_robots_state_out_and_no_joint_state_back() {
    let a = unique_prefix("linka");
    let b = unique_prefix("linkb");
    let cfg = config_file(&a, 50);
    let _daemon = start_daemon(&a, &["--config", cfg.to_str().unwrap()]);
    let _servo = start_servo(&a, &[]);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _link_a = start_link(&a, "robot", "--listen", &endpoint);
    let _link_b = start_link(&b, "remote", "--connect", &endpoint);

    let mut on_a = Probe::new(&a);
    on_a.wait_ready();
    let mut on_b = Probe::new(&b);
    // Through the link: the daemon's status, fresh (one clock on this host).
    let st = on_b.wait_ready();
    assert_eq!(st.ik_step_allocations, 0);
    let start = Instant::now();
    while on_b.last_state.is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no joint state on B"
        );
        on_b.watch(Duration::from_millis(20));
    }
    on_a.watch(Duration::from_millis(50));
    let (qa, qb) = (on_a.last_state.unwrap(), on_b.last_state.unwrap());
    for (x, y) in qa.q_rad.iter().zip(qb.q_rad.iter()) {
        assert!((x - y).abs() < 1e-3, "A {:?} B {:?}", qa.q_rad, qb.q_rad);
    }

    // A writer on B's stage of the joint state.
    let bus_b = services::bus_config(Some(&b)).unwrap();
    let node_b = services::node::<apprentice_link::Bus>("rt-rogue", &bus_b).unwrap();
    let rogue = stage::<JointState>(&node_b, services::JOINT_STATE)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let fake = JointState {
        q_rad: [1.234; shm_schemas::MAX_JOINTS],
        ..qb
    };
    // A's stage of the joint state, where the tunnel delivers what B's
    // stage gets: the fake arrives there, so the tunnel carries it, and
    // only the link's one-way copy keeps it from A's joint state.
    let bus_a = services::bus_config(Some(&a)).unwrap();
    let node_a = services::node::<apprentice_link::Bus>("rt-stage-reader", &bus_a).unwrap();
    let stage_a = stage::<JointState>(&node_a, services::JOINT_STATE)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut fakes_on_a_stage = 0;
    let watch_start = Instant::now();
    while watch_start.elapsed() < Duration::from_secs(2) {
        rogue.send_copy(fake).unwrap();
        on_a.watch(Duration::from_millis(10));
        if let Some(s) = on_a.last_state {
            assert_ne!(s.q_rad, fake.q_rad, "a joint state written on B reached A");
        }
        while let Ok(Some(s)) = stage_a.receive() {
            fakes_on_a_stage += usize::from(s.q_rad == fake.q_rad);
        }
    }
    assert!(fakes_on_a_stage > 0, "the fake never crossed the tunnel");
    assert!(
        on_a.last_state.is_some_and(|s| s.stamp_ns > qa.stamp_ns),
        "A's own joint states went on"
    );
}

/// The other way: a path published on B's bus arrives on A's, as written
/// (the daemon then checks it as any local peer's), and A's own writer of
/// an incoming service is the link (its one local writer). B's link starts
/// first and connects once A's listens.
#[test]
fn a_path_published_on_the_remote_bus_arrives_on_the_robots() {
    let a = unique_prefix("linkpa");
    let b = unique_prefix("linkpb");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _link_b = start_link(&b, "remote", "--connect", &endpoint);
    std::thread::sleep(Duration::from_millis(1500));
    let _link_a = start_link(&a, "robot", "--listen", &endpoint);
    let node_a = services::node::<apprentice_link::Bus>(
        "rt-path-reader",
        &services::bus_config(Some(&a)).unwrap(),
    )
    .unwrap();
    let node_b = services::node::<apprentice_link::Bus>(
        "rt-path-writer",
        &services::bus_config(Some(&b)).unwrap(),
    )
    .unwrap();
    let reader = services::pose_path(&node_a)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let writer = services::pose_path(&node_b)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let path = PosePath {
        path_id: 42,
        dt_ns: 20_000_000,
        pose_count: 2,
        ..PosePath::default()
    };
    let start = Instant::now();
    let got = loop {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no path arrived on A"
        );
        writer.send_copy(path).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        if let Ok(Some(p)) = reader.receive() {
            break *p;
        }
    };
    assert_eq!(got, path);
}

/// Bad input ends in exit code 2 and a message naming what and where: an
/// endpoint that is not one, a file naming a service the link does not
/// carry, a port already taken.
#[test]
fn bad_link_arguments_and_files_are_refused_with_the_reason() {
    let prefix = unique_prefix("linkbad");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(binary("apprentice-link"))
            .args(["--bus-prefix", &prefix, "--duration", "2"])
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["--listen", "nonsense"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("zenoh.listen = nonsense"), "{err}");

    let file = std::env::temp_dir().join(format!("{prefix}link.toml"));
    std::fs::write(
        &file,
        "[zenoh]\nmode = \"peer\"\n[services]\nout = [\"apprentice/joint_command\"]\n",
    )
    .unwrap();
    let (code, err) = run(&["--config", file.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(file.to_str().unwrap()) && err.contains("services.out"),
        "{err}"
    );

    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let (code, err) = run(&["--listen", &format!("tcp/127.0.0.1:{port}")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("Address already in use"), "{err}");
    let _ = std::fs::remove_file(file);
}

/// Camera frames cross (configured: the defaults leave the camera out):
/// on B each frame has A's pixels byte for byte and A's header, its stamps
/// translated into B's clock (one clock on this host: never later than
/// A's, and within the bound's slack, one round trip).
#[test]
fn camera_frames_cross_with_every_pixel_and_their_header() {
    let a = unique_prefix("linkcama");
    let b = unique_prefix("linkcamb");
    let port = free_port();
    let robot = temp_file(
        &a,
        "link.toml",
        &format!(
            "[zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\n\
             [services]\nout = [\"apprentice/camera/top\"]\n"
        ),
    );
    let remote = temp_file(
        &b,
        "link.toml",
        &format!(
            "[zenoh]\nmode = \"peer\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\n\
             [services]\nin = [\"apprentice/camera/top\"]\n"
        ),
    );
    let _world = start_world(&a, &["--camera-sync", "free", "--camera-hz", "30"]);
    let link = |prefix: &str, cfg: &std::path::Path| {
        let args: Vec<String> = ["--bus-prefix", prefix, "--config", cfg.to_str().unwrap()]
            .iter()
            .map(|s| s.to_string())
            .collect();
        Proc::start("apprentice-link", &args)
    };
    let _link_a = link(&a, &robot);
    let _link_b = link(&b, &remote);
    let open = |prefix: &str, name: &str| {
        let node = services::node::<apprentice_link::Bus>(
            name,
            &services::bus_config(Some(prefix)).unwrap(),
        )
        .unwrap();
        let sub = services::camera_top(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        (node, sub)
    };
    let (_na, on_a) = open(&a, "rt-camera-a");
    let (_nb, on_b) = open(&b, "rt-camera-b");
    let mut sent = std::collections::HashMap::new();
    let (mut matched, mut frame_bytes) = (0, 0);
    let start = Instant::now();
    while matched < 10 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{matched} frames matched in 30 s ({} seen on A)",
            sent.len()
        );
        while let Ok(Some(f)) = on_a.receive() {
            sent.insert(
                f.user_header().seq,
                (*f.user_header(), f.payload().to_vec()),
            );
        }
        while let Ok(Some(f)) = on_b.receive() {
            let h = *f.user_header();
            let Some((ha, pixels)) = sent.get(&h.seq) else {
                continue;
            };
            assert_eq!(f.payload(), &pixels[..], "frame {}: pixels differ", h.seq);
            assert_eq!(
                (h.width_px, h.height_px, h.stride_bytes, h.encoding),
                (ha.width_px, ha.height_px, ha.stride_bytes, ha.encoding)
            );
            assert_eq!(h.base_p_camera_m, ha.base_p_camera_m);
            for (b_ns, a_ns) in [(h.stamp_ns, ha.stamp_ns), (h.publish_ns, ha.publish_ns)] {
                assert!(
                    b_ns <= a_ns && a_ns - b_ns < 100_000_000,
                    "frame {}: stamp {b_ns} on B, {a_ns} on A",
                    h.seq
                );
            }
            frame_bytes = pixels.len();
            matched += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(frame_bytes, 320 * 240 * 3);
}
