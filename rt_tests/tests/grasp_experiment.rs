//! `apprentice learn grasp --headless [--arm]`: paper 000's experiments
//! through the CLI and the learner process (the figures themselves are
//! checked over 10 seeds in clients/learner/tests/learner/iedl_fixed_object.rs).

use apprentice_rt_tests::*;

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn the_headless_grasp_experiment_runs_through_the_cli_and_reports_json() {
        let prefix = unique_prefix("grasp");
        let plot = std::env::temp_dir().join(format!("{prefix}fixed.svg"));
        let (code, v) = cli_json(
            &prefix,
            &[
                "learn",
                "grasp",
                "--headless",
                "--seed",
                "3",
                "--seeds",
                "2",
                "--plot",
                plot.to_str().unwrap(),
            ],
        );
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["experiment"], "fixed_object");
        assert_eq!(v["seeds"], serde_json::json!([3, 4]));
        let ours = &v["strategies"][0];
        assert_eq!(ours["strategy"], "ExpectedDeviation", "{ours}");
        assert_eq!(ours["mean_curve"].as_array().unwrap().len(), 61);
        assert!(ours["mean_reward_26_35"].as_f64().unwrap() > 0.99, "{ours}");
        let svg = std::fs::read_to_string(&plot).unwrap();
        assert!(svg.contains("offsets tried"), "the plot has both panels");
        let _ = std::fs::remove_file(plot);

        // The workspace experiment, short, with every decision written out.
        let trials = std::env::temp_dir().join(format!("{prefix}trials.jsonl"));
        let (code, v) = cli_json(
            &prefix,
            &[
                "learn",
                "grasp",
                "--headless",
                "--experiment",
                "workspace",
                "--seeds",
                "1",
                "--trials-out",
                trials.to_str().unwrap(),
            ],
        );
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["experiment"], "workspace");
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&trials)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 600);
        assert_eq!(lines[0]["demonstrated"], true, "{}", lines[0]);
        let asked = lines.iter().filter(|l| l["demonstrated"] == true).count();
        assert_eq!(serde_json::json!(asked), v["demonstrations"][0]);
        for l in &lines {
            assert!(
                l["offset_m"].is_array() && l["reward"].is_number() && l["result"].is_string(),
                "{l}"
            );
        }
        let _ = std::fs::remove_file(&trials);

        // Headless with the arm in the loop: the daemon's loops and the
        // servo's dynamics in the learner's process judge the measured flange;
        // the log of each trial has the arm's and the poses' verdicts.
        let (code, v) = cli_json(
            &prefix,
            &[
                "learn",
                "grasp",
                "--headless",
                "--arm",
                "--experiment",
                "workspace",
                "--seeds",
                "1",
                "--trials",
                "50",
                "--trials-out",
                trials.to_str().unwrap(),
            ],
        );
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["mode"], "headless_arm");
        let a = &v["arm_vs_poses"];
        assert_eq!(a["trials"], 50, "{a}");
        // Only what the arm cannot finish differs from the poses.
        assert_eq!(a["outcome_mismatches"], a["daemon_refusals"], "{a}");
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&trials)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 50);
        for l in &lines {
            assert_eq!(l["arm"]["reward"], l["reward"], "{l}");
            assert!(l["arm"]["tracking_stretch"].as_f64().unwrap() >= 1.0, "{l}");
        }
        let _ = std::fs::remove_file(trials);
        // --arm is a headless mode.
        let out = cli(&prefix, &["learn", "grasp", "--arm"]);
        assert_eq!(out.status.code(), Some(2), "{out:?}");

        // The full-system mode (tests/grasp_full_system.rs) refuses what only
        // the headless reports have, with the reason, before any trial.
        let out = cli(&prefix, &["learn", "grasp", "--plot", "x.svg"]);
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--plot is for the headless reports"), "{err}");
    }
}

/// `apprentice teach grasp` with a person at the prompt, against
/// demonstration requests sent from here: `skip` declines and the next
/// request is asked, a file is taken, and Ctrl-C at the prompt declines
/// the open request and ends the command (a prompt read in place would
/// wait for Enter: std retries a read that a signal interrupted).
#[test]
fn teach_grasp_moves_on_after_skip_takes_a_file_and_stops_on_ctrl_c_at_the_prompt() {
    use std::io::{Read, Write};
    use std::process::{Command, Stdio};
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    use apprentice_daemon::rt::monotonic_ns;
    use iceoryx2::port::update_connections::UpdateConnections;
    use iceoryx2::prelude::*;
    use shm_schemas::{DemoRequest, demo_status, services};

    const PROMPT: &str = "Demonstration CSV";
    let prefix = unique_prefix("teachgrasp");
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("rt-learner", &config).unwrap();
    let requests = services::demo_request(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let answers = services::grasp_demonstration(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let demo = temp_file(
        &prefix,
        "demo.csv",
        &(0..=20).fold(String::from("t_s,x_m,y_m,z_m,gripper\n"), |t, i| {
            let s = f64::from(i) / 20.0;
            t + &format!(
                "{},{},{},0.1,{}\n",
                f64::from(i) * 0.05,
                0.2 + 0.3 * s,
                0.3 - 0.3 * s,
                0.9 - 0.9 * s
            )
        }),
    );

    let mut teacher = Command::new(binary("apprentice"))
        .args(["--bus-prefix", &prefix, "teach", "grasp"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = Arc::new(Mutex::new(String::new()));
    let reader = {
        let (mut pipe, stderr) = (teacher.stderr.take().unwrap(), stderr.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                stderr
                    .lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        })
    };
    let prompts = || stderr.lock().unwrap().matches(PROMPT).count();
    let mut seq = 0;
    // Repeats request `id` (as the learner repeats open requests) until
    // the teacher shows its `n`th prompt.
    let mut ask = |id: u64, n: usize| {
        let start = Instant::now();
        while prompts() < n {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "no prompt {n} for request {id}: {}",
                stderr.lock().unwrap()
            );
            seq += 1;
            let _ = requests.update_connections();
            requests
                .send_copy(DemoRequest {
                    stamp_ns: monotonic_ns(),
                    seq,
                    request_id: id,
                    object_base_p_m: [0.45, -0.1],
                    trial: id,
                    degraded_value: f64::NAN,
                    teacher_seed: 1,
                })
                .unwrap();
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let answer = |id: u64| {
        let start = Instant::now();
        loop {
            if let Some(a) = answers.receive().unwrap()
                && a.request_id == id
            {
                return (a.status, a.sample_count);
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "no answer to request {id}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    let mut stdin = teacher.stdin.take().unwrap();

    ask(1, 1);
    stdin.write_all(b"skip\n").unwrap();
    assert_eq!(answer(1), (demo_status::DECLINED, 0));

    ask(2, 2);
    writeln!(stdin, "{}", demo.display()).unwrap();
    assert_eq!(answer(2), (demo_status::OK, 21));

    ask(3, 3);
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(teacher.id() as i32, libc::SIGINT) }, 0);
    assert_eq!(answer(3), (demo_status::DECLINED, 0));
    let start = Instant::now();
    let status = loop {
        if let Some(st) = teacher.try_wait().unwrap() {
            break st;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "teach grasp still runs after Ctrl-C at the prompt"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    reader.join().unwrap();
    let err = stderr.lock().unwrap().clone();
    assert!(status.success(), "{status}: {err}");
    assert!(err.contains("stopped: request 3 declined"), "{err}");
    drop(stdin);
    let _ = std::fs::remove_file(demo);
}
