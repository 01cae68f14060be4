//! The learner's integration tests, one module per file, in one test
//! binary: one link instead of one per file (21 before). A file's tests
//! run with `cargo test -p apprentice-learner --test learner <file>::`.

mod demo_store;
mod dmp_golden;
mod dtw_golden;
mod emulation;
mod emulation_independent;
mod gp_golden;
mod grasp_arm;
mod iedl_decide;
mod iedl_fixed_object;
mod iedl_gp;
mod iedl_imitation;
mod iedl_workspace;
mod lift_calibration;
mod lift_continuous;
mod lift_fig8_variants;
mod lift_frames;
mod lift_gmm;
mod lift_qlearn;
mod lift_reach_files;
mod nominal;
mod pipeline;
mod plots;
