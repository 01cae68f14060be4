//! The plain data the daemon's threads hand each other: motion requests
//! and their goals, the boards the loops publish progress on, and the per-cycle
//! figures for the status.
//!
//! No bus and no thread here: the pure steps ([`crate::task_loop`],
//! [`crate::command_check`], [`crate::lockstep`]) and the threads
//! ([`crate::threads`]) both import this module, never each other.

use std::sync::atomic::{AtomicU64, Ordering, fence};

use nalgebra::Vector3;
use shm_schemas::{DaemonStatus, ErrorCode, ModelRejection, MotionState};

use crate::robot::JointVector;
use crate::tgp::pipeline::ModelError;

/// Per-cycle figures the IK thread hands to the non-RT thread.
#[derive(Debug, Clone, Copy)]
pub struct CycleSample {
    /// Wake-up lateness, ns.
    pub lateness_ns: u64,
    /// Compute time of the cycle, ns.
    pub compute_ns: u64,
    /// Deadlines skipped before this cycle.
    pub skipped: u64,
    /// The cycle finished after the next deadline.
    pub overrun: bool,
    /// What the cycle did.
    pub report: crate::ik_loop::CycleReport,
    /// Bus faults so far.
    pub io_faults: u64,
}

/// Per-cycle figures of the task thread.
#[derive(Debug, Clone, Copy)]
pub struct TaskCycleSample {
    /// Compute time of the cycle, ns.
    pub compute_ns: u64,
    /// The cycle finished after the next deadline.
    pub overrun: bool,
    /// Age of the newest fused camera frame at the cycle, ns (u64::MAX:
    /// none yet).
    pub frame_age_ns: u64,
    /// Camera frames lost between those seen, so far.
    pub frames_missed: u64,
    /// Camera frames too old or out of order on arrival, so far.
    pub frames_late: u64,
    /// The step's phases, ns: ingest, plan, publish (`TaskLoop::last_profile`).
    pub stage_ns: [u64; 3],
    /// Camera frames the step fused.
    pub frames: u32,
}

impl TaskCycleSample {
    /// The longest part of the cycle: one of the step's phases, or what
    /// the cycle spent outside the step (the trace's send).
    pub fn longest_stage(&self) -> shm_schemas::TaskStage {
        use shm_schemas::TaskStage;
        let outside = self.compute_ns.saturating_sub(self.stage_ns.iter().sum());
        let mut best = (TaskStage::Outside, outside);
        for (stage, ns) in [
            (TaskStage::Ingest, self.stage_ns[0]),
            (TaskStage::Plan, self.stage_ns[1]),
            (TaskStage::Publish, self.stage_ns[2]),
        ] {
            if ns >= best.1 {
                best = (stage, ns);
            }
        }
        best.0
    }
}

/// A motion for the task thread.
#[derive(Debug, Clone, Copy)]
pub struct MotionRequest {
    /// Id given by the non-RT thread.
    pub id: u64,
    /// Goal.
    pub goal: MotionGoal,
    /// Peak speed, m/s (None: default).
    pub speed_m_s: Option<f64>,
}

impl MotionRequest {
    /// A request with the next id of `next_id` (ids count up from 1).
    pub fn new(next_id: &mut u64, goal: MotionGoal, speed_m_s: Option<f64>) -> Self {
        let id = *next_id;
        *next_id += 1;
        Self {
            id,
            goal,
            speed_m_s,
        }
    }
}

/// Where a motion goes.
#[derive(Debug, Clone, Copy)]
pub enum MotionGoal {
    /// A flange pose (orientation `None`: keep the current one).
    Cartesian {
        /// Position, base frame, m.
        position_m: Vector3<f64>,
        /// Orientation, base frame.
        orientation: Option<nalgebra::UnitQuaternion<f64>>,
        /// Posture (joint solution found when checking reachability).
        posture_rad: JointVector,
    },
    /// A joint configuration.
    Joint {
        /// Joint goal, rad.
        q_rad: JointVector,
    },
    /// The configured task (pick-and-place): approach the nominal
    /// trajectory's start, then follow the task-generation pipeline.
    Task,
    /// A client's pose path (handed over in `Shared::paths`): approach its
    /// first pose, then play it at its timing.
    Path {
        /// The client's path id.
        path_id: u64,
        /// Posture at the first pose (found when checking reachability).
        posture_rad: JointVector,
    },
}

/// Progress of the current motion, written only by the task thread.
#[derive(Debug, Default)]
pub struct MotionBoard {
    /// id << 16 | state << 8 | error, in one word so readers never see the
    /// state of one motion with the id of another.
    packed: AtomicU64,
    goal_m: [AtomicU64; 3],
    position_error_m: AtomicU64,
    orientation_error_rad: AtomicU64,
}

