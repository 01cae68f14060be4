//! # apprentice-daemon
//!
//! The controller daemon (library part).
#![warn(missing_docs)]

pub mod robot;
