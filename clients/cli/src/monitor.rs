//! `apprentice monitor`: a live terminal view of the daemon and the grasp
//! learner, read from the bus only.
//!
//! Three parts, so the picture is testable without a terminal or a bus:
//!
//! - [`BusWatch`] (the adapter): subscribes to `apprentice/status`
//!   ([`DaemonStatus`]) and to the grasp services (`apprentice/grasp/trial`,
//!   `apprentice/grasp/outcome`, `apprentice/grasp/demo_request`) through
//!   `shm_schemas::services` (their one place of QoS) and folds what arrives
//!   into a [`Snapshot`];
//! - the pure view: [`sections`] turns a snapshot into titled lines,
//!   [`render`] lays them out as ratatui widgets, [`snapshot_text`] and
//!   [`snapshot_json`] are the `--once` forms of the same content;
//! - [`run`]: `--once` prints one snapshot; otherwise the TUI refreshes
//!   every 100 ms until `q` (or Esc, Ctrl-C, SIGTERM), and the terminal is
//!   restored on every exit path (a guard's `Drop`, and ratatui's panic
//!   hook for panics).
//!
//! The learner's decisions are not a bus message of their own: a new
//! demonstration request (by `request_id`; the learner repeats an open one
//! every 2 s) is an "ask"; a trial that begins without a request since the
//! previous trial is a "practise".

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use apprentice_daemon::rt::{self, monotonic_ns};
use apprentice_daemon::tgp::pipeline::{ModelError, WireRejection};
use apprentice_learner::bus::daemon_client::{
    ClientError, DaemonClient, StatusSource, effective_prefix, status_source, wait_for_status,
};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ratatui::Frame;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Wrap};
use serde_json::{Value, json};
use shm_schemas::{
    CommandKind, DaemonLimits, DaemonMode, DaemonStatus, DemoRequest, ErrorCode, GraspOutcome,
    GraspResult, GraspTrial, IkCycleTrace, JointCommand, JointState, MAX_JOINTS, ModelRejection,
    MotionState, TaskCycleTrace, TaskSetpoint, grasp_phase, ik_flags, safety_flags, services,
};

type Svc = ipc::Service;
type AnyError = Box<dyn std::error::Error>;

/// How long `monitor` waits for a first fresh status before it says that
/// no daemon runs.
const FIRST_STATUS_TIMEOUT: Duration = Duration::from_secs(2);
/// Refresh period of the TUI (the status arrives at 10 Hz).
const REFRESH: Duration = Duration::from_millis(100);
/// Entries kept of each grasp list (outcomes, requests, decisions).
const KEEP: usize = 8;

/// `apprentice monitor` options.
#[derive(Debug, clap::Args)]
pub struct MonitorArgs {
    /// Print one snapshot and exit (no terminal UI; for scripts and tests).
    #[arg(long)]
    pub once: bool,
    /// With `--once`: print the snapshot as one JSON object.
    #[arg(long, requires = "once")]
    pub json: bool,
}

// ---------------------------------------------------------------------------
// Snapshot (plain data) and the grasp learner's activity
// ---------------------------------------------------------------------------

/// One ask-or-practise decision of the grasp learner, as seen on the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// It asked for a demonstration.
    Ask {
        /// The request id.
        request_id: u64,
        /// The learner's trial index.
        trial: u64,
        /// The indicator: expected degraded value of the best known
        /// action (NaN: no successful trial yet).
        degraded_value: f64,
    },
    /// It began a trial without asking first.
    Practise {
        /// The trial id of the [`GraspTrial`].
        trial_id: u64,
    },
}

/// What the grasp learner and its scene did, folded from their messages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GraspActivity {
    /// The newest trial message (any phase).
    pub trial: Option<GraspTrial>,
    /// Trials begun (phase `BEGIN`) since the monitor started.
    pub trials_begun: u64,
    /// Outcomes seen since the monitor started.
    pub outcomes_seen: u64,
    /// The newest outcomes, newest first.
    pub outcomes: VecDeque<GraspOutcome>,
    /// Distinct demonstration requests seen since the monitor started.
    pub requests_seen: u64,
    /// The newest distinct requests, newest first.
    pub requests: VecDeque<DemoRequest>,
    /// The newest decisions, newest first.
    pub decisions: VecDeque<Decision>,
    /// A request arrived since the last trial began (that trial imitates
    /// the demonstration instead of practising).
    asked_since_trial: bool,
}

fn push_front_bounded<T>(q: &mut VecDeque<T>, v: T) {
    q.push_front(v);
    q.truncate(KEEP);
}

impl GraspActivity {
    /// Nothing of the grasp learner seen yet (its panel is then left out).
    pub fn is_empty(&self) -> bool {
        self.trial.is_none() && self.outcomes_seen == 0 && self.requests_seen == 0
    }

    /// Folds in a demonstration request (a repeat of a known id only
    /// refreshes it).
    pub fn on_request(&mut self, r: &DemoRequest) {
        if let Some(known) = self
            .requests
            .iter_mut()
            .find(|k| k.request_id == r.request_id)
        {
            *known = *r;
            return;
        }
        self.requests_seen += 1;
        push_front_bounded(&mut self.requests, *r);
        push_front_bounded(
            &mut self.decisions,
            Decision::Ask {
                request_id: r.request_id,
                trial: r.trial,
                degraded_value: r.degraded_value,
            },
        );
        self.asked_since_trial = true;
    }

    /// Folds in a trial message.
    pub fn on_trial(&mut self, t: &GraspTrial) {
        if t.phase == grasp_phase::BEGIN
            && self
                .trial
                .is_none_or(|p| p.trial_id != t.trial_id || p.phase != t.phase)
        {
            self.trials_begun += 1;
            if !self.asked_since_trial {
                push_front_bounded(
                    &mut self.decisions,
                    Decision::Practise {
                        trial_id: t.trial_id,
                    },
                );
            }
            self.asked_since_trial = false;
        }
        self.trial = Some(*t);
    }

    /// Folds in an outcome.
    pub fn on_outcome(&mut self, o: &GraspOutcome) {
        self.outcomes_seen += 1;
        push_front_bounded(&mut self.outcomes, *o);
    }

    /// Mean reward of the outcomes kept (None: none yet).
    pub fn mean_reward(&self) -> Option<f64> {
        (!self.outcomes.is_empty()).then(|| {
            self.outcomes.iter().map(|o| o.reward).sum::<f64>() / self.outcomes.len() as f64
        })
    }
}

/// Everything the monitor shows at one instant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Snapshot {
    /// The bus prefix watched.
    pub prefix: String,
    /// The newest daemon status (None: none received).
    pub status: Option<DaemonStatus>,
    /// Age of `status` when the snapshot was taken, ms: since its stamp,
    /// or for a replayed one since it was received.
    pub status_age_ms: f64,
    /// Where `status` comes from: a running daemon or a replay.
    pub source: StatusSource,
    /// The daemon's limits (published once at its start), for the joints.
    pub limits: Option<DaemonLimits>,
    /// Topic rates and the recent history of the loops.
    pub activity: Activity,
    /// The grasp learner's activity.
    pub grasp: GraspActivity,
}

/// Topics whose rate the monitor shows, in this order.
pub const RATE_TOPICS: [&str; 5] = [
    "joint_state",
    "joint_command",
    "task_setpoint",
    "trace/ik",
    "trace/task",
];

/// Buckets of the history lines.
pub const HISTORY_BUCKETS: usize = 30;
/// Length of one bucket, ns (30 x 0.2 s: the last 6 s).
pub const BUCKET_NS: u64 = 200_000_000;

