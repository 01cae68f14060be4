//! Learning from demonstrations (paper 002, sections 3-4): demonstrations
//! as data ([`demo`]), the nominal trajectory by GP regression, mimicking
//! ([`gp`], [`nominal`]), DMPs to new goals, imitation ([`dmp`]), and
//! obstacle terms learned from demonstrations with DTW alignment, emulation
//! ([`dtw`], [`emulation`]); [`pipeline`] runs them from a demonstration
//! store to a task model, and [`teacher`] makes the simulated teacher's
//! demonstrations.
//!
//! Pure: no IPC, no OS beyond reading and writing demonstration files.

pub mod demo;
pub mod dmp;
pub mod dtw;
pub mod emulation;
pub mod gp;
pub mod nominal;
pub mod pipeline;
pub mod teacher;
