//! The learner: one folder per paper.
//!
//! - [`lfd`]: learning from demonstrations (paper 002): GP nominal, DMP,
//!   DTW emulation, the pipeline to a task model.
//! - [`iedl`]: interactive expected-deviation learning (papers 000 and
//!   001): the grasp task's GP reward model, ask or practise, and the
//!   in-process arm world.
//! - [`lift`]: human-robot collaborative lifting (paper 003): calibration,
//!   GMM/GMR reaching, Q-learning to keep the table level.
//! - [`bus`]: the only part that talks to the daemon and the scene.
//! - [`plot`]: the SVG scaffold the three share.
//!
//! Pure (no IPC, no OS beyond reading and writing files) except [`bus`].

pub mod bus;
pub mod iedl;
pub mod lfd;
pub mod lift;
pub mod plot;

/// Whether `e` is about unusable input (exit code 2, docs/LIMITS.md): the
/// daemon crate's readers ([`apprentice_daemon::files::is_bad_input`]) and
/// this crate's (demonstration store, calibration pairs).
pub fn is_bad_input(e: &(dyn std::error::Error + 'static)) -> bool {
    apprentice_daemon::files::is_bad_input(e)
        || e.is::<lfd::demo::DemoError>()
        || e.is::<lift::calibration::CalibrationError>()
}