/// What the monitor measures itself from the topics: their rates over the
/// last second, and per 0.2 s bucket the IK loop's largest wake-to-wake
/// jitter (|period - nominal|, from the IK trace stamps) and the task
/// step's longest time (the task trace's `step_us`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Activity {
    counts: [u64; RATE_TOPICS.len()],
    window_start_ns: u64,
    /// Samples per second over the last full window (None: not yet).
    pub rates_hz: [Option<f64>; RATE_TOPICS.len()],
    /// Largest IK period jitter per bucket, us, oldest first.
    pub ik_jitter_us: VecDeque<f64>,
    /// Longest task step per bucket, us, oldest first.
    pub task_step_us: VecDeque<f64>,
    bucket_start_ns: u64,
    bucket_jitter_us: f64,
    bucket_step_us: f64,
    last_ik_stamp_ns: Option<u64>,
}

impl Activity {
    /// A sample of topic `i` ([`RATE_TOPICS`]) received at `now_ns`.
    pub fn count(&mut self, i: usize, now_ns: u64) {
        self.roll(now_ns);
        self.counts[i] += 1;
    }

    /// An IK cycle trace stamped `stamp_ns` (the wake), nominal period
    /// `period_ns`.
    pub fn ik_cycle(&mut self, stamp_ns: u64, period_ns: u64, now_ns: u64) {
        self.roll(now_ns);
        if let Some(last) = self.last_ik_stamp_ns
            && stamp_ns > last
            && period_ns > 0
        {
            let jitter = (stamp_ns - last).abs_diff(period_ns) as f64 * 1e-3;
            self.bucket_jitter_us = self.bucket_jitter_us.max(jitter);
        }
        self.last_ik_stamp_ns = Some(stamp_ns);
    }

    /// A task cycle trace whose step took `step_us`.
    pub fn task_cycle(&mut self, step_us: u32, now_ns: u64) {
        self.roll(now_ns);
        self.bucket_step_us = self.bucket_step_us.max(f64::from(step_us));
    }

    /// Closes the rate window each second and the history bucket every
    /// [`BUCKET_NS`].
    pub fn roll(&mut self, now_ns: u64) {
        if self.window_start_ns == 0 {
            self.window_start_ns = now_ns;
            self.bucket_start_ns = now_ns;
        }
        let window = now_ns.saturating_sub(self.window_start_ns);
        if window >= 1_000_000_000 {
            let secs = window as f64 * 1e-9;
            for (r, c) in self.rates_hz.iter_mut().zip(self.counts.iter_mut()) {
                *r = Some(*c as f64 / secs);
                *c = 0;
            }
            self.window_start_ns = now_ns;
        }
        while now_ns.saturating_sub(self.bucket_start_ns) >= BUCKET_NS {
            for (h, v) in [
                (&mut self.ik_jitter_us, &mut self.bucket_jitter_us),
                (&mut self.task_step_us, &mut self.bucket_step_us),
            ] {
                h.push_back(*v);
                if h.len() > HISTORY_BUCKETS {
                    h.pop_front();
                }
                *v = 0.0;
            }
            self.bucket_start_ns += BUCKET_NS;
        }
    }
}

/// `values` as a line of block characters scaled to their maximum.
pub fn sparkline(values: &VecDeque<f64>) -> String {
    const BLOCKS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let max = values.iter().copied().fold(0.0f64, f64::max);
    values
        .iter()
        .map(|&v| {
            if max <= 0.0 || !v.is_finite() {
                BLOCKS[0]
            } else {
                BLOCKS[((v / max) * 7.0).round().clamp(0.0, 7.0) as usize]
            }
        })
        .collect()
}

fn activity_section(a: &Activity) -> Section {
    let rates: Vec<String> = RATE_TOPICS
        .iter()
        .zip(a.rates_hz.iter())
        .map(|(t, r)| match r {
            Some(hz) => format!("{t} {hz:.0}"),
            None => format!("{t} -"),
        })
        .collect();
    let history = |name: &'static str, v: &VecDeque<f64>| {
        let max = v.iter().copied().fold(0.0f64, f64::max);
        Line::from(vec![
            label(name),
            Span::raw(format!("{} max {max:.0} us", sparkline(v))),
        ])
    };
    Section {
        title: "Topics (Hz) and the last 6 s",
        lines: vec![
            Line::raw(rates[..3].join("  ")),
            Line::raw(rates[3..].join("  ")),
            history("IK jitter", &a.ik_jitter_us),
            history("task step", &a.task_step_us),
        ],
    }
}

impl Snapshot {
    /// Whether the status is recent enough to be the daemon's current one
    /// (or, replayed, the replay's current one).
    pub fn is_live(&self) -> bool {
        self.status.is_some() && self.source != StatusSource::Stale
    }
}

/// `S` against `S_p` and the speed scale, or that nothing is tracked.
fn separation_text(s: &DaemonStatus) -> String {
    if !s.ssm_separation_m.is_finite() {
        return "nothing tracked".into();
    }
    format!(
        "{:.0} mm (protective {:.0} mm), speed x{:.2}, min while moving {}",
        s.ssm_separation_m * 1e3,
        s.ssm_protective_distance_m * 1e3,
        s.ssm_speed_scale,
        if s.ssm_min_separation_m.is_finite() {
            format!("{:.0} mm", s.ssm_min_separation_m * 1e3)
        } else {
            "-".into()
        }
    )
}

/// The newest fused frame's age and the frames lost or late.
fn perception_text(s: &DaemonStatus) -> String {
    let age = if s.perception_frame_age_ns == u64::MAX {
        "no frame yet".to_string()
    } else {
        format!(
            "frame age {:.0} ms",
            s.perception_frame_age_ns as f64 * 1e-6
        )
    };
    format!(
        "{age}, missed {}, late {}",
        s.perception_frames_missed, s.perception_frames_late
    )
}

fn cycles_s(cycles: u64, period_ns: u64) -> f64 {
    cycles as f64 * period_ns as f64 * 1e-9
}

// ---------------------------------------------------------------------------
// Names
// ---------------------------------------------------------------------------

const IK_NAMES: [(u32, &str); 4] = [
    (ik_flags::NEAR_SINGULAR, "near_singular"),
    (ik_flags::JOINT_LIMIT_ACTIVE, "joint_limit_active"),
    (ik_flags::VELOCITY_LIMITED, "velocity_limited"),
    (ik_flags::TARGET_NOT_REACHED, "target_not_reached"),
];

/// Names of the set bits of `flags` (unknown bits as `bit<N>`).
fn flag_names(flags: u32, table: &[(u32, &'static str)]) -> Vec<String> {
    let mut known = 0;
    let mut out: Vec<String> = table
        .iter()
        .inspect(|(bit, _)| known |= bit)
        .filter(|(bit, _)| flags & bit != 0)
        .map(|(_, n)| (*n).to_owned())
        .collect();
    for b in 0..32 {
        if flags & !known & (1 << b) != 0 {
            out.push(format!("bit{b}"));
        }
    }
    out
}

/// The safety flags' names.
pub fn safety_names(flags: u32) -> Vec<String> {
    flag_names(flags, &safety_flags::NAMES)
}

/// The IK flags' names.
pub fn ik_names(flags: u32) -> Vec<String> {
    flag_names(flags, &IK_NAMES)
}

fn mode_name(s: &DaemonStatus) -> &'static str {
    DaemonMode::from_u32(s.mode).map_or("unknown", DaemonMode::name)
}

fn motion_state_name(s: &DaemonStatus) -> &'static str {
    MotionState::from_u32(s.motion_state).map_or("unknown", MotionState::name)
}