impl MotionBoard {
    pub(crate) fn set(&self, id: u64, state: MotionState, error: ErrorCode) {
        let packed = (id << 16) | ((state as u64) << 8) | (error as u64 & 0xff);
        // SYNC: Release pairs with the Acquire in `read`: a reader that sees
        // this word sees the goal written before it.
        self.packed.store(packed, Ordering::Release);
    }

    pub(crate) fn set_goal(&self, goal_m: &Vector3<f64>) {
        for (slot, v) in self.goal_m.iter().zip(goal_m.iter()) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
    }

    pub(crate) fn set_errors(&self, position_m: f64, orientation_rad: f64) {
        self.position_error_m
            .store(position_m.to_bits(), Ordering::Relaxed);
        self.orientation_error_rad
            .store(orientation_rad.to_bits(), Ordering::Relaxed);
    }

    /// The motion's id, state, error, goal and distance to it, into the
    /// status fields that report them.
    pub fn read(&self, status: &mut DaemonStatus) {
        // SYNC: Acquire pairs with the Release in `set`.
        let packed = self.packed.load(Ordering::Acquire);
        status.motion_id = packed >> 16;
        status.motion_state = ((packed >> 8) & 0xff) as u32;
        status.motion_error = (packed & 0xff) as u32;
        for (dst, slot) in status.base_p_goal_m.iter_mut().zip(self.goal_m.iter()) {
            *dst = f64::from_bits(slot.load(Ordering::Relaxed));
        }
        status.goal_position_error_m =
            f64::from_bits(self.position_error_m.load(Ordering::Relaxed));
        status.goal_orientation_error_rad =
            f64::from_bits(self.orientation_error_rad.load(Ordering::Relaxed));
    }
}

/// What the task thread did with task models, for the status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelReport {
    /// Model in use (0: the built-in one).
    pub active_id: u64,
    /// Validated model waiting for the task to end (0: none).
    pub pending_id: u64,
    /// Models adopted since start.
    pub adopted: u64,
    /// Models refused since start.
    pub rejected: u64,
    /// Id of the last refused model.
    pub rejected_id: u64,
    /// [`ModelRejection`] of the last refusal, as u32.
    pub code: u32,
    /// Point or class index, -1 when none.
    pub index: i32,
    /// Axis or theta entry, -1 when none.
    pub axis: i32,
    /// Offending value.
    pub value: f64,
    /// Limit it broke.
    pub limit: f64,
}

impl ModelReport {
    const WORDS: usize = 10;

    fn to_words(self) -> [u64; Self::WORDS] {
        [
            self.active_id,
            self.pending_id,
            self.adopted,
            self.rejected,
            self.rejected_id,
            u64::from(self.code),
            u64::from(self.index as u32),
            u64::from(self.axis as u32),
            self.value.to_bits(),
            self.limit.to_bits(),
        ]
    }

    fn from_words(w: [u64; Self::WORDS]) -> Self {
        Self {
            active_id: w[0],
            pending_id: w[1],
            adopted: w[2],
            rejected: w[3],
            rejected_id: w[4],
            code: w[5] as u32,
            index: w[6] as u32 as i32,
            axis: w[7] as u32 as i32,
            value: f64::from_bits(w[8]),
            limit: f64::from_bits(w[9]),
        }
    }

    pub(crate) fn reject(&mut self, model_id: u64, e: &ModelError) {
        let w = e.to_wire();
        self.rejected += 1;
        self.rejected_id = model_id;
        self.code = w.code as u32;
        self.index = w.index;
        self.axis = w.axis;
        self.value = w.value;
        self.limit = w.limit;
    }

    /// Copies the report into the status fields.
    pub fn fill(&self, s: &mut DaemonStatus) {
        s.model_id = self.active_id;
        s.model_pending_id = self.pending_id;
        s.models_adopted = self.adopted;
        s.models_rejected = self.rejected;
        s.model_rejected_id = self.rejected_id;
        s.model_rejection = self.code;
        s.model_rejection_index = self.index;
        s.model_rejection_axis = self.axis;
        s.model_rejection_value = self.value;
        s.model_rejection_limit = self.limit;
    }
}

impl Default for ModelReport {
    fn default() -> Self {
        Self {
            active_id: 0,
            pending_id: 0,
            adopted: 0,
            rejected: 0,
            rejected_id: 0,
            code: ModelRejection::None as u32,
            index: -1,
            axis: -1,
            value: 0.0,
            limit: 0.0,
        }
    }
}

