//! The scripted "person" who moves an obstacle over the table.
//!
//! Positions are (x, y) on the table in the base frame, m. Every motion keeps
//! the obstacle's disc fully on the table and out of the keep-out regions
//! (the goal box, the resting object: solid things the person cannot push
//! an obstacle through), and never exceeds its speed. The
//! random walk is seeded: the same seed and the same step sizes give the
//! same trajectory.
//!
//! Pure: no IPC, no OS.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{
    Axis, DEFAULT_AMPLITUDE_M, DEFAULT_TURN_RATE, MotionKind, ObstacleConfig, TableConfig,
};

/// Rectangle the obstacle centre may occupy (the table shrunk by the radius).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lowest x, m.
    pub x_min_m: f64,
    /// Highest x, m.
    pub x_max_m: f64,
    /// Lowest y, m.
    pub y_min_m: f64,
    /// Highest y, m.
    pub y_max_m: f64,
}

impl Bounds {
    /// The table shrunk by `inset_m` on every side.
    pub fn of_table(t: &TableConfig, inset_m: f64) -> Self {
        Self {
            x_min_m: t.x_min_m + inset_m,
            x_max_m: t.x_max_m - inset_m,
            y_min_m: t.y_min_m + inset_m,
            y_max_m: t.y_max_m - inset_m,
        }
    }

    /// Is `p` inside (with a 1e-9 m slack)?
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x_min_m - 1e-9
            && p[0] <= self.x_max_m + 1e-9
            && p[1] >= self.y_min_m - 1e-9
            && p[1] <= self.y_max_m + 1e-9
    }

    /// A rectangle around `centre_m` with half sizes `half_m`, grown by
    /// `inflate_m` on every side.
    pub fn around(centre_m: [f64; 2], half_m: [f64; 2], inflate_m: f64) -> Self {
        Self {
            x_min_m: centre_m[0] - half_m[0] - inflate_m,
            x_max_m: centre_m[0] + half_m[0] + inflate_m,
            y_min_m: centre_m[1] - half_m[1] - inflate_m,
            y_max_m: centre_m[1] + half_m[1] + inflate_m,
        }
    }

    fn strictly_inside(&self, p: [f64; 2]) -> bool {
        p[0] > self.x_min_m && p[0] < self.x_max_m && p[1] > self.y_min_m && p[1] < self.y_max_m
    }

    /// A move from `old` to `new` that may not end strictly inside: the
    /// coordinate that crossed the edge on `old`'s side is stopped at that
    /// edge, so the centre slides along it (never farther than the move).
    /// From inside (`old` inside too) it leaves by the nearest edge.
    fn slide(&self, old: [f64; 2], new: [f64; 2]) -> [f64; 2] {
        if !self.strictly_inside(new) {
            return new;
        }
        // Candidates: (penetration of `new` past an edge, `new` stopped at
        // it), for the edges `old` is beyond; all four from inside.
        let x0 = (new[0] - self.x_min_m, [self.x_min_m, new[1]]);
        let x1 = (self.x_max_m - new[0], [self.x_max_m, new[1]]);
        let y0 = (new[1] - self.y_min_m, [new[0], self.y_min_m]);
        let y1 = (self.y_max_m - new[1], [new[0], self.y_max_m]);
        let beyond = [
            old[0] <= self.x_min_m,
            old[0] >= self.x_max_m,
            old[1] <= self.y_min_m,
            old[1] >= self.y_max_m,
        ];
        let from_inside = !beyond.iter().any(|b| *b);
        let mut best: Option<(f64, [f64; 2])> = None;
        for (c, b) in [x0, x1, y0, y1].into_iter().zip(beyond) {
            if (b || from_inside) && best.is_none_or(|(d, _)| c.0 < d) {
                best = Some(c);
            }
        }
        best.map_or(new, |(_, p)| p)
    }

    fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0].clamp(self.x_min_m, self.x_max_m),
            p[1].clamp(self.y_min_m, self.y_max_m),
        ]
    }
}

#[derive(Debug, Clone)]
enum Mode {
    Line {
        a: [f64; 2],
        b: [f64; 2],
        len_m: f64,
        /// Distance travelled from `a`, m.
        s_m: f64,
        forward: bool,
    },
    Sine {
        centre: [f64; 2],
        dir: [f64; 2],
        amplitude_m: f64,
        omega_rad_s: f64,
    },
    Walk {
        /// Boxed: keeps the variants of similar size (allocated once, in `new`).
        rng: Box<ChaCha8Rng>,
        heading_rad: f64,
        turn_rate: f64,
    },
    Adversarial,
    Static,
}