fn phase_name(phase: u32) -> &'static str {
    match phase {
        grasp_phase::BEGIN => "begin",
        grasp_phase::CLOSE => "close",
        grasp_phase::ABORT => "abort",
        _ => "unknown",
    }
}

fn result_name(o: &GraspOutcome) -> &'static str {
    GraspResult::from_u32(o.result).map_or("unknown", GraspResult::name)
}

/// The last model rejection in words (None: no model rejected yet).
pub fn last_rejection(s: &DaemonStatus) -> Option<String> {
    if s.models_rejected == 0 {
        return None;
    }
    let w = WireRejection {
        code: ModelRejection::from_u32(s.model_rejection).unwrap_or(ModelRejection::None),
        index: s.model_rejection_index,
        axis: s.model_rejection_axis,
        value: s.model_rejection_value,
        limit: s.model_rejection_limit,
    };
    let why = ModelError::from_wire(&w).map_or_else(|| w.code.name().to_owned(), |e| e.to_string());
    Some(format!("#{}: {why}", s.model_rejected_id))
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn finite_or_none(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "none".to_owned()
    }
}

// ---------------------------------------------------------------------------
// Pure view
// ---------------------------------------------------------------------------

/// One titled panel of the view.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Panel title.
    pub title: &'static str,
    /// Its lines.
    pub lines: Vec<Line<'static>>,
}

fn label(name: &'static str) -> Span<'static> {
    Span::styled(format!("{name:<12}"), Style::new().fg(Color::DarkGray))
}

fn kv(name: &'static str, value: String) -> Line<'static> {
    Line::from(vec![label(name), Span::raw(value)])
}

fn flags_span(names: &[String], bad: Color) -> Span<'static> {
    if names.is_empty() {
        Span::styled("ok", Style::new().fg(Color::Green))
    } else {
        Span::styled(
            names.join(", "),
            Style::new().fg(bad).add_modifier(Modifier::BOLD),
        )
    }
}

fn percentiles(l: &shm_schemas::LatencySummary) -> String {
    format!(
        "p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1} us",
        us(l.p50_ns),
        us(l.p99_ns),
        us(l.p999_ns),
        us(l.max_ns)
    )
}

fn daemon_sections(s: &DaemonStatus) -> Vec<Section> {
    let mode = mode_name(s);
    let mode_colour = match DaemonMode::from_u32(s.mode) {
        Some(DaemonMode::Tracking | DaemonMode::Idle) => Color::Green,
        Some(DaemonMode::Hold | DaemonMode::Starting) => Color::Yellow,
        _ => Color::Red,
    };
    let counted = |n: u64| {
        if n == 0 {
            Span::raw("0")
        } else {
            Span::styled(n.to_string(), Style::new().fg(Color::Yellow))
        }
    };
    let ik = Section {
        title: "IK loop",
        lines: vec![
            Line::from(vec![
                label("rate"),
                Span::styled(
                    format!("{:.1} Hz", s.ik_rate_hz),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
                Span::raw(format!(
                    " (period {} us), {} cycles",
                    s.ik_period_ns / 1000,
                    s.ik_cycles
                )),
            ]),
            Line::from(vec![
                label("overruns"),
                counted(s.ik_overruns),
                Span::raw(", skipped "),
                counted(s.ik_skipped_cycles),
                Span::raw(", step allocs "),
                if s.ik_step_allocations == 0 {
                    Span::raw("0")
                } else {
                    Span::styled(
                        s.ik_step_allocations.to_string(),
                        Style::new().fg(Color::Red),
                    )
                },
            ]),
            kv("lateness", percentiles(&s.ik_lateness)),
            kv("compute", percentiles(&s.ik_compute)),
        ],
    };
    let task = Section {
        title: "Task loop (50 Hz)",
        lines: vec![
            Line::from(vec![
                label("cycles"),
                Span::raw(format!("{}, overruns ", s.task_cycles)),
                counted(s.task_overruns),
            ]),
            kv("compute", percentiles(&s.task_compute)),
        ],
    };
    let safety = Section {
        title: "Safety",
        lines: vec![
            Line::from(vec![
                label("mode"),
                Span::styled(
                    mode,
                    Style::new().fg(mode_colour).add_modifier(Modifier::BOLD),
                ),
            ]),
            Line::from(vec![
                label("safety"),
                flags_span(&safety_names(s.safety_flags), Color::Red),
            ]),
            Line::from(vec![
                label("IK flags"),
                flags_span(&ik_names(s.ik_flags), Color::Yellow),
            ]),
            Line::from(vec![
                label("events"),
                Span::raw("stale "),
                counted(s.stale_events),
                Span::raw(", rejected commands "),
                counted(s.rejected_commands),
            ]),
            kv("separation", separation_text(s)),
            Line::from(vec![
                label("SSM stops"),
                counted(s.ssm_stops),
                Span::raw(format!(
                    " ({:.1} s stopped, {:.1} s slowed)",
                    cycles_s(s.ssm_stop_cycles, s.ik_period_ns),
                    cycles_s(s.ssm_scaled_cycles, s.ik_period_ns)
                )),
            ]),
            kv("camera", perception_text(s)),
        ],
    };
    let state = motion_state_name(s);
    let mut motion_lines = vec![Line::from(vec![
        label("motion"),
        Span::raw(format!("#{} ", s.motion_id)),
        Span::styled(
            state,
            Style::new().fg(match MotionState::from_u32(s.motion_state) {
                Some(MotionState::Failed) => Color::Red,
                Some(MotionState::Arrived) => Color::Green,
                _ => Color::Reset,
            }),
        ),
    ])];
    if s.motion_error != 0 {
        motion_lines.push(kv(
            "error",
            ErrorCode::from_u32(s.motion_error).map_or_else(
                || format!("code {}", s.motion_error),
                |c| c.name().to_owned(),
            ),
        ));
    }
    motion_lines.extend([
        kv(
            "goal",
            format!(
                "[{:.4}, {:.4}, {:.4}] m",
                s.base_p_goal_m[0], s.base_p_goal_m[1], s.base_p_goal_m[2]
            ),
        ),
        kv(
            "flange",
            format!(
                "[{:.4}, {:.4}, {:.4}] m",
                s.base_p_ee_m[0], s.base_p_ee_m[1], s.base_p_ee_m[2]
            ),
        ),
        kv(
            "to goal",
            format!(
                "{:.2} mm, {:.2} deg",
                s.goal_position_error_m * 1e3,
                s.goal_orientation_error_rad.to_degrees()
            ),
        ),
    ]);
    let motion = Section {
        title: "Motion",
        lines: motion_lines,
    };
    let mut model_lines = vec![
        kv(
            "active",
            if s.model_id == 0 {
                "built-in (0)".to_owned()
            } else {
                format!("#{}", s.model_id)
            },
        ),
        kv(
            "pending",
            if s.model_pending_id == 0 {
                "none".to_owned()
            } else {
                format!("#{} (until the task ends)", s.model_pending_id)
            },
        ),
        kv(
            "counts",
            format!(
                "{} adopted, {} rejected",
                s.models_adopted, s.models_rejected
            ),
        ),
    ];
    if let Some(why) = last_rejection(s) {
        model_lines.push(Line::from(vec![
            label("last reject"),
            Span::styled(why, Style::new().fg(Color::Yellow)),
        ]));
    }
    let models = Section {
        title: "Task models",
        lines: model_lines,
    };
    vec![ik, task, safety, motion, models]
}

fn grasp_section(g: &GraspActivity) -> Section {
    let mut lines = Vec::new();
    lines.push(kv(
        "trial",
        match &g.trial {
            Some(t) => format!(
                "#{} {} ({} begun)",
                t.trial_id,
                phase_name(t.phase),
                g.trials_begun
            ),
            None => "none seen".to_owned(),
        },
    ));
    lines.push(kv(
        "outcomes",
        match g.outcomes.front() {
            Some(o) => format!(
                "{} seen; last: trial #{} {} reward {:.3}; mean of the last {}: {:.3}",
                g.outcomes_seen,
                o.trial_id,
                result_name(o),
                o.reward,
                g.outcomes.len(),
                g.mean_reward().unwrap_or(f64::NAN)
            ),
            None => "none seen".to_owned(),
        },
    ));
    lines.push(kv(
        "demo asks",
        match g.requests.front() {
            Some(r) => format!(
                "{} seen; last: #{} trial {} object [{:.3}, {:.3}] m, degraded value {}",
                g.requests_seen,
                r.request_id,
                r.trial,
                r.object_base_p_m[0],
                r.object_base_p_m[1],
                finite_or_none(r.degraded_value, 3)
            ),
            None => "none seen".to_owned(),
        },
    ));
    if g.decisions.is_empty() {
        lines.push(kv("decisions", "none seen".to_owned()));
    }
    for (i, d) in g.decisions.iter().enumerate() {
        let text = match d {
            Decision::Ask {
                request_id,
                trial,
                degraded_value,
            } => Span::styled(
                format!(
                    "trial {trial}: ask for a demonstration (request #{request_id}, degraded value {})",
                    finite_or_none(*degraded_value, 3)
                ),
                Style::new().fg(Color::Cyan),
            ),
            Decision::Practise { trial_id } => Span::raw(format!("trial #{trial_id}: practise")),
        };
        lines.push(Line::from(vec![
            label(if i == 0 { "decisions" } else { "" }),
            text,
        ]));
    }
    Section {
        title: "Grasp learner",
        lines,
    }
}

/// The panels of a snapshot, in reading order: IK loop, task loop,
/// safety, motion, task models (when a status is there) and the grasp
/// learner.
pub fn sections(snap: &Snapshot) -> Vec<Section> {
    let mut out = match &snap.status {
        Some(s) => daemon_sections(s),
        None => vec![Section {
            title: "Daemon",
            lines: vec![Line::styled(
                "no status received",
                Style::new().fg(Color::Red),
            )],
        }],
    };
    if let Some(st) = &snap.status {
        out.insert(0, joints_section(st, snap.limits.as_ref()));
        out.push(activity_section(&snap.activity));
    }
    if !snap.grasp.is_empty() {
        out.push(grasp_section(&snap.grasp));
    }
    out
}

/// Where `q` stands in `lo..=hi` as an 11-character gauge, `[----o-----]`.
fn gauge(q: f64, lo: f64, hi: f64) -> String {
    const W: usize = 9;
    if !(q.is_finite() && lo.is_finite() && hi.is_finite() && hi > lo) {
        return format!("[{}]", "?".repeat(W));
    }
    let f = ((q - lo) / (hi - lo)).clamp(0.0, 1.0);
    let at = (f * (W - 1) as f64).round() as usize;
    let mut g: String = (0..W).map(|i| if i == at { 'o' } else { '-' }).collect();
    g.insert(0, '[');
    g.push(']');
    g
}

/// One line per joint: position against its limits, command, following
/// error (command - measured).
fn joints_section(s: &DaemonStatus, limits: Option<&DaemonLimits>) -> Section {
    let n = (s.joint_count as usize).min(MAX_JOINTS);
    let lines = (0..n)
        .map(|j| {
            let (q, cmd) = (s.q_measured_rad[j], s.q_command_rad[j]);
            let err_mrad = (cmd - q) * 1e3;
            let (text, near) = match limits {
                Some(l) => {
                    let (lo, hi) = (l.joint_lower_rad[j], l.joint_upper_rad[j]);
                    let near = q - lo < 0.05 * (hi - lo) || hi - q < 0.05 * (hi - lo);
                    (gauge(q, lo, hi), near)
                }
                None => ("[limits?]  ".to_owned(), false),
            };
            Line::from(vec![
                Span::styled(JOINT_LABELS[j], Style::new().fg(Color::DarkGray)),
                Span::raw(format!("{q:+.3} ")),
                Span::styled(
                    text,
                    if near {
                        Style::new().fg(Color::Red)
                    } else {
                        Style::new()
                    },
                ),
                Span::raw(format!(" c{cmd:+.3} e{err_mrad:+.1}")),
            ])
        })
        .collect();
    Section {
        title: "Joints: q rad [limits] c command e error mrad",
        lines,
    }
}

const JOINT_LABELS: [&str; MAX_JOINTS] = ["j1 ", "j2 ", "j3 ", "j4 ", "j5 ", "j6 ", "j7 ", "j8 "];

fn header(snap: &Snapshot) -> Line<'static> {
    let mut spans = vec![
        Span::styled(
            "apprentice monitor",
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!("  bus prefix '{}'", snap.prefix)),
    ];
    if snap.is_live() {
        spans.push(Span::raw(format!(
            "  status age {:.0} ms",
            snap.status_age_ms
        )));
        if snap.source == StatusSource::Replayed {
            spans.push(Span::styled(
                "  REPLAY (a recording, not a running daemon)",
                Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD),
            ));
        }
    } else {
        spans.push(Span::styled(
            format!(
                "  NO FRESH STATUS ({}): is the daemon running?",
                if snap.status.is_some() {
                    format!("last one {:.1} s ago", snap.status_age_ms / 1e3)
                } else {
                    "none received".to_owned()
                }
            ),
            Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        ));
    }
    Line::from(spans)
}

