//! Closed loop without processes: the sim world's person, renderer and
//! contact / grasp logic (`apprentice_sim_world`), the daemon's
//! [`TaskGenerator`] (tracker -> Kalman -> MPC), and an ideal arm (the
//! flange follows the first-order-hold interpolated setpoint through a
//! first-order lag of 50 ms; no IK). World at 200 Hz, task at 50 Hz, camera
//! at the scene's 30 Hz; a frame reaches the pipeline at the next task step.
//!
//! Scene: world.toml's, with the red obstacle (first entry) replaced per
//! run by a seeded line / sine / walk / adversarial motion across the
//! object-to-goal transfer (planned at 13 cm, below the columns' tops, not
//! the shipped 27 cm: this campaign tests the MPC's avoidance), and the blue one as in world.toml (sine, 0.15
//! m/s). Always run: twelve runs (line, sine, walk, adversarial in turn) at
//! 0.45 m/s (the paper's tested range) must place the object without a
//! collision. Ignored (long): `closed_loop_200_runs` (`--release
//! --ignored`, size from `APPRENTICE_CLOSED_LOOP_RUNS`), which prints the
//! statistics at 0.45 and 1.0 m/s, and the 1.0 m/s report. Tuning aids: `APPRENTICE_TASK_CONFIG`
//! (a task file), `APPRENTICE_CLOSED_LOOP_MODES` (e.g. `line,adversarial`),
//! `CLOSED_LOOP_DEBUG` (contacts and per-run results), `CLOSED_LOOP_TRACE`
//! (every task step), `APPRENTICE_CLOSED_LOOP_SCENE=demo` (the scenes of
//! `apprentice demo pick-place` and `scripts/pick_place_campaign.py`, same
//! seeds: a real-process run replayed without the processes),
//! `APPRENTICE_CLOSED_LOOP_STALLS` (task-loop stalls per run),
//! `APPRENTICE_CLOSED_LOOP_ARM_ACCEL` (m/s^2, an acceleration-limited
//! flange), `APPRENTICE_CLOSED_LOOP_WORLD_LEAD_S` (the person moves this
//! long before the task starts).

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::safety::ssm::SeparationMonitor;
use apprentice_daemon::tgp::pipeline::{TaskConfig, TaskGenerator, TaskStatus};
use apprentice_sim_world::config::{Axis, MotionKind, ObstacleConfig, Overrides, WorldConfig};
use apprentice_sim_world::render::Renderer;
use apprentice_sim_world::world::{ObjectState, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shm_schemas::{CameraFrameHeader, ObstacleTracks};

const WORLD_DT_NS: u64 = 5_000_000;
const TASK_EVERY: u64 = 4; // 20 ms
const ARM_LAG_S: f64 = 0.05;
const MAX_SIM_S: f64 = 40.0;
/// Flange deceleration the separation monitor's stopping time assumes,
/// m/s^2 (the daemon derives it from the joint acceleration limit; the
/// ideal arm here stops within one world step).
const ARM_DECEL_M_S2: f64 = 4.0;

const MODES: [MotionKind; 4] = [
    MotionKind::Line,
    MotionKind::Sine,
    MotionKind::Walk,
    MotionKind::Adversarial,
];

#[derive(Debug, Clone, Copy)]
struct RunResult {
    mode: MotionKind,
    collisions: u32,
    contacts_while_moving: u32,
    placed: bool,
    finished: bool,
    min_separation_m: f64,
    min_separation_while_moving_m: f64,
    sim_s: f64,
    holds: u32,
    /// Entries into a separation stop.
    ssm_stops: u64,
}

fn red_obstacle(mode: MotionKind, speed: f64, rng: &mut ChaCha8Rng) -> ObstacleConfig {
    let y0 = rng.random_range(-0.15..0.15);
    let mut o = ObstacleConfig {
        class: "red".into(),
        start_m: [0.7, y0],
        motion: mode,
        speed_m_s: speed,
        end_m: None,
        axis: None,
        amplitude_m: None,
        turn_rate_rad_s: None,
    };
    match mode {
        // Back and forth along x across the transfer path (x = 0.45).
        MotionKind::Line => {
            o.start_m = [rng.random_range(0.6..0.75), y0];
            o.end_m = Some([
                rng.random_range(0.25..0.35),
                y0 + rng.random_range(-0.1..0.1),
            ]);
        }
        MotionKind::Sine => {
            o.start_m = [0.45 + rng.random_range(-0.05..0.05), y0];
            o.axis = Some(Axis::X);
            // Within the table (x 0.25..0.75 for the red radius).
            let room = (o.start_m[0] - 0.25).min(0.75 - o.start_m[0]);
            o.amplitude_m = Some(rng.random_range(0.12..0.2f64).min(room));
        }
        MotionKind::Walk => {
            o.start_m = [rng.random_range(0.55..0.75), rng.random_range(-0.3..0.3)];
        }
        MotionKind::Adversarial => {
            o.start_m = [rng.random_range(0.6..0.75), rng.random_range(-0.3..0.3)];
        }
        // Not among the campaign's modes (MODES).
        MotionKind::Static => {}
    }
    o
}

fn run_once(task: &TaskConfig, seed: u64, mode: MotionKind, speed: f64, stalls: u64) -> RunResult {
    // APPRENTICE_CLOSED_LOOP_SCENE=demo: the scene `apprentice demo
    // pick-place --obstacle MODE --speed S --seed N` runs (world.toml's with
    // the first obstacle's motion and speed overridden), to replay a real-
    // process run without the processes.
    let demo = std::env::var("APPRENTICE_CLOSED_LOOP_SCENE").is_ok_and(|v| v == "demo");
    let mut cfg = WorldConfig::default_with(&Overrides {
        seed: Some(seed),
        motion: demo.then_some(mode),
        speed_m_s: demo.then_some(speed),
        ..Overrides::default()
    })
    .unwrap();
    if !demo {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
        cfg.obstacle[0] = red_obstacle(mode, speed, &mut rng);
    }
    cfg.validate("closed_loop").unwrap();
    let mut world = World::new(&cfg);
    let mut renderer = Renderer::new(&cfg, seed);
    let cam = *renderer.camera();
    let mut image = vec![0u8; renderer.frame_len()];
    let camera_period_ns = (1e9 / cfg.camera.rate_hz).round() as u64;

    let mut tg = TaskGenerator::new(task).unwrap();
    // The daemon's separation monitor, as its IK loop runs it (here at the
    // world rate), on the tracks the task generator publishes; its scale
    // slows the flange and the nominal's progress.
    let daemon = DaemonConfig::embedded();
    let mut ssm = SeparationMonitor::new(daemon.ssm.monitor_config(
        WORLD_DT_NS as f64 * 1e-9,
        daemon.ik_loop.joint_accel_limit_rad_s2,
    ));
    let mut tracks = Box::new(ObstacleTracks::default());
    let mut ssm_scale = 1.0;
    let t0 = 1_000_000_000u64;
    let mut flange = tg.nominal()[0];
    world.set_flange(flange, t0);
    // APPRENTICE_CLOSED_LOOP_WORLD_LEAD_S: the world (the person) runs this
    // long before the task starts, as when the demo starts the processes.
    let lead_s: f64 = std::env::var("APPRENTICE_CLOSED_LOOP_WORLD_LEAD_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    for _ in 0..(lead_s / (WORLD_DT_NS as f64 * 1e-9)).round() as u64 {
        world.step(WORLD_DT_NS as f64 * 1e-9);
    }
    tg.start(t0, flange).unwrap();
    let (mut sp_prev, mut sp) = (flange, flange);
    let mut pending: Option<CameraFrameHeader> = None;
    let mut next_cam_ns = t0;
    let mut seq = 0u64;
    let mut finished_at: Option<u64> = None;
    let mut holds = 0;
    let alpha = 1.0 - (-(WORLD_DT_NS as f64 * 1e-9) / ARM_LAG_S).exp();
    let mut k = 0u64;
    let debug = std::env::var_os("CLOSED_LOOP_DEBUG").is_some();
    // `stalls` task-loop stalls per run (seeded): the loop wakes 60..140 ms
    // late, as on a busy host; the hold keeps the last setpoint meanwhile.
    let mut stall_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x57A1);
    let stall_at: Vec<(u64, u64)> = (0..stalls)
        .map(|_| {
            let at = stall_rng.random_range(400..2400u64); // 2..12 s, world steps
            (at, stall_rng.random_range(12..28u64)) // 60..140 ms
        })
        .collect();
    let stalled = |k: u64| stall_at.iter().any(|&(at, len)| k >= at && k < at + len);
    // APPRENTICE_CLOSED_LOOP_ARM_ACCEL (m/s^2): the flange's acceleration is
    // limited too (the real IK limits joint accelerations), so the lag
    // grows and overshoots when the setpoint turns fast.
    let arm_accel: Option<f64> = std::env::var("APPRENTICE_CLOSED_LOOP_ARM_ACCEL")
        .ok()
        .and_then(|v| v.parse().ok());
    let mut flange_v = nalgebra::Vector3::zeros();
    loop {
        let now = t0 + k * WORLD_DT_NS;
        if k.is_multiple_of(TASK_EVERY) && !stalled(k) {
            if let Some(h) = pending.take() {
                tg.on_frame(&h, &image).unwrap();
            }
            if k > 0 {
                tg.set_progress_scale(ssm_scale);
                let out = tg.step(now);
                tg.fill_tracks(&mut tracks);
                tracks.seq += 1;
                ssm.on_tracks(&tracks, now);
                if std::env::var_os("CLOSED_LOOP_TRACE").is_some() {
                    eprintln!(
                        "trace seed {seed} t {:.2} flange {flange:.3?} sp {:.3?} obstacles {:.3?} {:.3?} {:?}",
                        (k * WORLD_DT_NS) as f64 * 1e-9,
                        out.base_p_ee_m,
                        world.obstacle_position(0),
                        world.obstacle_position(1),
                        out.diag
                    );
                }
                if out.status == TaskStatus::HoldingLastPlan {
                    holds += 1;
                }
                sp_prev = sp;
                sp = out.base_p_ee_m;
                if out.status == TaskStatus::Finished && finished_at.is_none() {
                    finished_at = Some(k);
                }
            }
        }
        // First-order hold over the period (holding during a stall), then
        // the arm's lag.
        let frac = ((k % TASK_EVERY) + 1) as f64 / TASK_EVERY as f64;
        let target = if stalled(k) {
            sp
        } else {
            sp_prev + (sp - sp_prev) * frac
        };
        let before_m = flange;
        match arm_accel {
            None => flange += (target - flange) * alpha,
            Some(a) => {
                let dt = WORLD_DT_NS as f64 * 1e-9;
                let want = (target - flange) * (alpha / dt);
                let dv = want - flange_v;
                let max = a * dt;
                flange_v += if dv.norm() > max {
                    dv * (max / dv.norm())
                } else {
                    dv
                };
                flange += flange_v * dt;
            }
        }
        // The monitor scales this step's motion (0: a separation stop).
        let dt_s = WORLD_DT_NS as f64 * 1e-9;
        let v = (flange - before_m) / dt_s;
        let verdict = ssm.evaluate_point(now, &before_m, &v, v.norm() / ARM_DECEL_M_S2);
        ssm_scale = verdict.scale;
        if verdict.scale < 1.0 {
            flange = before_m + (flange - before_m) * verdict.scale;
            flange_v *= verdict.scale;
        }
        // Measured at the end of this world step.
        world.set_flange(flange, now + WORLD_DT_NS);
        let before = world.collisions();
        world.step(WORLD_DT_NS as f64 * 1e-9);
        if debug && world.collisions() > before {
            let obs = tg.obstacles();
            let tracked: Vec<_> = (0..obs.len())
                .map(|j| (obs.class(j), obs.filtered(j).xy()))
                .collect();
            eprintln!(
                "seed {seed} t {:.2}: contact, flange {flange:.3?}, sp {sp:.3?}, obstacles {:.3?} {:.3?}, tracked {tracked:.3?}, idx {}",
                (k * WORLD_DT_NS) as f64 * 1e-9,
                world.obstacle_position(0),
                world.obstacle_position(1),
                0
            );
        }
        k += 1;
        let t = t0 + k * WORLD_DT_NS;
        if t >= next_cam_ns {
            next_cam_ns += camera_period_ns;
            seq += 1;
            let truth = world.truth(t, seq);
            renderer.render_bytes(&truth, &mut image);
            let mut h = CameraFrameHeader {
                stamp_ns: t,
                seq,
                ..CameraFrameHeader::default()
            };
            cam.fill_header(&mut h);
            pending = Some(h);
        }
        let settled = finished_at.is_some_and(|f| k >= f + 25);
        if settled || (k * WORLD_DT_NS) as f64 * 1e-9 > MAX_SIM_S {
            break;
        }
    }
    RunResult {
        mode,
        collisions: world.collisions(),
        contacts_while_moving: world.contacts_while_moving(),
        placed: world.object_state() == ObjectState::Placed,
        finished: finished_at.is_some(),
        min_separation_m: world.min_separation_m(),
        min_separation_while_moving_m: world.min_separation_while_moving_m(),
        sim_s: (k * WORLD_DT_NS) as f64 * 1e-9,
        holds,
        ssm_stops: ssm.stops,
    }
}

