//! Obstacle estimation between the tracker and the MPC: one Kalman track
//! per confirmed tracker track, its prediction over the horizon and the
//! feed-forward samples of eq. 6 (paper 002), written into the MPC's
//! obstacle buffer. The task pipeline ([`super::pipeline::TaskGenerator`])
//! and the `tgp` bench run this one estimator.
//!
//! A track is born at its first measurement (with the tracker's smoothed
//! velocity as the prior, where it has one) and dies when the tracker
//! drops it. A measurement is fused at the next
//! [`advance`](ObstacleEstimator::advance), moved to that instant by the filter's
//! velocity (at most 0.2 s), so the filter runs on the task clock.
//!
//! Pure: no IPC, no OS.

use nalgebra::Vector3;

use super::kalman::{
    CvModel, KalmanConfig, KalmanConfigError, KalmanTrack, Position, Prediction, UncertaintySampler,
};
use super::mpc::PredictedObstacles;
use super::tracker::{MAX_TRACKS, TrackerOutput};

/// One Kalman track.
#[derive(Debug, Clone, Copy)]
pub struct Slot {
    /// The tracker's track id.
    pub id: u32,
    /// Its class.
    pub class_id: usize,
    /// The filter.
    pub track: KalmanTrack,
    /// Newest measurement not yet fused: position and stamp.
    pending: Option<(Position, u64)>,
    /// Seen by the tracker in its last output.
    alive: bool,
    /// Stamp of the newest measurement fused (its birth's before any), ns.
    pub measured_ns: u64,
}

/// The Kalman tracks of the confirmed obstacles; see the module docs.
#[derive(Debug)]
pub struct ObstacleEstimator {
    model: CvModel,
    sampler: UncertaintySampler,
    slots: [Option<Slot>; MAX_TRACKS],
    prediction: Box<Prediction>,
    classes: usize,
    dropped: u64,
    /// Newest frame absorbed, fused at the next `advance`, ns.
    pending_frame_ns: u64,
    fused_frame_stamp_ns: u64,
}

impl ObstacleEstimator {
    /// An estimator for tracker classes `0..classes` (allocates the
    /// prediction scratch once).
    pub fn new(kalman: &KalmanConfig, classes: usize) -> Result<Self, KalmanConfigError> {
        Ok(Self {
            model: CvModel::new(kalman)?,
            sampler: UncertaintySampler::new(kalman)?,
            slots: [None; MAX_TRACKS],
            prediction: Box::default(),
            classes,
            dropped: 0,
            pending_frame_ns: 0,
            fused_frame_stamp_ns: 0,
        })
    }

    /// Takes the tracker's output: a new confirmed track gets a Kalman
    /// track, a known one its newest measurement (fused at the next
    /// [`advance`](Self::advance)), a dropped one is forgotten.
    ///
    /// # Real-time
    /// No allocation.
    pub fn absorb(&mut self, out: &TrackerOutput) {
        self.pending_frame_ns = self.pending_frame_ns.max(out.stamp_ns);
        for s in self.slots.iter_mut().flatten() {
            s.alive = false;
        }
        for t in out.tracks() {
            let class_id = t.class_id as usize;
            if class_id >= self.classes {
                continue;
            }
            let z = t.measured_base_p_m.map(|p| Position::new(p.x, p.y));
            if let Some(s) = self.slots.iter_mut().flatten().find(|s| s.id == t.id) {
                s.alive = true;
                if let Some(z) = z {
                    s.pending = Some((z, out.stamp_ns));
                }
                continue;
            }
            // Born: start at the measurement (or the tracker's estimate).
            let z0 = z.unwrap_or(Position::new(t.base_p_m.x, t.base_p_m.y));
            if !(z0.x.is_finite() && z0.y.is_finite()) {
                continue;
            }
            let mut track = KalmanTrack::from_measurement(&self.model, &z0);
            // The tracker's smoothed velocity is a better prior than zero.
            let v = t.base_v_m_s;
            if v.iter().all(|c| c.is_finite()) {
                let x = nalgebra::Vector4::new(z0.x, z0.y, v.x, v.y);
                track = KalmanTrack::from_state(&self.model, &x, &self.model.initial_covariance());
            }
            if let Some(free) = self.slots.iter_mut().find(|s| s.is_none()) {
                *free = Some(Slot {
                    id: t.id,
                    class_id,
                    track,
                    pending: None,
                    alive: true,
                    measured_ns: out.stamp_ns,
                });
            } else {
                self.dropped += 1;
            }
        }
        for s in self.slots.iter_mut() {
            if s.is_some_and(|s| !s.alive) {
                *s = None;
            }
        }
    }