fn panel(frame: &mut Frame, area: Rect, s: &Section) {
    let p = Paragraph::new(s.lines.clone())
        .block(Block::new().borders(Borders::ALL).title(s.title))
        .wrap(Wrap { trim: false });
    frame.render_widget(p, area);
}

/// The keys of the live monitor and what the last one did.
#[derive(Debug, Default, Clone)]
pub struct Keys {
    /// `r` was pressed: `y` before this instant resumes.
    resume_armed_until: Option<Instant>,
    /// What the last command key did.
    last: Option<String>,
}

/// How long `y` confirms a resume after `r`.
const RESUME_CONFIRM: Duration = Duration::from_secs(3);

/// What a key press asks of the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyAction {
    /// Leave the monitor.
    Quit,
    /// Send this command.
    Send(CommandKind),
    /// Nothing to send (a resume being armed, an unbound key).
    None,
}

impl Keys {
    /// What `key` does at `now`: `e` (or space) e-stops at once, `h` holds,
    /// `r` then `y` within 3 s resumes (a resume moves the arm: it is
    /// confirmed), `q` / Esc / Ctrl-C quit.
    pub fn on_key(&mut self, code: KeyCode, modifiers: KeyModifiers, now: Instant) -> KeyAction {
        let armed = self.resume_armed_until.take().is_some_and(|t| now < t);
        match code {
            KeyCode::Char('q') | KeyCode::Esc => KeyAction::Quit,
            KeyCode::Char('c') if modifiers.contains(KeyModifiers::CONTROL) => KeyAction::Quit,
            KeyCode::Char('e') | KeyCode::Char(' ') => KeyAction::Send(CommandKind::EStop),
            KeyCode::Char('h') => KeyAction::Send(CommandKind::Hold),
            KeyCode::Char('r') => {
                self.resume_armed_until = Some(now + RESUME_CONFIRM);
                self.last = Some("resume? press y within 3 s".into());
                KeyAction::None
            }
            KeyCode::Char('y') if armed => KeyAction::Send(CommandKind::Resume),
            _ => KeyAction::None,
        }
    }

