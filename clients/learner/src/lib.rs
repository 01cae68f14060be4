//! Learning from demonstrations (paper 002, sections 3-4): demonstrations
//! as data, the nominal trajectory by GP regression (mimicking), DMPs to new
//! goals (imitation), and obstacle terms learned from demonstrations with
//! DTW alignment (emulation).
//!
//! Pure (no IPC, no OS beyond reading and writing demonstration files)
//! except the bus modules: [`handoff`] (models to the daemon),
//! [`daemon_client`] (commands and status) and [`grasp_bus`] (the grasp
//! task through the real processes).

pub mod daemon_client;
pub mod demo;
pub mod dmp;
pub mod dtw;
pub mod emulation;
pub mod gp;
pub mod grasp_arm;
pub mod grasp_bus;
pub mod handoff;
pub mod iedl;
pub mod lift;
pub mod nominal;
pub mod pipeline;
pub mod plot;
pub mod teacher;

/// Whether `e` is about unusable input (exit code 2, docs/LIMITS.md): the
/// daemon crate's readers ([`apprentice_daemon::files::is_bad_input`]) and
/// this crate's (demonstration store, calibration pairs).
pub fn is_bad_input(e: &(dyn std::error::Error + 'static)) -> bool {
    apprentice_daemon::files::is_bad_input(e)
        || e.is::<demo::DemoError>()
        || e.is::<lift::calibration::CalibrationError>()
}