    /// `periods` Kalman predictions, then the update with each track's
    /// pending measurement moved to `now_ns`; a refused one (not finite)
    /// leaves the track coasting.
    ///
    /// # Real-time
    /// No allocation.
    pub fn advance(&mut self, now_ns: u64, periods: u64) {
        // Every frame counts, measured or not: a frame in which the arm
        // hides the only column still says that column went unmeasured.
        self.fused_frame_stamp_ns = self.fused_frame_stamp_ns.max(self.pending_frame_ns);
        for slot in self.slots.iter_mut().flatten() {
            for _ in 0..periods {
                slot.track.predict();
            }
            if let Some((z, stamp_ns)) = slot.pending.take() {
                let age_s = now_ns.saturating_sub(stamp_ns) as f64 * 1e-9;
                let z_now = z + slot.track.velocity_m_s() * age_s.min(0.2);
                if slot.track.update(&z_now).is_ok() {
                    slot.measured_ns = slot.measured_ns.max(stamp_ns);
                }
            }
        }
    }

    /// Clears `obstacles` and fills it with every track's filtered position
    /// and its feed-forward samples at table height `table_z_m`; a track
    /// the buffer has no room for is counted as dropped.
    ///
    /// # Real-time
    /// No allocation.
    pub fn fill(&mut self, obstacles: &mut PredictedObstacles, table_z_m: f64) {
        obstacles.clear();
        let horizon = obstacles.horizon_steps();
        for slot in self.slots.iter().flatten() {
            let p = slot.track.position_m();
            if !(p.x.is_finite() && p.y.is_finite()) {
                continue;
            }
            let Ok(j) = obstacles.push(slot.class_id, Vector3::new(p.x, p.y, table_z_m)) else {
                self.dropped += 1;
                continue;
            };
            self.sampler
                .predict_and_sample(&slot.track, &mut *self.prediction);
            let steps = self.prediction.steps().min(horizon);
            for t in 1..=steps {
                let src = self.prediction.samples_m(t);
                let dst = obstacles.samples_mut(j, t);
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = Vector3::new(s.x, s.y, table_z_m);
                }
            }
        }
    }

    /// The live tracks.
    pub fn tracks(&self) -> impl Iterator<Item = &Slot> {
        self.slots.iter().flatten()
    }

    /// Tracks dropped for want of room (a Kalman slot or the MPC's buffer)
    /// since the last [`reset_dropped`](Self::reset_dropped).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Restarts the dropped count.
    pub fn reset_dropped(&mut self) {
        self.dropped = 0;
    }

    /// Stamp of the newest camera frame fused (0: none yet), ns: the newest
    /// frame the tracker processed before the last
    /// [`advance`](Self::advance), whether or not it measured any track.
    pub fn fused_frame_stamp_ns(&self) -> u64 {
        self.fused_frame_stamp_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tgp::tracker::TrackEstimate;

    const MS: u64 = 1_000_000;

    fn column(measured: bool) -> TrackEstimate {
        let p = Vector3::new(0.4, 0.1, 0.0);
        TrackEstimate {
            id: 1,
            class_id: 0,
            measured_base_p_m: measured.then_some(p),
            base_p_m: p,
            ..TrackEstimate::default()
        }
    }

    #[test]
    fn a_frame_that_measures_no_track_still_advances_the_fused_frame_stamp() {
        let mut e = ObstacleEstimator::new(&KalmanConfig::default(), 2).unwrap();
        e.absorb(&TrackerOutput::with_tracks(100 * MS, &[column(true)]));
        e.advance(100 * MS, 1);
        assert_eq!(e.fused_frame_stamp_ns(), 100 * MS);
        assert_eq!(e.tracks().next().unwrap().measured_ns, 100 * MS);
        // The arm hides the only column: the tracker coasts it.
        e.absorb(&TrackerOutput::with_tracks(133 * MS, &[column(false)]));
        assert_eq!(e.fused_frame_stamp_ns(), 100 * MS, "fused at advance");
        e.advance(140 * MS, 1);
        assert_eq!(e.fused_frame_stamp_ns(), 133 * MS);
        let slot = e.tracks().next().unwrap();
        assert_eq!(slot.measured_ns, 100 * MS);
        assert!(
            slot.measured_ns < e.fused_frame_stamp_ns(),
            "unmeasured in the newest frame"
        );
        // Seen again: measured in the newest frame.
        e.absorb(&TrackerOutput::with_tracks(166 * MS, &[column(true)]));
        e.advance(170 * MS, 1);
        assert_eq!(e.fused_frame_stamp_ns(), 166 * MS);
        assert_eq!(e.tracks().next().unwrap().measured_ns, 166 * MS);
    }
}
