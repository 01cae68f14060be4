//! The learner's side of the bus (the only part that talks to the daemon
//! and the scene): task models to the daemon ([`handoff`]), commands and
//! status ([`daemon_client`]), the grasp task through the real processes
//! ([`grasp_world`], papers 000/001), and a teacher's demonstration ports
//! ([`teacher_ports`]).

pub mod daemon_client;
pub mod grasp_world;
pub mod handoff;
pub mod teacher_ports;

use crate::iedl::experiment::ExperimentError;

/// A bus error as an experiment's world error.
pub(crate) fn bus(e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::World(e.to_string())
}

/// A port error (`what` failed) as an experiment's world error.
pub(crate) fn port<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> ExperimentError {
    move |e| ExperimentError::World(format!("{what}: {e:?}"))
}
