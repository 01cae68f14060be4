//! The headless grasp world with the arm in the loop (`grasp_arm`): the
//! daemon's loops and the sim-servo's dynamics in lockstep. What it must
//! show: what the poses cannot (a primitive the arm does not finish), the
//! poses' verdict wherever the arm does follow, and the same result on
//! every run.

use std::cell::RefCell;
use std::rc::Rc;

use apprentice_learner::iedl::arm_world::ArmWorld;
use apprentice_learner::iedl::experiment::{Workspace, run_workspace};
use apprentice_learner::iedl::tracking::STRETCHES;
use apprentice_learner::iedl::trial::BusTrial;

fn arm_run(cfg: &Workspace, seed: u64) -> (Vec<f64>, Vec<BusTrial>) {
    let log = Rc::new(RefCell::new(Vec::new()));
    let mut world = ArmWorld::embedded(cfg.teacher, log.clone()).unwrap();
    let t = run_workspace(cfg, seed, &mut world, |_| {}).unwrap();
    let rewards = t.iter().map(|x| x.reward).collect();
    let log = log.borrow().clone();
    (rewards, log)
}

#[test]
fn the_arm_fails_what_it_cannot_finish_and_agrees_with_the_poses_elsewhere() {
    // Seed 0's first 20 trials hold a primitive whose path the arm cannot
    // finish from the posture the approach leaves (the object at (0.544,
    // -0.205) m): the full system fails it as unreachable too
    // (docs/RESULTS.md). Each trial's log has the poses' verdict of the
    // same primitive beside the arm's.
    let cfg = Workspace {
        trials: 20,
        ..Workspace::default()
    };
    let (_, log) = arm_run(&cfg, 0);
    assert_eq!(log.len(), 20);
    let failed: Vec<&BusTrial> = log
        .iter()
        .filter(|t| t.result == "invalid" && t.headless_result == "grasped")
        .collect();
    assert!(!failed.is_empty(), "no trial the arm could not finish");
    for t in &failed {
        let why = t.daemon_error.as_deref().unwrap_or("");
        assert!(why.contains("unreachable"), "{t:?}");
        assert_eq!(t.reward, -1.0);
    }
    for t in log.iter().filter(|t| t.result == t.headless_result) {
        // The measured flange and the poses: a few mm of IK deviation.
        assert!((t.reward - t.headless_reward).abs() < 0.01, "{t:?}");
        assert!(STRETCHES.contains(&t.tracking_stretch), "{t:?}");
        assert!(t.tracking_error_m.is_finite(), "{t:?}");
    }
    // Every other trial agrees in outcome.
    assert_eq!(
        log.iter().filter(|t| t.result != t.headless_result).count(),
        failed.len()
    );
}

#[test]
fn a_run_with_the_arm_is_repeatable_to_the_bit() {
    let cfg = Workspace {
        trials: 6,
        ..Workspace::default()
    };
    let (a, log_a) = arm_run(&cfg, 3);
    let (b, log_b) = arm_run(&cfg, 3);
    assert_eq!(a, b);
    for (x, y) in log_a.iter().zip(&log_b) {
        assert_eq!(x.offset_m, y.offset_m);
        assert_eq!(x.tracking_stretch, y.tracking_stretch);
        assert_eq!(x.tracking_error_m.to_bits(), y.tracking_error_m.to_bits());
    }
}
