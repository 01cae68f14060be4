//! Starts the real `apprentice-sim-servo` binary on its own bus prefix and
//! talks to it over iceoryx2, as the daemon does.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::{JointCommand, JointCommandMode, JointState, joint_state_flags, services};

/// The documented default start of the Panda.
const PANDA_HOME: [f64; 7] = apprentice_daemon::robot::PANDA_READY_RAD;

/// The servo process; killed on drop if a test fails before stopping it.
struct ServoProcess {
    child: Child,
    stderr: Arc<Mutex<String>>,
}

impl ServoProcess {
    fn start(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_apprentice-sim-servo"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start apprentice-sim-servo");
        let stderr = Arc::new(Mutex::new(String::new()));
        let pipe = child.stderr.take().unwrap();
        let sink = stderr.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                let mut s = sink.lock().unwrap();
                s.push_str(&line);
                s.push('\n');
            }
        });
        Self { child, stderr }
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// Sends SIGTERM and waits (up to 10 s) for the exit.
    fn terminate(mut self) -> (ExitStatus, String) {
        // SAFETY: plain syscall on our own child's pid.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        assert_eq!(rc, 0);
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // Let the reader thread catch the last lines.
                std::thread::sleep(Duration::from_millis(50));
                return (status, self.stderr());
            }
            assert!(
                Instant::now() < deadline,
                "no exit 10 s after SIGTERM:\n{}",
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for ServoProcess {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The daemon's side of the bus.
struct Peer {
    _node: Node<ipc::Service>,
    states: Subscriber<ipc::Service, JointState, ()>,
    commands: Publisher<ipc::Service, JointCommand, ()>,
    seq: u64,
    /// Newest state seen: commands say they were computed from it.
    last_state_stamp_ns: std::cell::Cell<u64>,
}

impl Peer {
    fn new(prefix: &str) -> Self {
        let config = services::bus_config(Some(prefix)).unwrap();
        let node = services::node::<ipc::Service>("sim-servo-test", &config).unwrap();
        let states = services::joint_state(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let commands = services::joint_command(&node)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            states,
            commands,
            seq: 0,
            last_state_stamp_ns: std::cell::Cell::new(0),
        }
    }

    /// All states received since the last call, oldest first.
    fn drain(&self) -> Vec<JointState> {
        let mut out = Vec::new();
        while let Some(s) = self.states.receive().unwrap() {
            self.last_state_stamp_ns.set(s.stamp_ns);
            out.push(*s);
        }
        out
    }

    /// Waits up to `timeout` for a state matching `pred`.
    fn wait_for(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&JointState) -> bool,
    ) -> Option<JointState> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.drain().into_iter().find(|s| pred(s)) {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        None
    }

    fn send(&mut self, q: &[f64], qd_ff: &[f64]) {
        self.send_computed_from(self.last_state_stamp_ns.get(), q, qd_ff);
    }

    /// Sends a command that says it was computed from the state stamped
    /// `source_state_stamp_ns`.
    fn send_computed_from(&mut self, source_state_stamp_ns: u64, q: &[f64], qd_ff: &[f64]) {
        self.seq += 1;
        let mut c = JointCommand {
            stamp_ns: monotonic_ns(),
            seq: self.seq,
            joint_count: q.len() as u32,
            mode: JointCommandMode::Position as u32,
            source_state_stamp_ns,
            ..JointCommand::default()
        };
        c.q_rad[..q.len()].copy_from_slice(q);
        c.qd_ff_rad_s[..qd_ff.len()].copy_from_slice(qd_ff);
        let sample = self.commands.loan_uninit().unwrap();
        sample.write_payload(c).send().unwrap();
    }
}

fn prefix(test: &str) -> String {
    format!("test_servo_{}_{test}_", std::process::id())
}

#[test]
fn servo_process_follows_joint_commands_and_exits_cleanly_on_sigterm() {
    let prefix = prefix("follow");
    let mut peer = Peer::new(&prefix);
    let servo = ServoProcess::start(&["--robot", "panda", "--bus-prefix", &prefix]);

    let first = peer
        .wait_for(Duration::from_secs(20), |_| true)
        .unwrap_or_else(|| panic!("no joint state:\n{}", servo.stderr()));
    assert_eq!(first.joint_count, 7);
    assert_ne!(first.status_flags & joint_state_flags::NO_COMMAND_YET, 0);
    for (j, home) in PANDA_HOME.iter().enumerate() {
        assert!(
            (first.q_rad[j] - home).abs() < 1e-5,
            "joint {j}: {}",
            first.q_rad[j]
        );
    }
    let startup = servo.stderr();
    assert!(
        startup.contains(&format!(
            "apprentice-sim-servo: panda, 7 joints, 1000 Hz dynamics, state at 250 Hz, prefix '{prefix}'"
        )),
        "{startup}"
    );

    let offset = [0.1, -0.1, 0.1, 0.1, -0.1, 0.1, -0.1];
    let target: Vec<f64> = PANDA_HOME.iter().zip(offset).map(|(q, d)| q + d).collect();
    // Command the target at 250 Hz until the state has settled on it.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut last: Option<JointState> = None;
    let mut prev_seq = first.seq;
    let settled = loop {
        peer.send(&target, &[]);
        std::thread::sleep(Duration::from_millis(4));
        for s in peer.drain() {
            assert!(
                s.seq > prev_seq,
                "state seq went from {prev_seq} to {}",
                s.seq
            );
            prev_seq = s.seq;
            last = Some(s);
        }
        if let Some(s) = last
            && s.status_flags & joint_state_flags::NO_COMMAND_YET == 0
            && (0..7).all(|j| (s.q_rad[j] - target[j]).abs() < 1e-3 && s.qd_rad_s[j].abs() < 1e-3)
        {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "did not settle: {last:?}\n{}",
            servo.stderr()
        );
    };
    assert!(settled.last_command_seq > 0 && settled.last_command_seq <= peer.seq);
    assert_eq!(
        settled.status_flags & joint_state_flags::FAULT_INJECTION_ACTIVE,
        0
    );
    assert!(settled.stamp_ns > first.stamp_ns && settled.stamp_ns <= monotonic_ns());

    let (status, stderr) = servo.terminate();
    assert_eq!(status.code(), Some(0), "{stderr}");
}

#[test]
fn servo_process_ignores_commands_computed_from_states_it_did_not_publish() {
    let prefix = prefix("foreign");
    let mut peer = Peer::new(&prefix);
    let servo = ServoProcess::start(&["--bus-prefix", &prefix]);
    let first = peer
        .wait_for(Duration::from_secs(20), |_| true)
        .unwrap_or_else(|| panic!("no joint state:\n{}", servo.stderr()));
    let mut target = PANDA_HOME;
    target[0] += 0.1;
    // A daemon still holding a previous servo's position: fresh stamps,
    // computed from a state older than this servo's first.
    for _ in 0..75 {
        peer.send_computed_from(first.stamp_ns - 1, &target, &[]);
        std::thread::sleep(Duration::from_millis(4));
    }
    let s = peer.drain().pop().expect("states while commanding");
    assert_ne!(
        s.status_flags & joint_state_flags::NO_COMMAND_YET,
        0,
        "{s:?}"
    );
    assert!((s.q_rad[0] - PANDA_HOME[0]).abs() < 1e-9, "{s:?}");
    // Computed from its own state: followed.
    let moved = loop {
        peer.send(&target, &[]);
        std::thread::sleep(Duration::from_millis(4));
        if let Some(s) = peer.drain().pop()
            && (s.q_rad[0] - target[0]).abs() < 1e-3
        {
            break s;
        }
        assert!(
            first.stamp_ns + 10_000_000_000 > monotonic_ns(),
            "did not follow:\n{}",
            servo.stderr()
        );
    };
    assert!(moved.last_command_seq > 75, "{moved:?}");
    let (status, stderr) = servo.terminate();
    assert_eq!(status.code(), Some(0), "{stderr}");
    // Every one of the 75 is counted (a stalled host may overwrite a few
    // in the subscriber's buffer before they are read).
    let ignored: u64 = stderr
        .split(" computed from states before our first")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count of ignored commands:\n{stderr}"));
    assert!((60..=75).contains(&ignored), "{ignored} ignored:\n{stderr}");
}

#[test]
fn servo_process_holds_with_zero_velocity_when_commands_stop() {
    let prefix = prefix("watchdog");
    let mut peer = Peer::new(&prefix);
    let servo = ServoProcess::start(&["--bus-prefix", &prefix, "--watchdog-ms", "20"]);
    peer.wait_for(Duration::from_secs(20), |_| true)
        .unwrap_or_else(|| panic!("no joint state:\n{}", servo.stderr()));

    // Move joint 0 on a 0.3 rad/s ramp with feed-forward.
    let t0 = Instant::now();
    let mut moving = None;
    while t0.elapsed() < Duration::from_millis(800) {
        let t = t0.elapsed().as_secs_f64();
        let mut q = PANDA_HOME;
        q[0] += 0.3 * t;
        let mut ff = [0.0; 7];
        ff[0] = 0.3;
        peer.send(&q, &ff);
        std::thread::sleep(Duration::from_millis(4));
        if let Some(s) = peer.drain().into_iter().last()
            && s.status_flags & joint_state_flags::WATCHDOG_HOLD == 0
            && s.qd_rad_s[0] > 0.2
        {
            moving = Some(s);
        }
    }
    let moving = moving.unwrap_or_else(|| panic!("joint 0 never moved:\n{}", servo.stderr()));
    // Near the 0.3 rad/s feed-forward; faster only while catching up after a
    // late test thread let the watchdog fire, never above the 2.175 rad/s limit.
    assert!(moving.qd_rad_s[0] <= 2.175, "{moving:?}");

    // Commands stop: the watchdog holds and the joint comes to rest.
    let held = peer
        .wait_for(Duration::from_secs(5), |s| {
            s.status_flags & joint_state_flags::WATCHDOG_HOLD != 0
                && s.qd_rad_s[..7].iter().all(|v| v.abs() < 1e-6)
        })
        .unwrap_or_else(|| panic!("no watchdog hold at rest:\n{}", servo.stderr()));
    std::thread::sleep(Duration::from_millis(200));
    let later = peer.wait_for(Duration::from_secs(5), |_| true).unwrap();
    assert_ne!(later.status_flags & joint_state_flags::WATCHDOG_HOLD, 0);
    for j in 0..7 {
        assert!(
            (later.q_rad[j] - held.q_rad[j]).abs() < 1e-6,
            "joint {j} drifted"
        );
    }
    // It stopped beyond where the last command left it, not by jumping back.
    assert!(held.q_rad[0] > moving.q_rad[0]);

    let (status, stderr) = servo.terminate();
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("holding position"), "{stderr}");
}

#[test]
fn servo_process_refuses_a_bad_initial_position_with_exit_code_2() {
    let servo = ServoProcess::start(&["--bus-prefix", &prefix("badq0"), "--q0", "0,0,0"]);
    let mut servo = servo;
    let status = servo.child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(status.code(), Some(2));
    assert!(
        servo
            .stderr()
            .contains("--q0: got 3 values, the robot has 7 joints"),
        "{}",
        servo.stderr()
    );
}