/// The task thread's [`ModelReport`] for the service thread: a seqlock
/// (one writer, the task thread; a reader retries while a write is under
/// way), so a status never mixes two reports.
#[derive(Debug, Default)]
pub struct ModelBoard {
    version: AtomicU64,
    words: [AtomicU64; ModelReport::WORDS],
}

impl ModelBoard {
    /// Publishes `r` (the task thread only).
    ///
    /// # Real-time
    /// No allocation, no lock: a dozen atomic stores.
    pub fn publish(&self, r: &ModelReport) {
        // SYNC: only the task thread writes: Relaxed load of its own counter.
        let v = self.version.load(Ordering::Relaxed);
        // SYNC: an odd version marks a write in progress. The Release fence
        // orders this store before the data stores below and pairs with the
        // reader's Acquire fence: a reader that saw any new data word sees
        // the odd (or a newer) version on its second load and retries.
        self.version.store(v.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, w) in self.words.iter().zip(r.to_words()) {
            // SYNC: Relaxed data stores, ordered by the fence and the
            // Release store around them.
            slot.store(w, Ordering::Relaxed);
        }
        // SYNC: Release pairs with the reader's first (Acquire) load: a
        // reader that sees this even version sees every data store above.
        self.version.store(v.wrapping_add(2), Ordering::Release);
    }

    /// A consistent copy of the newest report.
    pub fn read(&self) -> ModelReport {
        loop {
            // SYNC: Acquire pairs with the writer's final Release store.
            let v1 = self.version.load(Ordering::Acquire);
            if v1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            // SYNC: Relaxed data loads, checked by the version below.
            let w = std::array::from_fn(|i| self.words[i].load(Ordering::Relaxed));
            // SYNC: the Acquire fence keeps the data loads before the second
            // version load (pairs with the writer's Release fence).
            fence(Ordering::Acquire);
            // SYNC: Relaxed, ordered by the fence above.
            if self.version.load(Ordering::Relaxed) == v1 {
                return ModelReport::from_words(w);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn model_board_readers_never_see_a_torn_report() {
        let board = Arc::new(ModelBoard::default());
        let stop = Arc::new(AtomicBool::new(false));
        let writer = {
            let (board, stop) = (board.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut k = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    k += 1;
                    // Every field derived from k: a torn read mixes two k.
                    board.publish(&ModelReport {
                        active_id: k,
                        pending_id: k + 1,
                        adopted: k + 2,
                        rejected: k + 3,
                        rejected_id: k + 4,
                        code: k as u32,
                        index: k as i32,
                        axis: -(k as i32),
                        value: k as f64,
                        limit: -(k as f64),
                    });
                }
            })
        };
        // Wait for the writer's first report (the machine may be busy).
        let t0 = std::time::Instant::now();
        while board.read().active_id == 0 {
            assert!(t0.elapsed() < std::time::Duration::from_secs(10));
            std::thread::yield_now();
        }
        let mut seen = 0;
        for _ in 0..200_000 {
            let r = board.read();
            let k = r.active_id;
            if k == 0 {
                assert_eq!(r, ModelReport::from_words([0; ModelReport::WORDS]));
                continue;
            }
            seen += 1;
            assert_eq!(
                (r.pending_id, r.adopted, r.rejected, r.rejected_id),
                (k + 1, k + 2, k + 3, k + 4),
                "{r:?}"
            );
            assert_eq!((r.code, r.index, r.axis), (k as u32, k as i32, -(k as i32)));
            assert_eq!((r.value, r.limit), (k as f64, -(k as f64)));
        }
        stop.store(true, Ordering::Relaxed);
        writer.join().unwrap();
        assert!(seen > 0);
    }

    #[test]
    fn a_cycles_longest_stage_counts_the_time_outside_the_step() {
        use shm_schemas::TaskStage;
        let c = |compute_ns, stage_ns| TaskCycleSample {
            compute_ns,
            overrun: false,
            frame_age_ns: 0,
            frames_missed: 0,
            frames_late: 0,
            stage_ns,
            frames: 1,
        };
        assert_eq!(c(100, [60, 30, 5]).longest_stage(), TaskStage::Ingest);
        assert_eq!(c(100, [20, 70, 5]).longest_stage(), TaskStage::Plan);
        assert_eq!(c(100, [5, 5, 80]).longest_stage(), TaskStage::Publish);
        // 70 of 100 ns went to the trace's send, after the step.
        assert_eq!(c(100, [10, 10, 10]).longest_stage(), TaskStage::Outside);
        // Phases timed longer than the whole (clock reads straddle it):
        // no underflow.
        assert_eq!(c(10, [5, 20, 0]).longest_stage(), TaskStage::Plan);
    }
}
