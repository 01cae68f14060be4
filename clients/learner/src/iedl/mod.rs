//! Interactive expected-deviation learning (papers 000 and 001): the robot
//! itself decides, situation by situation, whether it knows enough to
//! practise safely or must ask for a demonstration.
//!
//! - [`gp`]: GP regression with an ARD RBF kernel over the joint
//!   state-action space (paper 000, eq. 1-3), updated incrementally as
//!   trials arrive (the Cholesky factor is extended, never refactored), with
//!   the gradients of the mean and standard deviation the Rprop searches
//!   need.
//! - [`mixture`]: one GP per outcome (success, failure) combined as a
//!   Gaussian mixture, for the piecewise grasp reward.
//! - [`deviation`]: expected improvement and degradation in closed form
//!   (eq. 4-5) and the expected improved and degraded values (eq. 6).
//! - [`decide`]: the best known action (eq. 7-8), ask or practise (delta),
//!   the safe improvement step on g(x) (eq. 9) with goal-directed eta and
//!   the escape from local maxima.
//! - [`experiment`], [`grasp`], [`primitive`], [`imitation`], [`tracking`]:
//!   the grasp task and its experiments, run headless or in [`arm_world`]
//!   (the daemon's IK and the servo in process, lockstep); [`trial`] is
//!   what that world and the bus world (`crate::bus::grasp_world`) share.
//!
//! Pure: no IPC, no OS.

pub mod arm_world;
pub mod decide;
pub mod deviation;
pub mod experiment;
pub mod gp;
pub mod grasp;
pub mod imitation;
pub mod mixture;
pub mod primitive;
pub mod tracking;
pub mod trial;
