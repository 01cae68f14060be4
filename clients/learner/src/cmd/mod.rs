//! The subcommands of `apprentice-learner`, one module per paper.

pub(crate) mod demos;
pub(crate) mod grasp;
pub(crate) mod lift;