/// One obstacle's motion state.
#[derive(Debug, Clone)]
pub struct PersonMotion {
    mode: Mode,
    bounds: Bounds,
    /// Regions the centre may not enter (solid things on the table: the goal
    /// box, the resting object), already grown by the obstacle radius.
    keep_out: [Option<Bounds>; 2],
    speed_m_s: f64,
    t_s: f64,
    pos: [f64; 2],
    vel: [f64; 2],
}

impl PersonMotion {
    /// A motion for an obstacle of radius `radius_m` (validated config),
    /// seeded with `seed` (only `walk` draws random numbers).
    pub fn new(cfg: &ObstacleConfig, table: &TableConfig, radius_m: f64, seed: u64) -> Self {
        let bounds = Bounds::of_table(table, radius_m);
        let start = bounds.clamp(cfg.start_m);
        let mode = match cfg.motion {
            MotionKind::Line => {
                let b = bounds.clamp(cfg.end_or_default(table));
                let len_m = ((b[0] - start[0]).powi(2) + (b[1] - start[1]).powi(2)).sqrt();
                Mode::Line {
                    a: start,
                    b,
                    len_m: len_m.max(1e-9),
                    s_m: 0.0,
                    forward: true,
                }
            }
            MotionKind::Sine => {
                let amplitude_m = cfg.amplitude_m.unwrap_or(DEFAULT_AMPLITUDE_M);
                Mode::Sine {
                    centre: start,
                    dir: match cfg.axis.unwrap_or(Axis::Y) {
                        Axis::X => [1.0, 0.0],
                        Axis::Y => [0.0, 1.0],
                    },
                    amplitude_m,
                    omega_rad_s: cfg.speed_m_s / amplitude_m,
                }
            }
            MotionKind::Walk => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let u: f64 = rand::Rng::random(&mut rng);
                Mode::Walk {
                    rng: Box::new(rng),
                    heading_rad: u * core::f64::consts::TAU,
                    turn_rate: cfg.turn_rate_rad_s.unwrap_or(DEFAULT_TURN_RATE),
                }
            }
            MotionKind::Adversarial => Mode::Adversarial,
            MotionKind::Static => Mode::Static,
        };
        Self {
            mode,
            bounds,
            keep_out: [None; 2],
            speed_m_s: cfg.speed_m_s,
            t_s: 0.0,
            pos: start,
            vel: [0.0; 2],
        }
    }

    /// Current position (x, y), m.
    pub fn position_m(&self) -> [f64; 2] {
        self.pos
    }

    /// Velocity over the last step (x, y), m/s.
    pub fn velocity_m_s(&self) -> [f64; 2] {
        self.vel
    }

    /// Sets keep-out region `slot` (0 or 1; others are ignored); `None`
    /// clears it. The centre slides along a keep-out's edge instead of
    /// entering it (and is pushed out at the next step if already inside).
    pub fn set_keep_out(&mut self, slot: usize, region: Option<Bounds>) {
        if let Some(k) = self.keep_out.get_mut(slot) {
            *k = region;
        }
    }

    /// The bounds the centre stays in.
    pub fn bounds(&self) -> Bounds {
        self.bounds
    }

    /// Advances by `dt_s`. `target_m` is the flange projected on the table
    /// (used by `adversarial`; `None`: stand still).
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall.
    pub fn step(&mut self, dt_s: f64, target_m: Option<[f64; 2]>) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        self.t_s += dt_s;
        let old = self.pos;
        let speed = self.speed_m_s;
        let new = match &mut self.mode {
            Mode::Line {
                a,
                b,
                len_m,
                s_m,
                forward,
            } => {
                let mut rest = speed * dt_s;
                // Reflect at either end (several times for a huge step).
                while rest > 0.0 {
                    let room = if *forward { *len_m - *s_m } else { *s_m };
                    if rest < room {
                        *s_m += if *forward { rest } else { -rest };
                        rest = 0.0;
                    } else {
                        *s_m = if *forward { *len_m } else { 0.0 };
                        *forward = !*forward;
                        rest -= room;
                    }
                }
                let f = *s_m / *len_m;
                let script = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
                // The script says where the person wants to be, not where
                // the obstacle can get: held at a keep-out while the script
                // runs on, it would jump to the script's point the moment
                // that point leaves the keep-out (seen: 0.29 m in one step,
                // a contact no speed-and-separation monitor can prevent).
                // The person walks there at the speed instead.
                toward(old, script, speed * dt_s)
            }
            Mode::Sine {
                centre,
                dir,
                amplitude_m,
                omega_rad_s,
            } => {
                let d = *amplitude_m * (*omega_rad_s * self.t_s).sin();
                // As for the line.
                toward(
                    old,
                    [centre[0] + dir[0] * d, centre[1] + dir[1] * d],
                    speed * dt_s,
                )
            }
            Mode::Walk {
                rng,
                heading_rad,
                turn_rate,
            } => {
                let z: f64 = StandardNormal.sample(&mut **rng);
                *heading_rad += *turn_rate * dt_s.sqrt() * z;
                let mut p = [
                    old[0] + speed * dt_s * heading_rad.cos(),
                    old[1] + speed * dt_s * heading_rad.sin(),
                ];
                let (mut cx, mut cy) = (heading_rad.cos(), heading_rad.sin());
                // Mirror at the edges (the path length stays speed * dt).
                let b = self.bounds;
                if p[0] < b.x_min_m {
                    p[0] = 2.0 * b.x_min_m - p[0];
                    cx = -cx;
                } else if p[0] > b.x_max_m {
                    p[0] = 2.0 * b.x_max_m - p[0];
                    cx = -cx;
                }
                if p[1] < b.y_min_m {
                    p[1] = 2.0 * b.y_min_m - p[1];
                    cy = -cy;
                } else if p[1] > b.y_max_m {
                    p[1] = 2.0 * b.y_max_m - p[1];
                    cy = -cy;
                }
                *heading_rad = cy.atan2(cx);
                b.clamp(p)
            }
            Mode::Adversarial => match target_m {
                Some(t) if t.iter().all(|v| v.is_finite()) => {
                    let goal = self.bounds.clamp(t);
                    let (dx, dy) = (goal[0] - old[0], goal[1] - old[1]);
                    let d = (dx * dx + dy * dy).sqrt();
                    let step = (speed * dt_s).min(d);
                    if d > 1e-12 {
                        [old[0] + dx / d * step, old[1] + dy / d * step]
                    } else {
                        old
                    }
                }
                _ => old,
            },
            Mode::Static => old,
        };
        let mut new = self.bounds.clamp(new);
        for k in self.keep_out.iter().flatten() {
            new = self.bounds.clamp(k.slide(old, new));
        }
        self.vel = [(new[0] - old[0]) / dt_s, (new[1] - old[1]) / dt_s];
        self.pos = new;
    }
}

