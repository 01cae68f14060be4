//! # apprentice-daemon
//!
//! The controller daemon (library part).
#![warn(missing_docs)]

pub mod ik;
pub mod robot;
