//! # apprentice-recorder
//!
//! Records the Apprentice bus to MCAP: every pub/sub service of
//! `shm_schemas::services` (or a chosen few), with zstd chunks, in two views
//! per service:
//!
//! - an **exact** channel (`/apprentice/joint_state`, ...; message encoding
//!   `apprentice-repr-c`, schema encoding `apprentice-layout`) carrying each
//!   sample's `#[repr(C)]` bytes unchanged, with a schema naming the
//!   iceoryx2 type name, size, alignment and field layout ([`layout`]), for
//!   replay;
//! - **Foxglove** channels (`json` / `jsonschema`, [`foxglove`]) where a
//!   well-known schema fits: `foxglove.JointStates`, `foxglove.PoseInFrame`
//!   (flange by FK, setpoint), `foxglove.FrameTransforms` (`/tf`: the arm's
//!   links and the camera), `foxglove.SceneUpdate` (table, object, goal,
//!   obstacles; the task loop's obstacle estimates with their uncertainty
//!   and prediction; the task model's nominal path; a client's pose path;
//!   a demonstrated grasp), `foxglove.PosesInFrame` (the pose path),
//!   `foxglove.RawImage`, `foxglove.CameraCalibration`, and
//!   `apprentice.GraspOutcome` (a trial's reward, for plots).
//!
//! Times: `publish_time` = the sample's `stamp_ns` (CLOCK_MONOTONIC ns, as
//! every payload stamp), `log_time` = receive time on the wall clock (ns
//! since the Unix epoch: a viewer shows the recording at its date); the
//! metadata ([`meta`]) holds the wall-clock offset, the version, the git revision, the configuration and
//! the seeds; the robot URDF is an attachment.
//!
//! The recorder only subscribes ([`bus`]); samples go through a bounded
//! queue to the writer thread ([`record`]); what it misses or drops is
//! counted ([`stats`]) and written to `/recorder/stats`. Chunks are closed
//! every 0.5 s, so a killed recorder leaves its closed chunks readable.
//!
//! With `--format ros2` the file is a rosbag2 instead ([`ros2`]): profile
//! `ros2`, `cdr` channels with `ros2msg` schemas (`/joint_states`, `/tf`,
//! `/apprentice/status`, ...) that `ros2 bag` and rosbags read.
//!
//! [`replay`] (the `apprentice-replay` binary) reads a recording back
//! record by record and republishes its exact channels with their timing;
//! it and [`bus`] are the modules that import iceoryx2. Every reader of a
//! recording (replay, re-execution, `apprentice plot`) goes through
//! [`walk`], which bounds every length the file states.
//!
//! ```
//! use apprentice_recorder::catalog::{Service, select};
//! let chosen = select(&["camera/*".to_owned()]).unwrap();
//! assert_eq!(chosen, [Service::CameraTop]);
//! assert_eq!(chosen[0].exact_topic(), "/apprentice/camera/top");
//! ```
#![warn(missing_docs)]

pub mod bus;
pub mod catalog;
pub mod check;
pub mod foxglove;
pub mod layout;
pub mod meta;
pub mod record;
pub mod reexec;
pub mod replay;
pub mod ros2;
pub mod stats;
pub mod walk;