/// `to`, or the point `step_m` from `from` towards it when it is farther.
fn toward(from: [f64; 2], to: [f64; 2], step_m: f64) -> [f64; 2] {
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let d = (dx * dx + dy * dy).sqrt();
    if d <= step_m || !d.is_finite() {
        to
    } else {
        [from[0] + dx / d * step_m, from[1] + dy / d * step_m]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Overrides, WorldConfig};

    fn scene() -> WorldConfig {
        WorldConfig::default_with(&Overrides::default()).unwrap()
    }

    fn obstacle(motion: MotionKind, speed: f64) -> ObstacleConfig {
        ObstacleConfig {
            class: "red".into(),
            start_m: [0.5, 0.0],
            motion,
            speed_m_s: speed,
            end_m: Some([0.5, 0.3]),
            axis: Some(Axis::X),
            amplitude_m: Some(0.2),
            turn_rate_rad_s: Some(3.0),
        }
    }

    /// Runs 20 s at 200 Hz; checks speed and table bounds every step.
    fn run(m: &mut PersonMotion, speed: f64, target: Option<[f64; 2]>) -> Vec<[f64; 2]> {
        let dt = 0.005;
        let mut out = Vec::new();
        let mut prev = m.position_m();
        for _ in 0..4000 {
            m.step(dt, target);
            let p = m.position_m();
            let v = ((p[0] - prev[0]).powi(2) + (p[1] - prev[1]).powi(2)).sqrt() / dt;
            assert!(v <= speed * (1.0 + 1e-6) + 1e-9, "speed {v} > {speed}");
            assert!(m.bounds().contains(p), "{p:?} left the table");
            out.push(p);
            prev = p;
        }
        out
    }

    #[test]
    fn every_motion_respects_its_speed_and_stays_on_the_table() {
        let w = scene();
        let r = 0.05;
        for kind in [
            MotionKind::Line,
            MotionKind::Sine,
            MotionKind::Walk,
            MotionKind::Adversarial,
        ] {
            for speed in [0.1, 0.45, 1.0] {
                let mut m = PersonMotion::new(&obstacle(kind, speed), &w.table, r, 3);
                // An adversarial target off the table: it must stop at the edge.
                run(&mut m, speed, Some([0.9, 0.5]));
            }
        }
    }

    #[test]
    fn obstacles_slide_around_keep_outs_without_entering_them() {
        let w = scene();
        let r = 0.05;
        let goal = Bounds::around([0.45, -0.25], [0.06, 0.06], r);
        for kind in [MotionKind::Line, MotionKind::Walk, MotionKind::Adversarial] {
            let mut o = obstacle(kind, 0.45);
            o.start_m = [0.45, 0.1];
            o.end_m = Some([0.45, -0.38]);
            let mut m = PersonMotion::new(&o, &w.table, r, 5);
            m.set_keep_out(0, Some(goal));
            // The adversary chases a target at the box centre.
            let path = run(&mut m, 0.45, Some([0.45, -0.25]));
            for p in &path {
                assert!(
                    !goal.strictly_inside(*p),
                    "{kind:?}: centre {p:?} inside the keep-out {goal:?}"
                );
            }
            if kind == MotionKind::Adversarial {
                // It ends pressed against the box, as close as it can get.
                let end = path[path.len() - 1];
                assert!((end[1] - goal.y_max_m).abs() < 1e-9, "{end:?}");
            }
        }
    }

    /// A line through a keep-out: held at its near edge while the script
    /// crosses it, the obstacle does not jump to the far side when the
    /// script comes out there (it did: the speed check of `run` failed).
    #[test]
    fn a_line_through_a_keep_out_waits_at_its_edge_and_never_jumps_across() {
        let w = scene();
        let r = 0.05;
        let object = Bounds::around([0.45, -0.05], [0.03, 0.03], r);
        let mut o = obstacle(MotionKind::Line, 0.45);
        o.start_m = [0.45, 0.2];
        o.end_m = Some([0.45, -0.3]);
        let mut m = PersonMotion::new(&o, &w.table, r, 0);
        m.set_keep_out(0, Some(object));
        let path = run(&mut m, 0.45, None);
        assert!(path.iter().all(|p| !object.strictly_inside(*p)));
        // It reaches the near edge and never gets past the keep-out.
        let near = object.y_max_m;
        assert!(path.iter().any(|p| (p[1] - near).abs() < 1e-9));
        assert!(path.iter().all(|p| p[1] >= near - 1e-9), "crossed");
    }

    #[test]
    fn line_goes_back_and_forth_between_its_end_points() {
        let w = scene();
        let mut m = PersonMotion::new(&obstacle(MotionKind::Line, 0.3), &w.table, 0.05, 0);
        let path = run(&mut m, 0.3, None);
        // 0.3 m at 0.3 m/s: at the far end after 1 s, back at the start after 2 s.
        let at = |t: f64| path[(t / 0.005) as usize - 1];
        assert!((at(1.0)[1] - 0.3).abs() < 1e-9, "{:?}", at(1.0));
        assert!(at(2.0)[1].abs() < 1e-9, "{:?}", at(2.0));
        assert!(path.iter().all(|p| (p[0] - 0.5).abs() < 1e-12));
    }

    #[test]
    fn sine_peaks_at_its_speed_and_amplitude() {
        let w = scene();
        let mut m = PersonMotion::new(&obstacle(MotionKind::Sine, 0.4), &w.table, 0.05, 0);
        let path = run(&mut m, 0.4, None);
        let max_dx = path.iter().map(|p| (p[0] - 0.5).abs()).fold(0.0, f64::max);
        assert!((max_dx - 0.2).abs() < 1e-4, "amplitude {max_dx}");
        assert!(path.iter().all(|p| p[1] == 0.0));
    }

    #[test]
    fn walk_is_reproducible_with_its_seed_and_differs_with_another() {
        let w = scene();
        let cfg = obstacle(MotionKind::Walk, 0.5);
        let a = run(&mut PersonMotion::new(&cfg, &w.table, 0.05, 42), 0.5, None);
        let b = run(&mut PersonMotion::new(&cfg, &w.table, 0.05, 42), 0.5, None);
        let c = run(&mut PersonMotion::new(&cfg, &w.table, 0.05, 43), 0.5, None);
        assert_eq!(a, b);
        assert_ne!(a, c);
        // It actually wanders: it covers most of the table's x range.
        let (lo, hi) = a
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p[0]), h.max(p[0])));
        assert!(hi - lo > 0.3, "walk stayed within {lo}..{hi}");
    }

    #[test]
    fn adversarial_approaches_a_static_target_and_stays_there() {
        let w = scene();
        let mut m = PersonMotion::new(&obstacle(MotionKind::Adversarial, 0.2), &w.table, 0.05, 0);
        let target = [0.3, -0.25];
        let d0 = 0.2f64.hypot(0.25);
        let mut prev_d = d0;
        for i in 1..=1000 {
            m.step(0.005, Some(target));
            let p = m.position_m();
            let d = (p[0] - target[0]).hypot(p[1] - target[1]);
            assert!(d <= prev_d + 1e-12, "moved away at step {i}");
            // Straight at the target at full speed until it gets there.
            let expect = (d0 - 0.2 * 0.005 * i as f64).max(0.0);
            assert!((d - expect).abs() < 1e-9, "step {i}: {d} vs {expect}");
            prev_d = d;
        }
        assert!(prev_d < 1e-9);
        // No target: it stands still.
        let p = m.position_m();
        m.step(0.005, None);
        assert_eq!(m.position_m(), p);
        assert_eq!(m.velocity_m_s(), [0.0, 0.0]);
    }
}
