//! `apprentice-link`'s ROS 2 peer (`[ros2]`, docs/MULTIHOST.md "ROS 2
//! peers") checked without ROS 2: the daemon, the sim-servo and the
//! robot's link with the shipped config/link_robot.toml, `[ros2]` enabled
//! on domain 3; then clients/python/examples/ros2_zenoh_check.py, a Zenoh
//! peer built on eclipse-zenoh and rosbags alone, connects to the link's
//! loopback endpoint (multicast and gossip scouting off), reads the
//! liveliness tokens and the three topics and checks them against
//! rmw_zenoh's documented format and rosbags' type hashes and CDR codec.
//! Where python3 lacks `rosbags` or `zenoh` the test says SKIPPED and
//! passes (`pip install eclipse-zenoh==1.10.2 rosbags==0.11.9`).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use apprentice_rt_tests::*;

/// A TCP port on loopback nothing listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// Why python3 cannot run the check, if it cannot.
fn python_lacks_packages() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import rosbags, zenoh"])
        .stdin(Stdio::null())
        .output()
    {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(String::from_utf8_lossy(&o.stderr).trim().to_string()),
        Err(e) => Some(format!("python3: {e}")),
    }
}

fn script(path: &str) -> String {
    format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"))
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn a_ros2_host_sees_joint_states_tf_and_status_in_rmw_zenohs_format() {
    if let Some(why) = python_lacks_packages() {
        eprintln!(
            "SKIPPED the ROS 2 peer check: python3 cannot import rosbags and zenoh ({why}); \
             pip install eclipse-zenoh==1.10.2 rosbags==0.11.9"
        );
        return;
    }
    // The committed golden file (type hashes, CDR bytes) is rosbags' today.
    let golden = Command::new("python3")
        .args([script("rt_tests/ros2_golden.py"), "--check".into()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(golden.status.success(), "{golden:?}");

    let prefix = unique_prefix("ros2");
    let cfg = config_file(&prefix, 50);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let _servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();

    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut text = apprentice_link::ROBOT_TOML.to_string();
    for (from, to) in [
        (
            "listen = [\"tcp/127.0.0.1:7447\"]".to_string(),
            format!("listen = [\"{endpoint}\"]"),
        ),
        ("enabled = false".into(), "enabled = true".into()),
        ("domain_id = 0".into(), "domain_id = 3".into()),
    ] {
        assert!(text.contains(&from), "config/link_robot.toml has no {from}");
        text = text.replacen(&from, &to, 1);
    }
    let link_cfg = temp_file(&prefix, "link.toml", &text);
    let ready = std::env::temp_dir().join(format!("{prefix}link.ready"));
    let link = Proc::start(
        "apprentice-link",
        &[
            "--bus-prefix".to_string(),
            prefix.clone(),
            "--config".to_string(),
            link_cfg.display().to_string(),
            "--ready-file".to_string(),
            ready.display().to_string(),
        ],
    );
    let start = Instant::now();
    while !ready.exists() {
        assert!(start.elapsed() < Duration::from_secs(20), "link not ready");
        std::thread::sleep(Duration::from_millis(20));
    }

    let count = 50;
    let out = Command::new("python3")
        .args([
            script("clients/python/examples/ros2_zenoh_check.py"),
            "--connect".into(),
            endpoint.clone(),
            "--domain".into(),
            "3".into(),
            "--count".into(),
            count.to_string(),
            "--timeout".into(),
            "60".into(),
            "--stamps".into(),
            "monotonic".into(),
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the ROS 2 check failed: {out:?}");
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["ok"], true, "{summary}");

    // The node and its three publishers, in the link's session.
    let zid = summary["link_zid"][0].as_str().unwrap();
    assert_eq!(
        summary["node_token"],
        format!("@ros2_lv/3/{zid}/0/0/NN/%/%/apprentice"),
        "{summary}"
    );
    let topics = summary["topics"].as_object().unwrap();
    let names: Vec<&str> = topics.keys().map(|k| k.as_str()).collect();
    assert_eq!(
        names.len(),
        3,
        "/joint_states, /tf, /apprentice/status: {names:?}"
    );
    for (name, t) in topics {
        assert!(t["samples"].as_u64().unwrap() >= count, "{name}: {t}");
        assert!(t["key"].as_str().unwrap().starts_with("3/"), "{name}: {t}");
        eprintln!(
            "{name}: {} samples, seq {}..{}, {} gaps, {} payload bytes",
            t["samples"], t["seq_first"], t["seq_last"], t["seq_gaps"], t["payload_bytes"]
        );
    }

    // The arm at rest at home: the decoded joints are the bus's, the /tf
    // translation the flange's forward kinematics and the status's flange.
    probe.watch(Duration::from_millis(50));
    let on_bus = probe.last_state.expect("a joint state on the bus");
    let js = &topics["/joint_states"]["last"];
    let q = f64s(&js["position"]);
    assert_eq!(q.len(), 7, "{js}");
    for (i, (x, y)) in q.iter().zip(on_bus.q_rad.iter()).enumerate() {
        assert!((x - y).abs() < 1e-3, "joint {i}: ROS {x}, bus {y}");
    }
    let panda = RobotModel::builtin("panda").unwrap();
    let mut home = JointVector::zeros();
    for (i, v) in PANDA_HOME_RAD.iter().enumerate() {
        home[i] = *v;
    }
    let (p, _) = pose_to_arrays(&panda.fk(&home));
    let tf = &topics["/tf"]["last"];
    let t = f64s(&tf["translation"]);
    for k in 0..3 {
        assert!((t[k] - p[k]).abs() < 1e-3, "/tf {t:?}, FK at home {p:?}");
    }
    assert!(summary["tf_vs_status_flange_m"].as_f64().unwrap() < 1e-3);
    assert_eq!(topics["/apprentice/status"]["last"]["hardware_id"], "panda");

    assert!(
        link.terminate(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "the link did not exit cleanly"
    );
    let _ = std::fs::remove_file(&ready);
    let _ = std::fs::remove_file(&link_cfg);
    let _ = std::fs::remove_file(&cfg);
}

/// A bad `[ros2]` value ends in exit code 2 and a message naming the file
/// and the key.
#[test]
fn a_bad_ros2_section_is_refused_with_the_key() {
    let prefix = unique_prefix("ros2bad");
    for (line, key) in [
        ("node_name = \"9lives\"", "ros2.node_name"),
        ("robot = \"/nonexistent/arm.urdf\"", "ros2.robot"),
        ("domain_id = 300", "ros2.domain_id"),
    ] {
        let file = temp_file(
            &prefix,
            "link.toml",
            &format!(
                "[zenoh]\nmode = \"peer\"\nlisten = []\n[services]\n[ros2]\nenabled = true\n{line}\n"
            ),
        );
        let out = Command::new(binary("apprentice-link"))
            .args(["--bus-prefix", &prefix, "--duration", "2", "--config"])
            .arg(&file)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{line}: {err}");
        assert!(
            err.contains(file.to_str().unwrap()) && err.contains(key),
            "{line}: {err}"
        );
        let _ = std::fs::remove_file(file);
    }
}
