//! # apprentice-sim-servo
//!
//! A simulated joint servo for Apprentice: it stands in for the robot's joint
//! controller, reads [`shm_schemas::JointCommand`] and publishes
//! [`shm_schemas::JointState`], so the daemon can be run and tested without
//! hardware.
//!
//! The library is the pure part (no IPC, no OS calls), unit-tested on its own:
//!
//! - [`dynamics`]: per-joint second-order position servo integrated at 1 kHz,
//!   with acceleration / velocity / position / effort limits, command
//!   validation and the command watchdog.
//! - [`fault`]: fault injection on the published state (latency delay line,
//!   seeded Gaussian noise, dropped samples, freeze), for tests of the daemon's
//!   safety layer.
//! - [`lockstep`]: the same servo in the daemon's in-process stack
//!   ([`apprentice_daemon::lockstep`]), stepped on simulated time.
//! - [`setup`]: parsing and validation of the process arguments that are not
//!   plain numbers (joint lists, the initial position).
//!
//! `src/main.rs` only wires these to the bus (iceoryx2) and the deadline clock.
//!
//! ```
//! use apprentice_sim_servo::dynamics::{Servo, ServoLimits, ServoParams};
//! use shm_schemas::{JointCommand, JointCommandMode};
//!
//! let limits = ServoLimits::uniform(2, -1.0, 1.0, 2.0, 50.0);
//! let mut servo = Servo::new(ServoParams::default(), limits, 2, &[0.0, 0.0]).unwrap();
//! let mut now_ns = 0;
//! // The daemon streams commands at 250 Hz; the servo steps at 1 kHz.
//! for k in 0..500u64 {
//!     if k % 4 == 0 {
//!         let mut cmd = JointCommand { seq: k + 1, stamp_ns: now_ns, joint_count: 2, ..JointCommand::default() };
//!         cmd.mode = JointCommandMode::Position as u32;
//!         cmd.q_rad[0] = 0.01;
//!         servo.apply_command(&cmd, now_ns).unwrap();
//!     }
//!     now_ns += 1_000_000;
//!     servo.step(now_ns);
//! }
//! assert!((servo.q()[0] - 0.01).abs() < 1e-6);
//! ```
#![warn(missing_docs)]

pub mod dynamics;
pub mod fault;
pub mod lockstep;
pub mod setup;
