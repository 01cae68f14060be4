//! `apprentice-recorder --format ros2`: the real recorder against publishers
//! on a private bus prefix writes a rosbag2 MCAP; the Rust `mcap` reader
//! checks its records (profile, encodings, schemas, channel metadata, the
//! `rosbag2` metadata record), then the independent Python check
//! (`tests/ros2_mcap_check.py`, rosbags) reads it as a rosbag2 and compares
//! every header stamp and the first messages' fields with what was
//! published. Without rosbags the Python step is skipped with a note
//! (`pip install rosbags==0.11.9`).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use apprentice_daemon::robot::{JointVector, PANDA_READY_RAD, pose_to_arrays};
use common::*;
use iceoryx2::prelude::*;
use serde_json::{Value, json};
use shm_schemas::services;
use shm_schemas::{DaemonMode, DaemonStatus, JointCommand, JointState, TaskSetpoint, safety_flags};

/// Samples published per service.
const N: u64 = 30;
/// The rosbags version the check was written against.
const ROSBAGS: &str = "rosbags==0.11.9";

fn stamp(service: u64, i: u64) -> u64 {
    1_000_000_000 * (service + 1) + 4_000_000 * i + 17
}

fn joint_state(i: u64) -> JointState {
    let mut s = JointState {
        stamp_ns: stamp(0, i),
        seq: i + 1,
        joint_count: 7,
        ..Default::default()
    };
    for (j, ready) in PANDA_READY_RAD.iter().enumerate().take(7) {
        s.q_rad[j] = ready + 0.001 * i as f64;
        s.qd_rad_s[j] = 0.01 * j as f64;
        s.tau_nm[j] = -0.5 * j as f64;
    }
    s
}

fn joint_command(i: u64) -> JointCommand {
    let mut c = JointCommand {
        stamp_ns: stamp(1, i),
        seq: i + 1,
        joint_count: 7,
        ..Default::default()
    };
    c.q_rad[..7].copy_from_slice(&joint_state(i).q_rad[..7]);
    c.qd_ff_rad_s[..7].copy_from_slice(&[0.125; 7]);
    c
}

