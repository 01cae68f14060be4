//! Each bench binary runs to its final JSON line with tiny counts, so a
//! change that breaks a bench fails the test command instead of the next
//! measurement (the `tgp` bench refused its own MPC config from b0ebe64
//! until it was next run). Figures are not checked here: speed is measured
//! by running the benches (docs/BENCHMARKS.md), never asserted in tests.

use std::process::Command;

fn final_json(bin: &str, args: &[&str]) -> serde_json::Value {
    let out = Command::new(bin)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{bin}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{bin} {args:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last)
        .unwrap_or_else(|e| panic!("{bin}: last line is not JSON ({e}): {last}"))
}

#[test]
fn tgp_runs_to_its_json_line() {
    let v = final_json(
        env!("CARGO_BIN_EXE_tgp"),
        &[
            "--iterations",
            "60",
            "--warmup",
            "5",
            "--cobyla-instances",
            "1",
            "--scaling-iterations",
            "10",
            "--scaling-cobyla-instances",
            "1",
            "--no-fifo",
            "--no-ablation",
            "--ring-frames",
            "30",
        ],
    );
    assert_eq!(v["bench"], "tgp");
    assert_eq!(v["mpc_failed"], 0, "{v}");
}

#[test]
fn ik_loop_runs_to_its_json_line() {
    let v = final_json(
        env!("CARGO_BIN_EXE_ik-loop"),
        &["--cycles", "50", "--baseline-cycles", "20", "--no-fifo"],
    );
    assert_eq!(v["bench"], "ik-loop");
    assert_eq!(v["step_heap_allocations"], 0, "{v}");
}

#[test]
fn bus_rtt_runs_to_its_json_line() {
    let v = final_json(
        env!("CARGO_BIN_EXE_bus-rtt"),
        &[
            "--iterations",
            "50",
            "--warmup",
            "10",
            "--no-fifo",
            "--no-pin",
        ],
    );
    assert_eq!(v["bench"], "bus-rtt");
}

/// Whether the release or debug binaries `names` sit beside `bin` (the
/// link benches start them; `cargo build --workspace` puts them there).
fn beside(bin: &str, names: &[&str]) -> bool {
    let dir = std::path::Path::new(bin)
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let missing: Vec<&&str> = names.iter().filter(|n| !dir.join(n).is_file()).collect();
    if !missing.is_empty() {
        eprintln!(
            "SKIPPED: {missing:?} not in {} (cargo build --workspace first)",
            dir.display()
        );
    }
    missing.is_empty()
}

#[test]
fn bus_rtt_link_runs_to_its_json_line() {
    let bin = env!("CARGO_BIN_EXE_bus-rtt");
    if !beside(bin, &["apprentice-link"]) {
        return;
    }
    let v = final_json(
        bin,
        &["--link", "--link-iterations", "20", "--link-warmup", "5"],
    );
    assert_eq!(v["bench"], "bus-rtt-link");
    assert_eq!(
        v["link_samples"].as_u64().unwrap() + v["link_lost"].as_u64().unwrap(),
        20,
        "{v}"
    );
}

#[test]
fn link_load_runs_to_its_json_line() {
    let bin = env!("CARGO_BIN_EXE_link-load");
    if !beside(
        bin,
        &[
            "apprentice-daemon",
            "apprentice-sim-servo",
            "apprentice-link",
        ],
    ) {
        return;
    }
    let v = final_json(bin, &["--phase-s", "1", "--phases", "2"]);
    assert_eq!(v["bench"], "link-load");
    assert_eq!(v["phases"], 2, "{v}");
}
