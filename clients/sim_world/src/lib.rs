//! # apprentice-sim-world
//!
//! The simulated scene of the pick-and-place experiment (paper sections 5-6:
//! the robot picks an object and places it in a box while a person moves
//! cylindrical obstacles over the table): a table in front of the robot, the
//! object, the goal box, obstacles of several classes moved by a scripted
//! "person", a synthetic top-down RGB camera, and the ground truth
//! ([`shm_schemas::WorldTruth`], for evaluation and tests only).
//!
//! Library part, pure (no IPC, no OS): [`config`] (the scene file
//! `config/world.toml`), [`person`] (the obstacle motions), [`world`] (state,
//! contacts, grasp / place), [`render`] (the camera image). The binary
//! `apprentice-sim-world` wires them to the bus.
//!
//! Frames: everything is in the robot base frame (`base`, the URDF root), m.
//! The table top is the plane z = `table.z_m` (0 in the default scene: the
//! Panda stands on the table top), x 0.2..0.8 m ahead of the robot, y
//! -0.4..0.4 m. The camera is [`PinholeCamera::top_down`] 1.5 m above
//! (0.5, 0): image right = base -y, image down = base -x.
//!
//! [`PinholeCamera::top_down`]: apprentice_daemon::tgp::camera::PinholeCamera::top_down
//!
//! ```
//! use apprentice_sim_world::config::{Overrides, WorldConfig};
//! use apprentice_sim_world::render::Renderer;
//! use apprentice_sim_world::world::World;
//!
//! let cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
//! let mut world = World::new(&cfg);
//! world.step(0.005);
//! let truth = world.truth(0, 0);
//! let mut renderer = Renderer::new(&cfg, cfg.seed);
//! let mut image = vec![0u8; renderer.frame_len()];
//! renderer.render_bytes(&truth, &mut image);
//! assert_eq!(image.len(), 320 * 240 * 3);
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod grasp;
pub mod person;
pub mod render;
pub mod trigger;
pub mod world;