    /// Notes what a sent command did.
    pub fn done(&mut self, what: String) {
        self.last = Some(what);
    }

    fn footer(&self) -> Line<'static> {
        let mut spans = vec![Span::styled(
            "q quit  e/space E-STOP  h hold  r resume (then y)",
            Style::new().fg(Color::DarkGray),
        )];
        if let Some(l) = &self.last {
            spans.push(Span::styled(
                format!("  | {l}"),
                Style::new().fg(Color::Yellow),
            ));
        }
        Line::from(spans)
    }
}

/// Draws the snapshot on the whole frame: a header line, the panels in a
/// two-column grid, the key line. Pure: the same snapshot and keys give the
/// same picture.
pub fn render_with(frame: &mut Frame, snap: &Snapshot, keys: &Keys) {
    let [top, body, bottom] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(0),
        Constraint::Length(1),
    ])
    .areas(frame.area());
    frame.render_widget(Paragraph::new(header(snap)), top);
    let mut secs = sections(snap);
    // Rows of two panels, each as tall as its taller panel's wrapped lines
    // (+ borders); the grasp learner (the last panel, the longest lines),
    // once it has something to show, gets the full width and the rest of
    // the height. When the panels do not fit (80 x 24), the least urgent
    // ones give way, and the key line says which.
    let learner_shown = !snap.grasp.is_empty();
    let mut hidden: Vec<&'static str> = Vec::new();
    loop {
        let daemon_len = secs.len().saturating_sub(usize::from(learner_shown));
        let needed: usize = secs[..daemon_len]
            .chunks(2)
            .map(|row| row_height(row, body.width))
            .sum();
        let room = usize::from(body.height).saturating_sub(if learner_shown { 3 } else { 0 });
        if needed <= room {
            break;
        }
        let Some(i) = GIVE_WAY
            .iter()
            .find_map(|t| secs[..daemon_len].iter().position(|s| s.title == *t))
        else {
            break;
        };
        hidden.push(secs.remove(i).title);
    }
    let (daemon, learner) = secs.split_at(secs.len().saturating_sub(usize::from(learner_shown)));
    let mut rows: Vec<&[Section]> = daemon.chunks(2).collect();
    if learner_shown {
        rows.push(learner);
    }
    let constraints: Vec<Constraint> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            if i + 1 == rows.len() {
                Constraint::Min(0)
            } else {
                Constraint::Length(row_height(r, body.width) as u16)
            }
        })
        .collect();
    let areas = Layout::vertical(constraints).split(body);
    for (row, area) in rows.iter().zip(areas.iter()) {
        if let [only] = row {
            panel(frame, *area, only);
        } else if let [l_panel, r_panel] = row {
            let [l, r] =
                Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)])
                    .areas(*area);
            panel(frame, l, l_panel);
            panel(frame, r, r_panel);
        }
    }
    let mut footer = keys.footer();
    if !hidden.is_empty() {
        footer.spans.push(Span::styled(
            format!("  | hidden at this size: {}", hidden.join(", ")),
            Style::new().fg(Color::DarkGray),
        ));
    }
    frame.render_widget(Paragraph::new(footer), bottom);
}

/// The panels that give way when the terminal is too small, first first.
const GIVE_WAY: [&str; 4] = [
    "Topics (Hz) and the last 6 s",
    "Task models",
    "Task loop (50 Hz)",
    "Motion",
];

/// Rows a row of panels takes at `width` columns (two panels share it):
/// the taller panel's lines as wrapped, plus its borders.
fn row_height(row: &[Section], width: u16) -> usize {
    let inner = (usize::from(width) / row.len().max(1))
        .saturating_sub(2)
        .max(1);
    row.iter()
        .map(|s| {
            s.lines
                .iter()
                .map(|l| l.width().div_ceil(inner).max(1))
                .sum::<usize>()
        })
        .max()
        .unwrap_or(0)
        + 2
}

fn plain(line: &Line<'_>) -> String {
    line.spans.iter().map(|s| s.content.as_ref()).collect()
}

/// The snapshot as plain text (`--once`): the header, then each panel's
/// title and its lines.
pub fn snapshot_text(snap: &Snapshot) -> String {
    let mut out = plain(&header(snap));
    out.push('\n');
    for s in sections(snap) {
        out.push_str(&format!("{}\n", s.title));
        for l in &s.lines {
            out.push_str(&format!("  {}\n", plain(l).trim_end()));
        }
    }
    out
}

fn nan_to_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// The snapshot as one JSON object (`--once --json`): `daemon` holds the
/// keys of `apprentice status --json` (the safety flags complete) plus
/// `ik_flags` and `model_last_rejection`; `grasp` the learner's activity.
pub fn snapshot_json(snap: &Snapshot) -> Value {
    let daemon = snap.status.as_ref().map(|s| {
        let mut v = crate::status_json(s);
        if let Value::Object(m) = &mut v {
            m.insert("safety_flags".into(), json!(safety_names(s.safety_flags)));
            m.insert("ik_flags".into(), json!(ik_names(s.ik_flags)));
            m.insert("model_last_rejection".into(), json!(last_rejection(s)));
        }
        v
    });
    let g = &snap.grasp;
    json!({
        "bus_prefix": snap.prefix,
        "live": snap.is_live(),
        "replayed": snap.source == StatusSource::Replayed,
        "status_age_ms": snap.status.as_ref().map(|_| snap.status_age_ms),
        "daemon": daemon,
        "grasp": {
            "trial": g.trial.map(|t| json!({"trial_id": t.trial_id, "phase": phase_name(t.phase)})),
            "trials_begun": g.trials_begun,
            "outcomes_seen": g.outcomes_seen,
            "outcomes": g.outcomes.iter().map(|o| json!({
                "trial_id": o.trial_id,
                "reward": nan_to_null(o.reward),
                "result": result_name(o),
                "value_m": nan_to_null(o.value_m),
            })).collect::<Vec<_>>(),
            "mean_reward": g.mean_reward().map(nan_to_null),
            "requests_seen": g.requests_seen,
            "requests": g.requests.iter().map(|r| json!({
                "request_id": r.request_id,
                "trial": r.trial,
                "object_base_p_m": r.object_base_p_m,
                "degraded_value": nan_to_null(r.degraded_value),
            })).collect::<Vec<_>>(),
            "decisions": g.decisions.iter().map(|d| match d {
                Decision::Ask { request_id, trial, degraded_value } => json!({
                    "decision": "ask",
                    "request_id": request_id,
                    "trial": trial,
                    "degraded_value": nan_to_null(*degraded_value),
                }),
                Decision::Practise { trial_id } => json!({
                    "decision": "practise",
                    "trial_id": trial_id,
                }),
            }).collect::<Vec<_>>(),
        },
    })
}

// ---------------------------------------------------------------------------
// Bus adapter
// ---------------------------------------------------------------------------

fn bus_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> ClientError {
    move |e| ClientError::Bus(format!("{what}: {e:?}"))
}

/// Takes every pending sample of `sub`, each to `f`.
fn drain<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    sub: &Subscriber<Svc, T, ()>,
    what: &'static str,
    mut f: impl FnMut(&T),
) -> Result<(), ClientError> {
    while let Some(sample) = sub
        .receive()
        .map_err(|e| ClientError::Bus(format!("{what} receive: {e:?}")))?
    {
        f(sample.payload());
    }
    Ok(())
}