fn setpoint(i: u64) -> TaskSetpoint {
    TaskSetpoint {
        stamp_ns: stamp(2, i),
        seq: i + 1,
        base_p_ee_m: [0.4, 0.01 * i as f64, 0.3],
        base_quat_ee_xyzw: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn status(i: u64) -> DaemonStatus {
    DaemonStatus {
        stamp_ns: stamp(3, i),
        seq: i + 1,
        ik_cycles: 10 * i,
        mode: DaemonMode::Tracking as u32,
        safety_flags: if i == 2 {
            safety_flags::SEPARATION_STOP
        } else {
            0
        },
        ssm_speed_scale: 0.5,
        ..Default::default()
    }
}

/// Whether `python3` can import rosbags.
fn rosbags_available() -> bool {
    Command::new("python3")
        .args(["-c", "import rosbags"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

fn sec_nsec(t_ns: i128) -> Value {
    json!([(t_ns / 1_000_000_000) as i64, (t_ns % 1_000_000_000) as i64])
}

/// Records the test samples with `--format ros2` (and `extra`), checks the
/// file with the Rust reader, and returns it with its wall-clock offset.
fn record(test: &str, extra: &[&str]) -> (Vec<u8>, i64) {
    let prefix = unique_prefix(test);
    let out = temp_mcap(test);
    let mut args = vec!["--format", "ros2", "--json", "--retry-ms", "50"];
    args.extend_from_slice(extra);
    let mut rec = start_recorder(&prefix, &out, &args);

    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("recorder-ros2-test", &config).unwrap();
    let js_f = services::joint_state(&node).unwrap();
    let jc_f = services::joint_command(&node).unwrap();
    let sp_f = services::task_setpoint(&node).unwrap();
    let st_f = services::status(&node).unwrap();
    // A service without a ROS 2 message: not subscribed to, not recorded.
    let tm_f = services::task_model(&node).unwrap();
    let js = js_f.publisher_builder().create().unwrap();
    let jc = jc_f.publisher_builder().create().unwrap();
    let sp = sp_f.publisher_builder().create().unwrap();
    let st = st_f.publisher_builder().create().unwrap();
    let tm = tm_f.publisher_builder().create().unwrap();
    let subscribed = wait_for(Duration::from_secs(20), || {
        [
            js_f.dynamic_config().number_of_subscribers(),
            jc_f.dynamic_config().number_of_subscribers(),
            sp_f.dynamic_config().number_of_subscribers(),
            st_f.dynamic_config().number_of_subscribers(),
        ]
        .iter()
        .all(|&n| n >= 1)
    });
    assert!(
        subscribed,
        "the recorder did not subscribe to every service"
    );
    for i in 0..N {
        js.send_copy(joint_state(i)).unwrap();
        jc.send_copy(joint_command(i)).unwrap();
        sp.send_copy(setpoint(i)).unwrap();
        st.send_copy(status(i)).unwrap();
        tm.send_copy(shm_schemas::TaskModel::default()).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    // A malformed joint state and a setpoint with a zero quaternion: counted
    // invalid, not written.
    js.send_copy(JointState {
        stamp_ns: stamp(0, N),
        seq: N + 1,
        joint_count: 99,
        ..Default::default()
    })
    .unwrap();
    sp.send_copy(TaskSetpoint {
        stamp_ns: stamp(2, N),
        seq: N + 1,
        base_quat_ee_xyzw: [0.0; 4],
        ..Default::default()
    })
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    signal(&rec, libc::SIGTERM);
    let (status, stdout) = wait(&mut rec, Duration::from_secs(30));
    assert!(status.success(), "recorder exit status {status}");
    let summary: Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    assert_eq!(summary["complete"], true, "{summary}");
    let by_service: BTreeMap<&str, &Value> = summary["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["service"].as_str().unwrap(), s))
        .collect();
    assert_eq!(
        by_service.keys().copied().collect::<Vec<_>>(),
        [
            services::JOINT_COMMAND,
            services::JOINT_STATE,
            services::STATUS,
            services::TASK_SETPOINT
        ]
    );
    for (name, s) in &by_service {
        let bad = u64::from(*name == services::JOINT_STATE || *name == services::TASK_SETPOINT);
        assert_eq!(s["received"], N + bad, "{s}");
        assert_eq!(s["written"], N, "{s}");
        assert_eq!(s["invalid"], bad, "{s}");
    }

    let buf = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);

    // The records a rosbag2 reader relies on.
    let mut profile = None;
    let mut metadata = BTreeMap::new();
    for r in mcap::read::LinearReader::new(&buf).unwrap() {
        match r.unwrap() {
            mcap::records::Record::Header(h) => profile = Some(h.profile),
            mcap::records::Record::Metadata(m) => {
                metadata.insert(m.name.clone(), m.metadata);
            }
            _ => {}
        }
    }
    assert_eq!(profile.as_deref(), Some("ros2"));
    assert_eq!(metadata["rosbag2"]["ROS_DISTRO"], "humble");
    assert!(metadata["apprentice.recorder"]["format"].starts_with("ros2"));
    let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
    let mut topics: Vec<(String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().expect("a schema");
            assert_eq!(c.message_encoding, "cdr", "{}", c.topic);
            assert_eq!(schema.encoding, "ros2msg", "{}", c.topic);
            let text = std::str::from_utf8(&schema.data).unwrap();
            assert!(
                text.contains("\n================================================================================\nMSG: std_msgs/Header\n"),
                "{}: {text}",
                c.topic
            );
            assert!(c.metadata["offered_qos_profiles"].contains("reliability: 1"));
            assert!(c.metadata["topic_type_hash"].starts_with("RIHS01_"));
            (c.topic.clone(), schema.name.clone())
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            ("/apprentice/joint_command", "sensor_msgs/msg/JointState"),
            ("/apprentice/status", "diagnostic_msgs/msg/DiagnosticArray"),
            ("/apprentice/task_setpoint", "geometry_msgs/msg/PoseStamped"),
            ("/joint_states", "sensor_msgs/msg/JointState"),
            ("/tf", "tf2_msgs/msg/TFMessage"),
        ]
        .map(|(a, b)| (a.to_owned(), b.to_owned()))
    );
    let (msgs, err) = read_messages(&buf);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(msgs.len() as u64, 5 * N);
    for m in &msgs {
        assert_eq!(m.publish_time, m.log_time, "{}", m.topic);
        assert_eq!(&m.data[..4], &[0, 1, 0, 0], "{}: CDR_LE", m.topic);
    }
    let offset: i64 = metadata["apprentice.recorder"]["wall_minus_monotonic_ns"]
        .parse()
        .unwrap();
    (buf, offset)
}

/// The expectations of the Python check for the test samples, header
/// stamps moved by `stamp_offset_ns`.
fn expectations(stamp_offset_ns: i64) -> Value {
    let robot = apprentice_recorder::foxglove::load_robot("panda")
        .unwrap()
        .info;
    let stamps = |service: u64| -> Vec<Value> {
        (0..N)
            .map(|i| sec_nsec(stamp(service, i) as i128 + stamp_offset_ns as i128))
            .collect()
    };
    let js = joint_state(0);
    let mut q = JointVector::zeros();
    for i in 0..7 {
        q[i] = js.q_rad[i];
    }
    let stamp0 = sec_nsec(stamp(0, 0) as i128 + stamp_offset_ns as i128);
    // The whole list: every link, in order, and nothing else.
    let transforms: Vec<Value> = robot
        .link_transforms(&q)
        .iter()
        .map(|(parent, child, t)| {
            let (p, r) = pose_to_arrays(t);
            json!({
                "header": {"stamp": {"sec": stamp0[0], "nanosec": stamp0[1]}, "frame_id": parent},
                "child_frame_id": child,
                "transform": {
                    "translation": {"x": p[0], "y": p[1], "z": p[2]},
                    "rotation": {"x": r[0], "y": r[1], "z": r[2], "w": r[3]},
                },
            })
        })
        .collect();
    assert_eq!(
        transforms.len(),
        8,
        "panda_link1..7 and the flange panda_link8"
    );
    let names: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    let last = joint_state(N - 1);
    json!({
        "exact_topics": true,
        "topics": {
            "/joint_states": {"type": "sensor_msgs/msg/JointState", "count": N},
            "/tf": {"type": "tf2_msgs/msg/TFMessage", "count": N},
            "/apprentice/joint_command": {"type": "sensor_msgs/msg/JointState", "count": N},
            "/apprentice/task_setpoint": {"type": "geometry_msgs/msg/PoseStamped", "count": N},
            "/apprentice/status": {"type": "diagnostic_msgs/msg/DiagnosticArray", "count": N},
        },
        "stamps": {
            "/joint_states": stamps(0),
            "/apprentice/joint_command": stamps(1),
            "/apprentice/task_setpoint": stamps(2),
            "/apprentice/status": stamps(3),
        },
        "messages": [
            {"topic": "/joint_states", "index": 0, "fields": {
                "header.frame_id": "",
                "name": names,
                "position": &js.q_rad[..7],
                "velocity": &js.qd_rad_s[..7],
                "effort": &js.tau_nm[..7],
            }},
            {"topic": "/joint_states", "index": N - 1, "fields": {
                "position": &last.q_rad[..7],
            }},
            {"topic": "/tf", "index": 0, "fields": {"transforms": transforms}},
            {"topic": "/tf", "index": N - 1, "fields": {
                "transforms[0].header.stamp": {
                    "sec": sec_nsec(stamp(0, N - 1) as i128 + stamp_offset_ns as i128)[0],
                    "nanosec": sec_nsec(stamp(0, N - 1) as i128 + stamp_offset_ns as i128)[1],
                },
            }},
            {"topic": "/apprentice/joint_command", "index": 3, "fields": {
                "name": names,
                "position": &joint_command(3).q_rad[..7],
                "velocity": vec![0.125; 7],
                "effort": [],
            }},
            {"topic": "/apprentice/task_setpoint", "index": 5, "fields": {
                "header.frame_id": "panda_link0",
                "pose.position": {"x": 0.4, "y": 0.01 * 5.0, "z": 0.3},
                "pose.orientation": {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0},
            }},
            {"topic": "/apprentice/status", "index": 0, "fields": {
                "status[0].level": 0,
                "status[0].name": "apprentice_daemon",
                "status[0].hardware_id": robot.model.name,
                "status[0].message": "mode tracking",
                "status[0].values[0].key": "stamp_ns",
                "status[0].values[0].value": stamp(3, 0).to_string(),
            }},
            {"topic": "/apprentice/status", "index": 2, "fields": {
                "status[0].level": 1,
                "status[0].message": "mode tracking; separation_stop",
            }},
        ],
    })
}

/// Runs the Python check on `buf` with `expect`; `None` when rosbags is
/// missing (the step is skipped with a note).
fn python_check(test: &str, buf: &[u8], expect: &Value) -> Option<Value> {
    if !rosbags_available() {
        eprintln!(
            "SKIPPED the rosbags check of {test}: python3 cannot import rosbags (pip install {ROSBAGS})"
        );
        return None;
    }
    let file = temp_mcap(&format!("{test}_check"));
    let expect_file = file.with_extension("expect.json");
    std::fs::write(&file, buf).unwrap();
    std::fs::write(&expect_file, serde_json::to_vec_pretty(expect).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_mcap_check.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&file)
        .arg("--expect")
        .arg(&expect_file)
        .arg("--json")
        .output()
        .expect("run python3");
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_file(&expect_file);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the rosbags check failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    let v: Value = serde_json::from_str(stdout.trim()).expect("the check prints one JSON object");
    assert_eq!(v["ok"], true, "{v}");
    eprintln!("rosbags {} read {test}: {}", v["rosbags"], v["topics"]);
    Some(v)
}

#[test]
fn ros2_recording_reads_back_as_a_rosbag2_with_monotonic_stamps() {
    let (buf, _) = record("ros2mono", &[]);
    let v = python_check("ros2mono", &buf, &expectations(0));
    if let Some(v) = v {
        assert_eq!(v["topics"]["/joint_states"]["count"], N);
    }
}

#[test]
fn ros2_wall_stamps_are_the_bus_stamps_moved_by_the_recorded_offset() {
    let (buf, offset) = record("ros2wall", &["--ros2-stamps", "wall"]);
    assert!(
        offset > 1_000_000_000 * 1_000_000_000,
        "the wall clock is past 2001: {offset}"
    );
    python_check("ros2wall", &buf, &expectations(offset));
}

#[test]
fn ros2_arguments_are_checked() {
    let out = temp_mcap("ros2bad");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_apprentice-recorder"))
            .arg("-o")
            .arg(&out)
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["--format", "ros2", "--services", "camera/top"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("no service with a ROS 2 message"), "{e}");
    let o = run(&["--ros2-stamps", "wall", "--duration", "0.1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--format ros2"));
    let o = run(&["--format", "ros3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists(), "no file is left behind by a refused start");
}