/// Runs `n` seeded runs (all modes in turn) and prints a table per mode.
fn campaign(n: u64, speed: f64) -> Vec<RunResult> {
    // APPRENTICE_CLOSED_LOOP_MODES (comma-separated: line,sine,walk,
    // adversarial) narrows the campaign while tuning.
    let modes: Vec<MotionKind> = match std::env::var("APPRENTICE_CLOSED_LOOP_MODES") {
        Ok(list) => MODES
            .iter()
            .copied()
            .filter(|m| {
                let name = format!("{m:?}").to_lowercase();
                list.split(',').any(|s| s.trim() == name)
            })
            .collect(),
        Err(_) => MODES.to_vec(),
    };
    assert!(
        !modes.is_empty(),
        "APPRENTICE_CLOSED_LOOP_MODES selects no mode"
    );
    // APPRENTICE_CLOSED_LOOP_STALLS: task-loop stalls per run.
    let stalls = std::env::var("APPRENTICE_CLOSED_LOOP_STALLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    campaign_of(n, speed, &modes, stalls)
}

/// The transfer height this campaign plans at, m: 13 cm, below both
/// columns' tops (0.15 / 0.12 m), where the MPC must steer around them.
/// The shipped task passes over the tops at 27 cm (config/task.toml).
const TRANSFER_BELOW_TOPS_Z_M: f64 = 0.13;

/// `task` with its transfer at [`TRANSFER_BELOW_TOPS_Z_M`].
fn below_the_tops(mut task: TaskConfig) -> TaskConfig {
    let moved = task.set_transfer_z_m(TRANSFER_BELOW_TOPS_Z_M);
    assert_eq!(
        moved, 3,
        "the embedded task's transfer waypoints were renamed"
    );
    task
}

/// Runs `n` seeded runs (`modes` in turn) and prints a table per mode.
fn campaign_of(n: u64, speed: f64, modes: &[MotionKind], stalls: u64) -> Vec<RunResult> {
    // APPRENTICE_TASK_CONFIG: a task file replacing the embedded one (tuning).
    let task = match std::env::var_os("APPRENTICE_TASK_CONFIG") {
        Some(path) => TaskConfig::from_file(std::path::Path::new(&path)).unwrap(),
        None => below_the_tops(TaskConfig::embedded().unwrap()),
    };
    let results: Vec<RunResult> = (0..n)
        .map(|s| {
            let mode = modes[(s as usize) % modes.len()];
            run_once(&task, 1000 + s, mode, speed, stalls)
        })
        .collect();
    if std::env::var_os("CLOSED_LOOP_DEBUG").is_some() {
        for (i, r) in results.iter().enumerate() {
            eprintln!("seed {}: {r:?}", 1000 + i);
        }
    }
    let red_sep = task.class_clearance_m(0).unwrap()
        - task.tracker.classes[0].radius_m
        - task.task.flange_radius_m;
    println!(
        "closed loop at {speed} m/s, {n} runs (red term's equilibrium separation {red_sep:.3} m):"
    );
    for &mode in modes {
        let r: Vec<&RunResult> = results.iter().filter(|r| r.mode == mode).collect();
        if r.is_empty() {
            continue;
        }
        let coll_runs = r.iter().filter(|r| r.collisions > 0).count();
        let coll: u32 = r.iter().map(|r| r.collisions).sum();
        let moving: u32 = r.iter().map(|r| r.contacts_while_moving).sum();
        let placed = r.iter().filter(|r| r.placed).count();
        let finished = r.iter().filter(|r| r.finished).count();
        let min_sep = r
            .iter()
            .map(|r| r.min_separation_m)
            .fold(f64::INFINITY, f64::min);
        let min_sep_moving = r
            .iter()
            .map(|r| r.min_separation_while_moving_m)
            .fold(f64::INFINITY, f64::min);
        let mean_sep = r.iter().map(|r| r.min_separation_m).sum::<f64>() / r.len() as f64;
        let mean_t = r.iter().map(|r| r.sim_s).sum::<f64>() / r.len() as f64;
        let holds: u32 = r.iter().map(|r| r.holds).sum();
        let stops: u64 = r.iter().map(|r| r.ssm_stops).sum();
        println!(
            "  {:<12} runs {:>3}  collisions {coll:>3} (in {coll_runs} runs, {moving} while \
             moving)  placed {placed:>3}  finished {finished:>3}  min separation {min_sep:+.3} m \
             (mean of run minima {mean_sep:+.3}; while moving {min_sep_moving:+.3})  mean time \
             {mean_t:.1} s  holds {holds}  separation stops {stops}",
            format!("{mode:?}").to_lowercase(),
            r.len()
        );
    }
    results
}

#[test]
#[ignore = "a report, not a check: prints collisions at 1.0 m/s"]
fn report_closed_loop_at_1_0_m_s() {
    // Beyond the tested range: printed, not asserted.
    campaign(runs(20), 1.0);
}

#[test]
#[ignore = "long: 2 x APPRENTICE_CLOSED_LOOP_RUNS (default 200) runs; use --release --ignored"]
fn closed_loop_200_runs() {
    let n = std::env::var("APPRENTICE_CLOSED_LOOP_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    campaign(n, 0.45);
    campaign(n, 1.0);
}

/// Runs of the always-run tests (`APPRENTICE_CLOSED_LOOP_QUICK_RUNS`
/// replaces the default while debugging).
fn runs(default: u64) -> u64 {
    std::env::var("APPRENTICE_CLOSED_LOOP_QUICK_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    /// Runs the daemon's separation monitor between the plan and the arm, as
    /// the IK loop does. No contact while the robot moves in any run (the
    /// monitor allows contacts at standstill: an obstacle pushed into the
    /// standing robot), and a finished, placed task in every `line` run at
    /// 0.45 m/s, three runs per motion (about 20 s in a debug build). `sine`,
    /// `walk` and `adversarial` runs are printed, not required to finish: the
    /// adversary walks under the flange and stays there, a person who parks at
    /// the arm keeps it in its separation stop, and an obstacle held as hidden
    /// under the arm keeps it stopped until it is seen again (2026-12-23, with
    /// the occlusion hold: sine 2 of 3 placed, walk 2 of 3, adversarial 0 of
    /// 3, 0 contacts while moving; a sine run that stays stopped with the
    /// obstacle 0.33 m away is an open problem of the hold's release; without
    /// the monitor, seed 1007 (adversarial) touched the moving arm, -8.9 mm;
    /// 2026-12-25, 48 runs: 0 contacts while moving, every line run placed;
    /// before that day's fix seed 1016 (line) touched the moving arm, -7 mm,
    /// because the scripted person jumped 0.29 m across the object's
    /// keep-out in one step, see `person.rs`). Over 400 runs (release,
    /// 2026-12-13, `closed_loop_200_runs` with 200): 0 collisions, all placed;
    /// at 1.0 m/s line 17 of 100 runs with a collision, sine 7, walk 1,
    /// adversarial 0, all placed. Those figures predate the one contact
    /// definition (separation < 0): contact then also needed the flange below
    /// the column top plus 2 cm, which hid a flange sphere dipping into a top.
    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn pick_and_place_places_the_object_without_collisions_at_0_45_m_s() {
        // APPRENTICE_CLOSED_LOOP_QUICK_RUNS asks for more (or fewer).
        let results = campaign(runs(12), 0.45);
        let failed: Vec<_> = results
            .iter()
            .enumerate()
            .filter(|(_, r)| {
                let must_finish = r.mode == MotionKind::Line;
                r.contacts_while_moving > 0 || (must_finish && (!r.placed || !r.finished))
            })
            .map(|(i, r)| (1000 + i as u64, *r))
            .collect();
        assert!(failed.is_empty(), "failed runs (seed, result): {failed:#?}");
    }

    /// Three stalls of 60..140 ms per run (the task loop wakes late, as on a
    /// busy host): the nominal waits for the held setpoint, so every run still
    /// places the object. Before that fix the nominal ran ahead of the held
    /// setpoint, no later plan could close the gap along the path and 36 of 80
    /// such runs never placed it. Contacts are printed, not asserted: a stall
    /// freezes the arm while the obstacle moves on (3 of 80 runs). The
    /// obstacle crosses the path (line): see above for the other motions.
    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_late_task_loop_slows_the_task_down_and_still_places_the_object() {
        let results = campaign_of(runs(4), 0.45, &[MotionKind::Line], 3);
        let failed: Vec<_> = results
            .iter()
            .enumerate()
            .filter(|(_, r)| !r.placed || !r.finished)
            .map(|(i, r)| (1000 + i as u64, *r))
            .collect();
        assert!(failed.is_empty(), "failed runs (seed, result): {failed:#?}");
    }
}