/// The monitor's subscriptions and what they delivered.
pub struct BusWatch {
    _node: Node<Svc>,
    prefix: String,
    status: Subscriber<Svc, DaemonStatus, ()>,
    trial: Subscriber<Svc, GraspTrial, ()>,
    outcome: Subscriber<Svc, GraspOutcome, ()>,
    request: Subscriber<Svc, DemoRequest, ()>,
    limits: Subscriber<Svc, DaemonLimits, ()>,
    latest_limits: Option<DaemonLimits>,
    joint_state: Subscriber<Svc, JointState, ()>,
    joint_command: Subscriber<Svc, JointCommand, ()>,
    setpoint: Subscriber<Svc, TaskSetpoint, ()>,
    trace_ik: Subscriber<Svc, IkCycleTrace, ()>,
    trace_task: Subscriber<Svc, TaskCycleTrace, ()>,
    activity: Activity,
    latest: Option<DaemonStatus>,
    /// When `latest` was received, and how many distinct statuses were.
    received_ns: u64,
    received: u64,
    grasp: GraspActivity,
}

impl BusWatch {
    /// Subscribes on `prefix` (None: `$APPRENTICE_BUS_PREFIX` or the
    /// default). Does not check that a daemon runs.
    ///
    /// # Errors
    /// [`ClientError::Bus`] if a service or port cannot be opened.
    pub fn connect(prefix: Option<&str>) -> Result<Self, ClientError> {
        let prefix = effective_prefix(prefix);
        let config =
            services::bus_config(Some(&prefix)).map_err(|e| ClientError::Bus(e.to_string()))?;
        let name = format!("apprentice-monitor-{}", std::process::id());
        let node =
            services::node::<Svc>(&name, &config).map_err(|e| ClientError::Bus(e.to_string()))?;
        let open = |e: shm_schemas::services::OpenError| ClientError::Bus(e.to_string());
        let status = services::status(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("status subscriber"))?;
        let limits = services::limits(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("limits subscriber"))?;
        // For the topic rates and the history (the traces' buffers hold
        // 256 samples, 1 s of IK cycles: a refresh of 100 ms keeps up).
        let joint_state = services::joint_state(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("joint state subscriber"))?;
        let joint_command = services::joint_command(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("joint command subscriber"))?;
        let setpoint = services::task_setpoint(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("task setpoint subscriber"))?;
        let trace_ik = services::trace_ik(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("IK trace subscriber"))?;
        let trace_task = services::trace_task(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("task trace subscriber"))?;
        let trial = services::grasp_trial(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("grasp trial subscriber"))?;
        let outcome = services::grasp_outcome(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("grasp outcome subscriber"))?;
        let request = services::demo_request(&node)
            .map_err(open)?
            .subscriber_builder()
            .create()
            .map_err(bus_err("demonstration request subscriber"))?;
        Ok(Self {
            _node: node,
            prefix,
            status,
            trial,
            outcome,
            request,
            limits,
            latest_limits: None,
            joint_state,
            joint_command,
            setpoint,
            trace_ik,
            trace_task,
            activity: Activity::default(),
            latest: None,
            received_ns: 0,
            received: 0,
            grasp: GraspActivity::default(),
        })
    }

    /// Takes every pending sample of every subscription.
    ///
    /// # Errors
    /// [`ClientError::Bus`] if a receive fails.
    pub fn poll(&mut self) -> Result<(), ClientError> {
        while let Some(l) = self.limits.receive().map_err(bus_err("limits receive"))? {
            self.latest_limits = Some(*l);
        }
        let now = monotonic_ns();
        let a = &mut self.activity;
        drain(&self.joint_state, "joint state", |_| a.count(0, now))?;
        drain(&self.joint_command, "joint command", |_| a.count(1, now))?;
        drain(&self.setpoint, "task setpoint", |_| a.count(2, now))?;
        let period_ns = self.latest.map_or(0, |s| s.ik_period_ns);
        drain(&self.trace_ik, "IK trace", |t| {
            a.count(3, now);
            a.ik_cycle(t.stamp_ns, period_ns, now);
        })?;
        drain(&self.trace_task, "task trace", |t| {
            a.count(4, now);
            a.task_cycle(t.step_us, now);
        })?;
        a.roll(now);
        while let Some(s) = self.status.receive().map_err(bus_err("status receive"))? {
            if self
                .latest
                .is_none_or(|l| l.seq != s.seq || l.stamp_ns != s.stamp_ns)
            {
                self.received += 1;
            }
            self.received_ns = monotonic_ns();
            self.latest = Some(*s);
        }
        while let Some(r) = self
            .request
            .receive()
            .map_err(bus_err("demonstration request receive"))?
        {
            self.grasp.on_request(&r);
        }
        while let Some(t) = self
            .trial
            .receive()
            .map_err(bus_err("grasp trial receive"))?
        {
            self.grasp.on_trial(&t);
        }
        while let Some(o) = self
            .outcome
            .receive()
            .map_err(bus_err("grasp outcome receive"))?
        {
            self.grasp.on_outcome(&o);
        }
        Ok(())
    }

    /// Polls until a running daemon's status, or a replay's, arrives
    /// ([`status_source`]).
    ///
    /// # Errors
    /// [`ClientError::NotRunning`] after `timeout`; bus errors.
    pub fn wait_live(&mut self, timeout: Duration) -> Result<(), ClientError> {
        let prefix = self.prefix.clone();
        wait_for_status(&prefix, timeout, || {
            self.poll()?;
            Ok(self.snapshot().is_live().then_some(()))
        })
    }

    /// What has been seen so far, with the status' age now.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            prefix: self.prefix.clone(),
            status: self.latest,
            status_age_ms: self.latest.map_or(0.0, |s| {
                let now = monotonic_ns();
                let since = match status_source(s.stamp_ns, self.received_ns, self.received, now) {
                    StatusSource::Replayed => self.received_ns,
                    StatusSource::Live | StatusSource::Stale => s.stamp_ns,
                };
                now.saturating_sub(since) as f64 / 1e6
            }),
            source: self.latest.map_or(StatusSource::Stale, |s| {
                status_source(s.stamp_ns, self.received_ns, self.received, monotonic_ns())
            }),
            grasp: self.grasp.clone(),
            limits: self.latest_limits,
            activity: self.activity.clone(),
        }
    }
}

// ---------------------------------------------------------------------------
// The command
// ---------------------------------------------------------------------------

/// Restores the terminal when dropped (normal exit and `?` errors; panics
/// are covered by the hook `ratatui::try_init` installs).
struct TerminalGuard(ratatui::DefaultTerminal);

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

