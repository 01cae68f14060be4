//! Replacing the task model (nominal trajectory and obstacle terms) of a
//! running [`TaskGenerator`](super::TaskGenerator) at a cycle boundary.
