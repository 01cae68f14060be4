//! `apprentice-view` over the real processes: bad arguments are refused
//! with the reason, and a WebSocket client (tungstenite, speaking the
//! Foxglove protocol as the app does) gets what it subscribed to and
//! nothing else. The independent check against the protocol spec is
//! `clients/viewer/check_live.py`, run by CI.

use std::net::{TcpListener, TcpStream};
use std::process::Command;
use std::time::{Duration, Instant};

use apprentice_rt_tests::*;
use serde_json::{Value, json};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;

fn view(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(binary("apprentice-view"))
        .args(args)
        .output()
        .expect("run apprentice-view");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_and_a_taken_port_are_refused_with_the_reason() {
    let prefix = unique_prefix("view_args");
    let (code, err) = view(&["--bus-prefix", &prefix, "--services", "no_such_service"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no_such_service"), "{err}");
    let (code, err) = view(&["--bus-prefix", &prefix, "--robot", "/nonexistent/arm.urdf"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--robot /nonexistent/arm.urdf"), "{err}");
    let (code, err) = view(&["--bus-prefix", &prefix, "--nice", "40"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--nice"), "{err}");
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let (code, err) = view(&["--bus-prefix", &prefix, "--port", &port, "--duration", "5"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&format!("cannot listen on 127.0.0.1:{port}")),
        "{err}"
    );
}

type Ws = tungstenite::WebSocket<TcpStream>;

fn connect(port: u16) -> Ws {
    let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    tungstenite::client(request, stream).unwrap().0
}

/// The next message within `timeout`, if any.
fn next(ws: &mut Ws, timeout: Duration) -> Option<Message> {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        match ws.read() {
            Ok(m) => return Some(m),
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("reading: {e}"),
        }
    }
    None
}

#[test]
fn a_client_gets_the_joint_states_it_subscribed_to_and_nothing_else() {
    let _one = one_stack();
    let prefix = unique_prefix("view_live");
    let cfg = config_file(&prefix, 50);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let ready = std::env::temp_dir().join(format!("{prefix}view-port"));
    let _ = std::fs::remove_file(&ready);
    let viewer = Proc::start(
        "apprentice-view",
        &[
            "--bus-prefix".into(),
            prefix.clone(),
            "--port".into(),
            "0".into(),
            "--ready-file".into(),
            ready.display().to_string(),
        ],
    );
    let t0 = Instant::now();
    let port: u16 = loop {
        if let Some(p) = std::fs::read_to_string(&ready)
            .ok()
            .and_then(|t| t.trim().parse().ok())
        {
            break p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the viewer did not listen"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut ws = connect(port);
    let mut channels: Vec<Value> = Vec::new();
    let mut server_info = Value::Null;
    let t0 = Instant::now();
    while !channels
        .iter()
        .any(|c| c["topic"] == "/apprentice/joint_state/joints")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no joint channel: {channels:?}"
        );
        if let Some(Message::Text(t)) = next(&mut ws, Duration::from_secs(1)) {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            match v["op"].as_str() {
                Some("serverInfo") => server_info = v,
                Some("advertise") => channels.extend(v["channels"].as_array().unwrap().clone()),
                _ => {}
            }
        }
    }
    assert_eq!(server_info["metadata"]["bus_prefix"], prefix.as_str());
    let joints = channels
        .iter()
        .find(|c| c["topic"] == "/apprentice/joint_state/joints")
        .unwrap();
    assert_eq!(joints["schemaName"], "foxglove.JointStates");
    assert_eq!(joints["encoding"], "json");
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": [{"id": 5, "channelId": joints["id"]}]})
            .to_string(),
    ))
    .unwrap();
    let mut decoded = 0;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        let Some(Message::Binary(b)) = next(&mut ws, Duration::from_millis(500)) else {
            continue;
        };
        assert_eq!(b[0], 1, "opcode: message data");
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        assert_eq!(sub, 5, "a message for a subscription never made");
        let v: Value = serde_json::from_slice(&b[13..]).unwrap();
        let names: Vec<&str> = v["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["name"].as_str().unwrap())
            .collect();
        assert_eq!(names.len(), 7);
        assert_eq!(names[0], "panda_joint1");
        assert!(v["joints"][3]["position"].as_f64().unwrap().is_finite());
        decoded += 1;
    }
    // 250 Hz for 2 s: a rate, not a speed bound.
    assert!(decoded >= 100, "{decoded} joint states in 2 s");
    let _ = ws.close(None);
    let _ = viewer.terminate(Duration::from_secs(3));
    let _ = servo.terminate(Duration::from_secs(3));
    let _ = daemon.terminate(Duration::from_secs(3));
    let _ = std::fs::remove_file(&ready);
}

/// While a task runs, the task loop publishes its MPC plan every cycle
/// (`apprentice/mpc_plan`, what the viewer's `/apprentice/mpc_plan/scene`
/// draws): the horizon's 16 points, the first of them the setpoint the
/// same cycle sent.
#[test]
fn a_running_task_publishes_its_plan_whose_first_point_is_the_cycles_setpoint() {
    use iceoryx2::prelude::*;
    use shm_schemas::{CommandKind, CommandRequest, DaemonMode, ErrorCode, MotionState, services};
    let _one = one_stack();
    let prefix = unique_prefix("view_plan");
    let cfg = config_file(&prefix, 50);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let world = start_quiet_world(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("rt-view-plan", &config).unwrap();
    let plans = services::mpc_plan(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let setpoints = services::task_setpoint(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut id = None;
    for _ in 0..3 {
        let r = probe.request(CommandRequest {
            kind: CommandKind::RunTask as u32,
            ..CommandRequest::default()
        });
        if r.error == ErrorCode::Ok as u32 {
            id = Some(r.motion_id);
            break;
        }
        // A host stall beyond the relaxed staleness: hold, resume, retry.
        assert_eq!(r.error, ErrorCode::NotReady as u32, "{r:?}");
        probe.wait_status("hold", Duration::from_secs(10), |s| {
            s.mode == DaemonMode::Hold as u32
        });
        probe.request(CommandRequest {
            kind: CommandKind::Resume as u32,
            ..CommandRequest::default()
        });
    }
    let id = id.expect("RunTask accepted");
    let (mut got_plans, mut got_setpoints) = (Vec::new(), Vec::new());
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(6) && got_plans.len() < 100 {
        while let Ok(Some(p)) = plans.receive() {
            got_plans.push(*p);
        }
        while let Ok(Some(s)) = setpoints.receive() {
            got_setpoints.push(*s);
        }
        probe.poll();
        if probe
            .last_status
            .is_some_and(|s| s.motion_id == id && s.motion_state == MotionState::Failed as u32)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = world.terminate(Duration::from_secs(3));
    let _ = servo.terminate(Duration::from_secs(3));
    let _ = daemon.terminate(Duration::from_secs(3));
    assert!(got_plans.len() >= 20, "{} plans", got_plans.len());
    let mut matched = 0;
    for p in &got_plans {
        assert_eq!(p.motion_id, id);
        assert_eq!(p.point_count, 16, "horizon 15 and the first point");
        assert_eq!(p.step_ns, 20_000_000);
        if let Some(sp) = got_setpoints.iter().find(|s| s.stamp_ns == p.stamp_ns) {
            // The setpoint is the plan's first point unless the pipeline
            // refused it (then it held the previous one).
            if sp.base_p_ee_m == p.point(0).unwrap() {
                matched += 1;
            }
        }
    }
    println!(
        "{} plans, {matched} with their cycle's setpoint as their first point, {} solved",
        got_plans.len(),
        got_plans
            .iter()
            .filter(|p| p.flags & shm_schemas::plan_flags::SOLVED != 0)
            .count()
    );
    assert!(
        matched * 10 >= got_plans.len() * 9,
        "{matched} of {}",
        got_plans.len()
    );
}