/// `apprentice monitor [--once] [--json]`.
///
/// # Errors
/// No daemon on the prefix (within 2 s), no terminal for the TUI, bus or
/// terminal I/O errors.
pub fn run(prefix: Option<&str>, args: &MonitorArgs) -> Result<ExitCode, AnyError> {
    let mut watch = BusWatch::connect(prefix)?;
    if let Err(e) = watch.wait_live(FIRST_STATUS_TIMEOUT) {
        if args.json {
            let code = match e {
                ClientError::NotRunning { .. } => "not_running",
                _ => "bus",
            };
            println!("{}", json!({"error": code, "message": e.to_string()}));
        }
        return Err(e.into());
    }
    if args.once {
        let snap = watch.snapshot();
        if args.json {
            println!("{}", snapshot_json(&snap));
        } else {
            print!("{}", snapshot_text(&snap));
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !std::io::stdout().is_terminal() {
        return Err(
            "apprentice monitor needs a terminal on stdout; use `apprentice monitor --once [--json]` in scripts"
                .into(),
        );
    }
    let stop = rt::install_stop_signals()?;
    // Raw mode turns Ctrl-C into a key press, read below.
    let try_init = ratatui::try_init();
    let mut term = match try_init {
        Ok(t) => TerminalGuard(t),
        Err(e) => {
            ratatui::restore();
            return Err(format!("cannot set up the terminal: {e}").into());
        }
    };
    let mut keys = Keys::default();
    // The command client is made on the first command key: watching alone
    // opens no request port.
    let mut commands: Option<DaemonClient> = None;
    while !stop.load(Ordering::Relaxed) {
        watch.poll()?;
        let snap = watch.snapshot();
        term.0.draw(|f| render_with(f, &snap, &keys))?;
        if event::poll(REFRESH)?
            && let Event::Key(k) = event::read()?
            && k.kind == KeyEventKind::Press
        {
            match keys.on_key(k.code, k.modifiers, Instant::now()) {
                KeyAction::Quit => break,
                KeyAction::None => {}
                KeyAction::Send(kind) => {
                    let result = match &mut commands {
                        Some(c) => c.simple(kind),
                        None => DaemonClient::connect(prefix).and_then(|c| {
                            let c = commands.insert(c);
                            c.simple(kind)
                        }),
                    };
                    let name = match kind {
                        CommandKind::EStop => "e-stop",
                        CommandKind::Hold => "hold",
                        _ => "resume",
                    };
                    keys.done(match result {
                        Ok(_) => format!("{name}: accepted"),
                        Err(e) => format!("{name}: {e}"),
                    });
                }
            }
        }
    }
    drop(term);
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    fn status() -> DaemonStatus {
        let mut s = DaemonStatus {
            stamp_ns: 1,
            joint_count: 7,
            ik_cycles: 12_345,
            ik_overruns: 2,
            ik_skipped_cycles: 3,
            ik_period_ns: 4_000_000,
            ik_rate_hz: 249.9,
            mode: DaemonMode::Tracking as u32,
            safety_flags: safety_flags::NO_RT_PRIORITY | safety_flags::FOLLOWING_ERROR,
            ik_flags: ik_flags::VELOCITY_LIMITED,
            motion_id: 7,
            motion_state: MotionState::Failed as u32,
            motion_error: ErrorCode::JointStateStale as u32,
            base_p_goal_m: [0.45, 0.1, 0.45],
            goal_position_error_m: 0.0123,
            task_cycles: 500,
            task_overruns: 1,
            model_id: 4,
            model_pending_id: 5,
            models_adopted: 3,
            models_rejected: 1,
            model_rejected_id: 6,
            model_rejection: ModelRejection::NonFinitePoint as u32,
            model_rejection_index: 2,
            model_rejection_axis: 1,
            ssm_separation_m: 0.1234,
            ssm_protective_distance_m: 0.0871,
            ssm_speed_scale: 0.5,
            ssm_min_separation_m: 0.0456,
            ssm_stops: 3,
            ssm_stop_cycles: 500,
            ssm_scaled_cycles: 250,
            perception_frame_age_ns: 21_000_000,
            perception_frames_missed: 4,
            perception_frames_late: 1,
            ..DaemonStatus::default()
        };
        s.ik_lateness.p50_ns = 12_000;
        s.ik_lateness.p99_ns = 45_500;
        s.ik_lateness.p999_ns = 80_000;
        s.ik_compute.p99_ns = 21_000;
        s.task_compute.p999_ns = 3_400_000;
        s
    }

    fn snapshot() -> Snapshot {
        let mut g = GraspActivity::default();
        g.on_request(&DemoRequest {
            request_id: 11,
            trial: 0,
            object_base_p_m: [0.5, -0.1],
            degraded_value: f64::NAN,
            ..DemoRequest::default()
        });
        g.on_trial(&GraspTrial {
            trial_id: 100,
            phase: grasp_phase::BEGIN,
            ..GraspTrial::default()
        });
        g.on_outcome(&GraspOutcome {
            trial_id: 100,
            reward: 0.9,
            result: GraspResult::Grasped as u32,
            ..GraspOutcome::default()
        });
        g.on_trial(&GraspTrial {
            trial_id: 101,
            phase: grasp_phase::BEGIN,
            ..GraspTrial::default()
        });
        Snapshot {
            prefix: "test_".into(),
            status: Some(status()),
            status_age_ms: 42.0,
            source: StatusSource::Live,
            grasp: g,
            limits: Some(limits()),
            activity: Activity::default(),
        }
    }

    fn limits() -> DaemonLimits {
        let mut l = DaemonLimits::default();
        l.joint_lower_rad[..7].copy_from_slice(&[-2.9, -1.76, -2.9, -3.07, -2.9, -0.02, -2.9]);
        l.joint_upper_rad[..7].copy_from_slice(&[2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9]);
        l
    }

    /// Joints against their limits, command and following error; a joint
    /// near a limit is red; the grasp panel only with something in it; the
    /// keys: e-stop at once, resume only confirmed.
    #[test]
    fn joints_keys_and_panels_that_appear_with_content() {
        let mut snap = snapshot();
        let st = snap.status.as_mut().unwrap();
        st.q_measured_rad[..7].copy_from_slice(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 2.85]);
        st.q_command_rad[..7].copy_from_slice(&[0.001, -0.785, 0.0, -2.356, 0.0, 1.571, 2.85]);
        let text = screen(&snap, 160, 50);
        assert!(text.contains("Joints"), "{text}");
        assert!(
            text.contains("j1 +0.000 [----o----] c+0.001 e+1.0"),
            "{text}"
        );
        assert!(text.contains("j7 +2.850 [--------o]"), "{text}");
        // The key line stays at 80 x 24.
        assert!(screen(&snap, 80, 24).contains("E-STOP"));
        // Mid-range gauge of j1 at 0 rad in -2.9..2.9.
        assert_eq!(gauge(0.0, -2.9, 2.9), "[----o----]");
        assert_eq!(gauge(-3.0, -2.9, 2.9), "[o--------]");
        assert_eq!(gauge(f64::NAN, -2.9, 2.9), "[?????????]");
        // No learner activity: no learner panel.
        assert!(text.contains("Grasp learner"), "{text}");
        snap.grasp = GraspActivity::default();
        assert!(!screen(&snap, 80, 24).contains("Grasp learner"));
        let mut k = Keys::default();
        let t0 = Instant::now();
        let none = KeyModifiers::NONE;
        assert_eq!(
            k.on_key(KeyCode::Char('e'), none, t0),
            KeyAction::Send(CommandKind::EStop)
        );
        assert_eq!(
            k.on_key(KeyCode::Char(' '), none, t0),
            KeyAction::Send(CommandKind::EStop)
        );
        assert_eq!(
            k.on_key(KeyCode::Char('h'), none, t0),
            KeyAction::Send(CommandKind::Hold)
        );
        // y alone does nothing; r then y resumes; r, then y too late, not.
        assert_eq!(k.on_key(KeyCode::Char('y'), none, t0), KeyAction::None);
        assert_eq!(k.on_key(KeyCode::Char('r'), none, t0), KeyAction::None);
        assert_eq!(
            k.on_key(KeyCode::Char('y'), none, t0),
            KeyAction::Send(CommandKind::Resume)
        );
        assert_eq!(k.on_key(KeyCode::Char('y'), none, t0), KeyAction::None);
        k.on_key(KeyCode::Char('r'), none, t0);
        let late = t0 + RESUME_CONFIRM + Duration::from_millis(1);
        assert_eq!(k.on_key(KeyCode::Char('y'), none, late), KeyAction::None);
        // Another key in between disarms it.
        k.on_key(KeyCode::Char('r'), none, t0);
        k.on_key(KeyCode::Char('x'), none, t0);
        assert_eq!(k.on_key(KeyCode::Char('y'), none, t0), KeyAction::None);
        assert_eq!(k.on_key(KeyCode::Char('q'), none, t0), KeyAction::Quit);
        assert_eq!(
            k.on_key(KeyCode::Char('c'), KeyModifiers::CONTROL, t0),
            KeyAction::Quit
        );
    }

    /// Rates over a second, per-bucket maxima of the IK jitter and the task
    /// step, oldest first, and the sparkline scaled to the largest.
    #[test]
    fn activity_measures_rates_and_keeps_six_seconds_of_history() {
        let mut a = Activity::default();
        let t0 = 1_000_000_000u64;
        // 2 s of a 250 Hz IK trace, one cycle 1 ms late at 0.5 s; a task
        // step of 300 us at 1.1 s, 100 us otherwise, at 50 Hz.
        for i in 0..500u64 {
            let late = if i == 125 { 1_000_000 } else { 0 };
            let t = t0 + i * 4_000_000;
            a.count(3, t);
            a.ik_cycle(t + late, 4_000_000, t);
            if i % 5 == 0 {
                a.count(4, t);
                a.task_cycle(if i == 275 { 300 } else { 100 }, t);
            }
        }
        a.roll(t0 + 2_000_000_000);
        assert_eq!(a.rates_hz[3].map(|r| r.round()), Some(250.0));
        assert_eq!(a.rates_hz[4].map(|r| r.round()), Some(50.0));
        assert_eq!(a.rates_hz[0], Some(0.0));
        assert_eq!(a.ik_jitter_us.len(), 10);
        // The late cycle (bucket 2: 0.4-0.6 s) is 1 ms late, its successor
        // 1 ms early.
        assert_eq!(a.ik_jitter_us[2], 1000.0);
        assert_eq!(a.ik_jitter_us[0], 0.0);
        assert_eq!(a.task_step_us[5], 300.0);
        assert_eq!(a.task_step_us[0], 100.0);
        let line = sparkline(&a.task_step_us);
        assert_eq!(line.chars().count(), 10);
        assert_eq!(line.chars().nth(5), Some('\u{2588}'));
        // Only the last 30 buckets are kept.
        a.roll(t0 + 20_000_000_000);
        assert_eq!(a.task_step_us.len(), HISTORY_BUCKETS);
    }

    /// At 80 x 24 every line of the joints, IK loop and safety panels is
    /// on screen (the lower panels give way, and the key line says so); at
    /// 160 x 50 nothing is hidden.
    #[test]
    fn at_80x24_the_urgent_panels_are_whole() {
        let mut snap = snapshot();
        snap.grasp = GraspActivity::default();
        let small = screen(&snap, 80, 24);
        println!("{small}");
        for want in [
            "j7 ",
            "IK loop",
            "compute ",
            "Safety",
            "camera",
            "E-STOP",
            "hidden at this size",
        ] {
            assert!(small.contains(want), "missing {want:?} at 80x24:\n{small}");
        }
        let big = screen(&snap, 160, 50);
        assert!(!big.contains("hidden at this size"), "{big}");
        for want in ["Task models", "Motion", "Topics", "Task loop"] {
            assert!(big.contains(want), "missing {want:?} at 160x50:\n{big}");
        }
    }

    fn screen(snap: &Snapshot, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| render_with(f, snap, &Keys::default())).unwrap();
        let buf = t.backend().buffer().clone();
        (0..h)
            .map(|y| {
                (0..w)
                    .map(|x| buf[(x, y)].symbol().to_owned())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn render_shows_loops_safety_motion_models_and_the_learner() {
        let text = screen(&snapshot(), 160, 48);
        for want in [
            "bus prefix 'test_'",
            "status age 42 ms",
            "249.9 Hz",
            "p99 45.5",
            "p99.9 80.0",
            "overruns    2, skipped 3",
            "tracking",
            "no_rt_priority, following_error",
            "velocity_limited",
            "123 mm (protective 87 mm), speed x0.50, min while moving 46 mm",
            "3 (2.0 s stopped, 1.0 s slowed)",
            "frame age 21 ms, missed 4, late 1",
            "#7 failed",
            "joint_state_stale",
            "#4",
            "#5 (until the task ends)",
            "3 adopted, 1 rejected",
            "last reject #6",
            "#101 begin (2 begun)",
            "trial #100 grasped reward 0.900",
            "ask for a demonstration (request #11, degraded value none)",
            "trial #101: practise",
            "q quit  e/space E-STOP",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        // The trial after the request imitates it: no "practise" for #100.
        assert!(!text.contains("#100: practise"), "{text}");
    }

    #[test]
    fn render_fits_a_small_terminal_without_panicking() {
        let text = screen(&snapshot(), 40, 10);
        assert!(text.contains("apprentice monitor"));
        let _ = screen(&snapshot(), 1, 1);
    }

    #[test]
    fn a_stale_or_missing_status_is_flagged() {
        let mut snap = snapshot();
        assert!(!screen(&snap, 120, 40).contains("REPLAY"));
        snap.source = StatusSource::Replayed;
        assert!(screen(&snap, 120, 40).contains("REPLAY (a recording"));
        snap.status_age_ms = 5_000.0;
        snap.source = StatusSource::Stale;
        assert!(screen(&snap, 120, 40).contains("NO FRESH STATUS (last one 5.0 s ago)"));
        snap.status = None;
        let text = screen(&snap, 120, 40);
        assert!(text.contains("none received"), "{text}");
        assert!(text.contains("no status received"), "{text}");
    }

    #[test]
    fn repeated_requests_count_once_and_unknown_flag_bits_are_named() {
        let mut g = GraspActivity::default();
        let r = DemoRequest {
            request_id: 3,
            ..DemoRequest::default()
        };
        g.on_request(&r);
        g.on_request(&r);
        assert_eq!(g.requests_seen, 1);
        assert_eq!(g.decisions.len(), 1);
        assert_eq!(
            safety_names(safety_flags::ESTOP_LATCHED | 1 << 20),
            ["estop_latched", "bit20"]
        );
    }

    #[test]
    fn once_text_and_json_carry_the_same_figures() {
        let snap = snapshot();
        let text = snapshot_text(&snap);
        assert!(text.contains("IK loop\n  rate        249.9 Hz"), "{text}");
        let v = snapshot_json(&snap);
        assert_eq!(v["live"], true);
        assert_eq!(v["daemon"]["mode"], "tracking");
        assert_eq!(v["daemon"]["ik_rate_hz"], 249.9);
        assert_eq!(v["daemon"]["lateness_p99_us"], 45.5);
        assert_eq!(
            v["daemon"]["safety_flags"],
            json!(["no_rt_priority", "following_error"])
        );
        assert_eq!(v["daemon"]["ik_flags"], json!(["velocity_limited"]));
        assert!(
            v["daemon"]["model_last_rejection"]
                .as_str()
                .unwrap()
                .starts_with("#6: ")
        );
        assert_eq!(v["grasp"]["decisions"][0]["decision"], "practise");
        assert_eq!(v["grasp"]["decisions"][1]["decision"], "ask");
        assert_eq!(v["grasp"]["requests"][0]["degraded_value"], Value::Null);
        assert_eq!(v["grasp"]["outcomes"][0]["result"], "grasped");
    }
}
