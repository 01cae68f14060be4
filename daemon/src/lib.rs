//! # apprentice-daemon
//!
//! The controller daemon: a hard-real-time IK loop (250 Hz by default), a
//! soft-real-time task-generation loop (50 Hz) and a non-RT thread for status
//! and requests. The pure algorithm modules ([`robot`], [`ik`], [`safety`],
//! [`tgp`]) import neither iceoryx2 nor the OS; [`bus`] holds the iceoryx2
//! ports and [`rt`] the thread and clock set-up.
#![warn(missing_docs)]

pub mod bus;
pub mod command_check;
pub mod config;
pub mod exact;
pub mod files;
pub mod handoff;
pub mod ik;
pub mod ik_cycle;
pub mod ik_loop;
pub mod lockstep;
pub mod numeric;
pub mod progress;
pub mod robot;
pub mod rt;
pub mod safety;
pub mod task_loop;
pub mod tgp;
pub mod threads;
