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
