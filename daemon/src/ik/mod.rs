//! Differential inverse kinematics.
//!
//! Pure: no IPC, no OS calls. Two entry points:
//!
//! - [`DiffIk::step`], the real-time step of the IK loop. Given the current
//!   commanded joint position and a Cartesian target (pose plus velocity
//!   feed-forward) it returns the next commanded joint position, guaranteed
//!   finite, inside the joint position limits and within the joint velocity
//!   limits. It is allocation-free and uses stack matrices only.
//! - [`solve`], the offline solver used by `apprentice kin ik` and by the
//!   daemon's reachability check. It iterates the same step from the seed and
//!   from deterministic pseudo-random restarts. Not real-time.
//!
//! # Frames
//!
//! `base_t_target` is the target flange pose in the robot base frame; the
//! velocity feed-forward and the pose error are expressed in the base frame
//! too. The orientation error is the rotation vector of
//! `R_target * R_flange^T` (base frame).
//!
//! # Example
//!
//! ```no_run
//! use apprentice_daemon::ik::{DiffIk, IkConfig, IkTarget};
//! use apprentice_daemon::robot::{JointVector, RobotModel};
//!
//! let model = RobotModel::builtin("panda").expect("built-in model");
//! let mut ik = DiffIk::new(&model, IkConfig::default());
//! let mut q = JointVector::zeros();
//! q.fixed_rows_mut::<7>(0).copy_from_slice(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]);
//! let mut base_t_target = model.fk(&q);
//! base_t_target.translation.vector.z -= 0.05;
//! let target = IkTarget::pose(base_t_target);
//! for _ in 0..1000 {
//!     q = ik.step(&q, &target).q_rad;
//! }
//! ```

mod config;
mod diff;
mod solve;

pub use config::IkConfig;
pub use diff::{DiffIk, IkOutput, IkTarget, pose_error};
pub use solve::{IkError, SolveOptions, SplitMix64, solve};
