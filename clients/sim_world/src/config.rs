//! The scene description (`config/world.toml`) and its validation.
//!
//! Pure: parses text, touches no file itself (the caller reads the file and
//! passes its name for the messages). Every key is checked; an error names
//! the file, the key and the offending value.

use serde::Deserialize;

/// The embedded default scene (`config/world.toml`).
pub const DEFAULT_WORLD_TOML: &str = include_str!("../../../config/world.toml");

/// Name used for the embedded default in error messages.
pub const DEFAULT_SOURCE: &str = "<embedded config/world.toml>";

/// Allowed person speed range, m/s: up to ISO 13855's hand-arm approach
/// speed (2.0 m/s; 1.6 m/s is its walking speed), the bound the daemon's
/// separation monitor must hold against.
pub const SPEED_RANGE_M_S: (f64, f64) = (0.1, 2.0);

/// Allowed `arm.standstill_speed_m_s`, m/s.
pub const STANDSTILL_SPEED_RANGE_M_S: (f64, f64) = (0.0001, 0.1);

/// Keys that older scene files had and that are gone, with why: named in
/// the parse error, so an old file fails with a hint rather than only
/// "unknown field".
const REMOVED_KEYS: &[(&str, &str, &str)] = &[(
    "arm",
    "contact_height_margin_m",
    "removed: contact is now exactly separation < 0 (the flange sphere touching \
     or entering an obstacle's side or top), with no height margin; delete the key",
)];

/// A scene file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML, a wrong type or an unknown key.
    #[error("{file}: {message}")]
    Parse {
        /// File name (or [`DEFAULT_SOURCE`]).
        file: String,
        /// The TOML parser's message (with line and column).
        message: String,
    },
    /// A value out of range or inconsistent with another.
    #[error("{file}: {key} = {value}: {problem}")]
    Invalid {
        /// File name (or [`DEFAULT_SOURCE`], or `<command line>`).
        file: String,
        /// Dotted key, e.g. `obstacle[0].speed_m_s`.
        key: String,
        /// The value as given.
        value: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// An RGB8 colour.
pub type Rgb = [u8; 3];

/// Whole scene.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Seed of the person's random walk and of the camera noise.
    pub seed: u64,
    /// Update rates.
    pub physics: PhysicsConfig,
    /// The table.
    pub table: TableConfig,
    /// The top-down camera.
    pub camera: CameraConfig,
    /// Flange geometry, grasping, drawing.
    pub arm: ArmConfig,
    /// The object to pick.
    pub object: ObjectConfig,
    /// The goal box.
    pub goal: GoalConfig,
    /// Obstacle classes (index = `ObstacleTruth::class_id`).
    pub obstacle_class: Vec<ObstacleClass>,
    /// Obstacles, at most [`shm_schemas::MAX_OBSTACLES`].
    #[serde(default)]
    pub obstacle: Vec<ObstacleConfig>,
}

/// `[physics]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Person / grasp update rate and WorldTruth rate, Hz.
    pub rate_hz: f64,
    /// The person keeps every obstacle at least this far (surface to
    /// footprint edge) from the goal box and from the pick spot (the
    /// object's starting footprint, also after the grasp), m: obstacles get
    /// in the way of the transfer but do not block the grasp, the lift or
    /// the goal, which would leave no contact-free completion at all.
    pub keep_clear_m: f64,
}

/// `[table]`: the table top, the plane z = `z_m` of the base frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Near edge (toward the robot), m.
    pub x_min_m: f64,
    /// Far edge, m.
    pub x_max_m: f64,
    /// Right edge (seen from the robot), m.
    pub y_min_m: f64,
    /// Left edge, m.
    pub y_max_m: f64,
    /// Height of the table top in the base frame, m.
    pub z_m: f64,
    /// Colour.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub colour_rgb: Rgb,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Camera position, base frame, m.
    pub x_m: f64,
    /// Camera position, base frame, m.
    pub y_m: f64,
    /// Camera height, base frame, m.
    pub z_m: f64,
    /// Pixel noise standard deviation, grey levels.
    pub noise_std: f64,
    /// Colour outside the table.
    pub background_rgb: Rgb,
    /// When the camera exposes: on its own clock, or locked to the daemon's
    /// task cycles (`trigger.rs`). Missing: `task_cycle`.
    #[serde(default)]
    pub sync: CameraSync,
    /// With `sync = "task_cycle"`: how long before a task cycle the camera
    /// wakes to expose, ms (its render and delivery must fit). Missing: 2.
    #[serde(default = "default_sync_lead_ms")]
    pub sync_lead_ms: f64,
}

/// `camera.sync`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraSync {
    /// Every `1 / rate_hz` on the camera's own clock.
    Free,
    /// `sync_lead_ms` before every k-th task cycle of the daemon, k = task
    /// rate / `rate_hz` (a whole number, else the camera runs free and
    /// says so); free while no daemon runs.
    #[default]
    TaskCycle,
}

fn default_sync_lead_ms() -> f64 {
    2.0
}

/// `[arm]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Radius of the sphere standing for the flange, m: the separation from
    /// an obstacle is the distance to its surface minus this, and contact
    /// is separation < 0.
    pub flange_radius_m: f64,
    /// Radius of the spheres strung along the links, m (the daemon's
    /// `ssm.link_radius_m`; `apprentice_daemon::robot::body`).
    pub link_radius_m: f64,
    /// The robot moves while the flange speed (from successive measured
    /// joint states) is above this, m/s; within 0.0001..=0.1.
    pub standstill_speed_m_s: f64,
    /// Grasp / release tolerance, m.
    pub grasp_tolerance_m: f64,
    /// Draw the arm blob.
    pub draw: bool,
    /// Radius of the drawn blob, m.
    pub blob_radius_m: f64,
    /// Colour of the blob.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub colour_rgb: Rgb,
}

/// Shape of the object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectShape {
    /// Square footprint, `size_m` edge.
    Box,
    /// Round footprint, `size_m` diameter.
    Cylinder,
}

/// `[object]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    /// Footprint shape.
    pub shape: ObjectShape,
    /// Edge (box) or diameter (cylinder), m.
    pub size_m: f64,
    /// Height, m.
    pub height_m: f64,
    /// Start position on the table (x, y), m.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub position_m: [f64; 2],
    /// Colour.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub colour_rgb: Rgb,
}

/// `[goal]`: an open box standing on the table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalConfig {
    /// Centre (x, y), m.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub position_m: [f64; 2],
    /// Outer size along x and y, m.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub size_m: [f64; 2],
    /// Wall height, m.
    pub height_m: f64,
    /// Colour of the floor.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub colour_rgb: Rgb,
    /// Colour of the walls (the outline in the image).
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub wall_colour_rgb: Rgb,
}

/// `[[obstacle_class]]`: a kind of cylinder the person moves.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleClass {
    /// Name, referenced by `obstacle.class`.
    pub name: String,
    /// Cylinder radius, m.
    pub radius_m: f64,
    /// Cylinder height, m.
    pub height_m: f64,
    /// Colour of the top face.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub colour_rgb: Rgb,
}

/// How the person moves an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MotionKind {
    /// Back and forth between `start_m` and `end_m`.
    Line,
    /// Sinusoid along `axis` about `start_m`.
    Sine,
    /// Seeded random walk reflecting at the table edges.
    Walk,
    /// Steers toward the flange projected on the table.
    Adversarial,
    /// Stands at `start_m` (a static obstacle: demonstrations, `apprentice
    /// run`); `speed_m_s` is not used.
    Static,
}

impl MotionKind {
    /// Parses a command-line name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "line" => Some(Self::Line),
            "sine" => Some(Self::Sine),
            "walk" => Some(Self::Walk),
            "adversarial" => Some(Self::Adversarial),
            "static" => Some(Self::Static),
            _ => None,
        }
    }
}

/// Axis of a `sine` motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Base x.
    X,
    /// Base y.
    Y,
}

/// `[[obstacle]]`. Parameters of motions other than the chosen one may be
/// given (so `--obstacle` can switch); defaults apply otherwise.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Name of an `obstacle_class`.
    pub class: String,
    /// Start position (x, y), m.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub start_m: [f64; 2],
    /// Motion.
    pub motion: MotionKind,
    /// Speed (line, walk), peak speed (sine), speed limit (adversarial), m/s.
    pub speed_m_s: f64,
    /// `line`: the other end; default: `start_m` mirrored across the table's
    /// centre line in y.
    #[serde(default, deserialize_with = "apprentice_daemon::exact::option_array")]
    pub end_m: Option<[f64; 2]>,
    /// `sine`: axis; default y.
    #[serde(default)]
    pub axis: Option<Axis>,
    /// `sine`: amplitude, m; default 0.15.
    #[serde(default)]
    pub amplitude_m: Option<f64>,
    /// `walk`: heading diffusion, rad per sqrt(s); default 1.5.
    #[serde(default)]
    pub turn_rate_rad_s: Option<f64>,
}

/// Default `sine` amplitude, m.
pub const DEFAULT_AMPLITUDE_M: f64 = 0.15;
/// Default `walk` heading diffusion, rad / sqrt(s).
pub const DEFAULT_TURN_RATE: f64 = 1.5;

impl ObstacleConfig {
    /// The `line` end point (given or default), m.
    pub fn end_or_default(&self, table: &TableConfig) -> [f64; 2] {
        self.end_m.unwrap_or_else(|| {
            let yc = 0.5 * (table.y_min_m + table.y_max_m);
            [self.start_m[0], 2.0 * yc - self.start_m[1]]
        })
    }
}

/// Command-line overrides, applied before validation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--obstacle` (first obstacle's motion).
    pub motion: Option<MotionKind>,
    /// `--speed` (first obstacle's speed), m/s.
    pub speed_m_s: Option<f64>,
    /// `--camera-hz`.
    pub camera_hz: Option<f64>,
    /// `--camera-sync`.
    pub camera_sync: Option<CameraSync>,
    /// `--noise-std`.
    pub noise_std: Option<f64>,
    /// `--obstacle-at` (first obstacle's start), m.
    pub first_start_m: Option<[f64; 2]>,
    /// `--single-obstacle`: drop every obstacle but the first.
    pub single_obstacle: bool,
    /// `--keep-clear` (physics.keep_clear_m), m.
    pub keep_clear_m: Option<f64>,
}

struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn bad(&self, key: impl Into<String>, value: impl ToString, problem: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_owned(),
            key: key.into(),
            value: value.to_string(),
            problem: problem.to_owned(),
        }
    }

    fn range(&self, key: impl Into<String>, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.bad(key, v, &format!("must be within {lo}..={hi}")))
        }
    }

    fn positive(&self, key: impl Into<String>, v: f64, max: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 && v <= max {
            Ok(())
        } else {
            Err(self.bad(key, v, &format!("must be > 0 and <= {max}")))
        }
    }
}

/// Is (x, y) on the table, at least `inset_m` from every edge?
pub fn on_table(t: &TableConfig, p: [f64; 2], inset_m: f64) -> bool {
    p[0] >= t.x_min_m + inset_m
        && p[0] <= t.x_max_m - inset_m
        && p[1] >= t.y_min_m + inset_m
        && p[1] <= t.y_max_m - inset_m
}

/// `message` with a note for every key of [`REMOVED_KEYS`] that `text`
/// still has (when `text` is TOML at all).
fn with_removed_key_hint(text: &str, mut message: String) -> String {
    let Ok(table) = toml::from_str::<toml::Table>(text) else {
        return message;
    };
    for (section, key, why) in REMOVED_KEYS {
        let present = table
            .get(*section)
            .and_then(|v| v.as_table())
            .is_some_and(|t| t.contains_key(*key));
        if present {
            message.push_str(&format!("\nnote: {section}.{key} was {why}"));
        }
    }
    message
}

fn fmt2(p: [f64; 2]) -> String {
    format!("[{}, {}]", p[0], p[1])
}

impl WorldConfig {
    /// Parses and validates a scene; `file` names the source in errors.
    pub fn parse(text: &str, file: &str, overrides: &Overrides) -> Result<Self, ConfigError> {
        let mut cfg: WorldConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_owned(),
            message: with_removed_key_hint(text, e.to_string()),
        })?;
        let cli = Checker {
            file: "<command line>",
        };
        if let Some(s) = overrides.seed {
            cfg.seed = s;
        }
        if let Some(hz) = overrides.camera_hz {
            cli.range("--camera-hz", hz, 0.1, 1000.0)?;
            cfg.camera.rate_hz = hz;
        }
        if let Some(sync) = overrides.camera_sync {
            cfg.camera.sync = sync;
        }
        if let Some(s) = overrides.noise_std {
            cli.range("--noise-std", s, 0.0, 100.0)?;
            cfg.camera.noise_std = s;
        }
        if overrides.single_obstacle {
            cfg.obstacle.truncate(1);
        }
        if let Some(m) = overrides.keep_clear_m {
            cli.range("--keep-clear", m, 0.0, 0.5)?;
            cfg.physics.keep_clear_m = m;
        }
        if let Some(p) = overrides.first_start_m {
            let Some(first) = cfg.obstacle.first_mut() else {
                return Err(cli.bad(
                    "--obstacle-at",
                    "(first obstacle)",
                    "the scene has no obstacle",
                ));
            };
            if !p.iter().all(|v| v.is_finite()) {
                return Err(cli.bad("--obstacle-at", format!("{p:?}"), "must be finite"));
            }
            first.start_m = p;
        }
        if overrides.motion.is_some() || overrides.speed_m_s.is_some() {
            let Some(first) = cfg.obstacle.first_mut() else {
                return Err(cli.bad(
                    "--obstacle/--speed",
                    "(first obstacle)",
                    "the scene has no obstacle to override",
                ));
            };
            if let Some(m) = overrides.motion {
                // A sine replacing a line sweeps the same segment: centred
                // on its midpoint, along its dominant axis, half its length
                // (a sine about the line's start could leave the table).
                if m == MotionKind::Sine && first.motion == MotionKind::Line {
                    let a = first.start_m;
                    let b = first.end_or_default(&cfg.table);
                    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                    first.start_m = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
                    let (axis, half) = if dx.abs() >= dy.abs() {
                        (Axis::X, 0.5 * dx.abs())
                    } else {
                        (Axis::Y, 0.5 * dy.abs())
                    };
                    first.axis = Some(axis);
                    first.amplitude_m = Some(half.max(0.01));
                }
                first.motion = m;
            }
            if let Some(s) = overrides.speed_m_s {
                let (lo, hi) = SPEED_RANGE_M_S;
                cli.range("--speed", s, lo, hi)?;
                first.speed_m_s = s;
            }
        }
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// The embedded default with overrides.
    pub fn default_with(overrides: &Overrides) -> Result<Self, ConfigError> {
        Self::parse(DEFAULT_WORLD_TOML, DEFAULT_SOURCE, overrides)
    }

    /// Checks every value; see the key docs for the ranges.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Checker { file };
        c.range("physics.rate_hz", self.physics.rate_hz, 10.0, 2000.0)?;

        let t = &self.table;
        for (k, v) in [
            ("table.x_min_m", t.x_min_m),
            ("table.x_max_m", t.x_max_m),
            ("table.y_min_m", t.y_min_m),
            ("table.y_max_m", t.y_max_m),
            ("table.z_m", t.z_m),
        ] {
            c.range(k, v, -5.0, 5.0)?;
        }
        if t.x_max_m - t.x_min_m < 0.1 {
            return Err(c.bad(
                "table.x_max_m",
                t.x_max_m,
                "must exceed table.x_min_m by at least 0.1 m",
            ));
        }
        if t.y_max_m - t.y_min_m < 0.1 {
            return Err(c.bad(
                "table.y_max_m",
                t.y_max_m,
                "must exceed table.y_min_m by at least 0.1 m",
            ));
        }

        let cam = &self.camera;
        if !(8..=4096).contains(&cam.width_px) {
            return Err(c.bad("camera.width_px", cam.width_px, "must be within 8..=4096"));
        }
        if !(8..=4096).contains(&cam.height_px) {
            return Err(c.bad("camera.height_px", cam.height_px, "must be within 8..=4096"));
        }
        c.range("camera.rate_hz", cam.rate_hz, 0.1, 1000.0)?;
        c.range("camera.hfov_deg", cam.hfov_deg, 1.0, 170.0)?;
        c.range("camera.x_m", cam.x_m, -5.0, 5.0)?;
        c.range("camera.y_m", cam.y_m, -5.0, 5.0)?;
        c.range("camera.z_m", cam.z_m, t.z_m + 0.3, t.z_m + 10.0)?;
        c.range("camera.noise_std", cam.noise_std, 0.0, 100.0)?;
        c.range(
            "camera.sync_lead_ms",
            cam.sync_lead_ms,
            0.1,
            (500.0 / cam.rate_hz).min(50.0),
        )?;

        c.range("physics.keep_clear_m", self.physics.keep_clear_m, 0.0, 0.5)?;

        let a = &self.arm;
        c.positive("arm.flange_radius_m", a.flange_radius_m, 0.5)?;
        c.range("arm.link_radius_m", a.link_radius_m, 0.03, 0.5)?;
        c.range(
            "arm.standstill_speed_m_s",
            a.standstill_speed_m_s,
            STANDSTILL_SPEED_RANGE_M_S.0,
            STANDSTILL_SPEED_RANGE_M_S.1,
        )?;
        c.positive("arm.grasp_tolerance_m", a.grasp_tolerance_m, 0.2)?;
        c.positive("arm.blob_radius_m", a.blob_radius_m, 0.5)?;

        let o = &self.object;
        c.positive("object.size_m", o.size_m, 0.3)?;
        c.positive("object.height_m", o.height_m, 0.5)?;
        if !on_table(t, o.position_m, 0.5 * o.size_m) {
            return Err(c.bad(
                "object.position_m",
                fmt2(o.position_m),
                "the object must stand fully on the table",
            ));
        }

        let g = &self.goal;
        c.positive("goal.size_m[0]", g.size_m[0], 1.0)?;
        c.positive("goal.size_m[1]", g.size_m[1], 1.0)?;
        c.positive("goal.height_m", g.height_m, 0.5)?;
        let inside = g.position_m[0] - 0.5 * g.size_m[0] >= t.x_min_m
            && g.position_m[0] + 0.5 * g.size_m[0] <= t.x_max_m
            && g.position_m[1] - 0.5 * g.size_m[1] >= t.y_min_m
            && g.position_m[1] + 0.5 * g.size_m[1] <= t.y_max_m;
        if !(g.position_m.iter().all(|v| v.is_finite()) && inside) {
            return Err(c.bad(
                "goal.position_m",
                fmt2(g.position_m),
                "the goal box must stand fully on the table",
            ));
        }
        if g.size_m[0].min(g.size_m[1]) <= o.size_m {
            return Err(c.bad(
                "goal.size_m",
                fmt2(g.size_m),
                "the goal box must be larger than the object",
            ));
        }

        if self.obstacle_class.len() < 2 {
            return Err(c.bad(
                "obstacle_class",
                self.obstacle_class.len(),
                "at least two obstacle classes are required",
            ));
        }
        for (i, k) in self.obstacle_class.iter().enumerate() {
            if k.name.is_empty() {
                return Err(c.bad(
                    format!("obstacle_class[{i}].name"),
                    "\"\"",
                    "must not be empty",
                ));
            }
            if self.obstacle_class[..i].iter().any(|o| o.name == k.name) {
                return Err(c.bad(
                    format!("obstacle_class[{i}].name"),
                    &k.name,
                    "duplicate class name",
                ));
            }
            c.positive(format!("obstacle_class[{i}].radius_m"), k.radius_m, 0.3)?;
            c.positive(format!("obstacle_class[{i}].height_m"), k.height_m, 1.0)?;
        }

        if self.obstacle.len() > shm_schemas::MAX_OBSTACLES {
            return Err(c.bad(
                "obstacle",
                self.obstacle.len(),
                &format!("at most {} obstacles", shm_schemas::MAX_OBSTACLES),
            ));
        }
        for (i, ob) in self.obstacle.iter().enumerate() {
            let key = |k: &str| format!("obstacle[{i}].{k}");
            let Some(class) = self.obstacle_class.iter().find(|k| k.name == ob.class) else {
                return Err(c.bad(key("class"), &ob.class, "no obstacle_class of this name"));
            };
            let r = class.radius_m;
            if !on_table(t, ob.start_m, r) {
                return Err(c.bad(
                    key("start_m"),
                    fmt2(ob.start_m),
                    "the obstacle must stand fully on the table",
                ));
            }
            let (lo, hi) = SPEED_RANGE_M_S;
            c.range(key("speed_m_s"), ob.speed_m_s, lo, hi)?;
            match ob.motion {
                MotionKind::Line => {
                    let end = ob.end_or_default(t);
                    if !on_table(t, end, r) {
                        return Err(c.bad(
                            key("end_m"),
                            fmt2(end),
                            "the line's end must keep the obstacle on the table",
                        ));
                    }
                    let len = ((end[0] - ob.start_m[0]).powi(2) + (end[1] - ob.start_m[1]).powi(2))
                        .sqrt();
                    if len < 0.01 {
                        return Err(c.bad(
                            key("end_m"),
                            fmt2(end),
                            "must be at least 0.01 m from start_m",
                        ));
                    }
                }
                MotionKind::Sine => {
                    let amp = ob.amplitude_m.unwrap_or(DEFAULT_AMPLITUDE_M);
                    c.range(key("amplitude_m"), amp, 0.01, 1.0)?;
                    let dir = match ob.axis.unwrap_or(Axis::Y) {
                        Axis::X => [1.0, 0.0],
                        Axis::Y => [0.0, 1.0],
                    };
                    for sgn in [-1.0, 1.0] {
                        let p = [
                            ob.start_m[0] + sgn * amp * dir[0],
                            ob.start_m[1] + sgn * amp * dir[1],
                        ];
                        if !on_table(t, p, r) {
                            return Err(c.bad(
                                key("amplitude_m"),
                                amp,
                                "start_m +- amplitude_m along the axis leaves the table",
                            ));
                        }
                    }
                }
                MotionKind::Walk => {
                    let tr = ob.turn_rate_rad_s.unwrap_or(DEFAULT_TURN_RATE);
                    c.range(key("turn_rate_rad_s"), tr, 0.0, 20.0)?;
                }
                MotionKind::Adversarial | MotionKind::Static => {}
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(edit: impl Fn(&str) -> String) -> Result<WorldConfig, ConfigError> {
        WorldConfig::parse(
            &edit(DEFAULT_WORLD_TOML),
            "test.toml",
            &Overrides::default(),
        )
    }

    fn invalid_key(r: Result<WorldConfig, ConfigError>) -> (String, String, String) {
        match r {
            Err(ConfigError::Invalid {
                file, key, value, ..
            }) => (file, key, value),
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn embedded_default_is_valid_and_has_two_classes() {
        let cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
        assert!(cfg.obstacle_class.len() >= 2);
        assert_eq!(cfg.camera.width_px, 320);
        assert_eq!(cfg.camera.height_px, 240);
        assert_eq!(cfg.camera.rate_hz, 25.0);
        assert_eq!(cfg.camera.sync, CameraSync::TaskCycle);
        assert_eq!(cfg.camera.sync_lead_ms, 2.0);
        assert_eq!(cfg.camera.noise_std, 4.0);
        assert_eq!(cfg.obstacle[0].motion, MotionKind::Line);
    }

    #[test]
    fn unknown_key_is_refused_with_its_name_and_line() {
        let e = with(|s| s.replace("[table]\n", "[table]\nlenght_m = 3\n")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("test.toml:"), "{msg}");
        assert!(msg.contains("lenght_m"), "{msg}");
        assert!(msg.contains("line"), "{msg}");
    }

    #[test]
    fn the_removed_contact_height_margin_is_refused_with_a_hint() {
        let e = with(|s| {
            s.replace(
                "flange_radius_m = 0.04\n",
                "flange_radius_m = 0.04\ncontact_height_margin_m = 0.02\n",
            )
        })
        .unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::Parse { .. }), "{msg}");
        assert!(msg.starts_with("test.toml:"), "{msg}");
        assert!(msg.contains("contact_height_margin_m"), "{msg}");
        assert!(msg.contains("separation < 0"), "{msg}");
        assert!(msg.contains("line"), "{msg}");
        // Another unknown key gets no such note.
        let msg = with(|s| s.replace("[arm]\n", "[arm]\nflange_raduis_m = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(!msg.contains("note:"), "{msg}");
    }

    #[test]
    fn standstill_speed_is_required_and_checked() {
        let cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
        assert_eq!(cfg.arm.standstill_speed_m_s, 0.005);
        for bad in ["0.0", "0.00005", "0.2", "nan", "inf", "-0.005"] {
            let r = with(|s| {
                s.replace(
                    "standstill_speed_m_s = 0.005",
                    &format!("standstill_speed_m_s = {bad}"),
                )
            });
            assert_eq!(invalid_key(r).1, "arm.standstill_speed_m_s", "{bad}");
        }
        for good in ["0.0001", "0.1"] {
            with(|s| {
                s.replace(
                    "standstill_speed_m_s = 0.005",
                    &format!("standstill_speed_m_s = {good}"),
                )
            })
            .unwrap();
        }
        let msg = with(|s| s.replace("standstill_speed_m_s = 0.005\n", ""))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("standstill_speed_m_s"), "{msg}");
    }

    #[test]
    fn speed_outside_range_names_file_key_and_value() {
        let r = with(|s| s.replace("speed_m_s = 0.2", "speed_m_s = 2.5"));
        let (file, key, value) = invalid_key(r);
        assert_eq!(
            (file.as_str(), key.as_str(), value.as_str()),
            ("test.toml", "obstacle[0].speed_m_s", "2.5")
        );
        with(|s| s.replace("speed_m_s = 0.2", "speed_m_s = 2.0")).unwrap();
        let r = with(|s| s.replace("speed_m_s = 0.15", "speed_m_s = 0.05"));
        assert_eq!(invalid_key(r).1, "obstacle[1].speed_m_s");
    }

    #[test]
    fn off_table_positions_and_unknown_classes_are_refused() {
        let r = with(|s| s.replace("start_m = [0.65, 0.25]", "start_m = [0.9, 0.25]"));
        assert_eq!(invalid_key(r).1, "obstacle[0].start_m");
        let r = with(|s| s.replace("end_m = [0.65, -0.25]", "end_m = [0.65, -0.39]"));
        assert_eq!(invalid_key(r).1, "obstacle[0].end_m");
        let r = with(|s| s.replace("amplitude_m = 0.2", "amplitude_m = 0.5"));
        assert_eq!(invalid_key(r).1, "obstacle[1].amplitude_m");
        let r = with(|s| s.replace("class = \"blue\"", "class = \"green\""));
        let (_, key, value) = invalid_key(r);
        assert_eq!(
            (key.as_str(), value.as_str()),
            ("obstacle[1].class", "green")
        );
        let r = with(|s| s.replace("position_m = [0.45, 0.2]", "position_m = [0.1, 0.2]"));
        assert_eq!(invalid_key(r).1, "object.position_m");
    }

    #[test]
    fn bad_camera_values_are_refused() {
        let r = with(|s| s.replace("width_px = 320", "width_px = 0"));
        assert_eq!(invalid_key(r).1, "camera.width_px");
        let r = with(|s| s.replace("noise_std = 4.0", "noise_std = -1.0"));
        assert_eq!(invalid_key(r).1, "camera.noise_std");
        let r = with(|s| s.replace("hfov_deg = 36.0", "hfov_deg = nan"));
        assert_eq!(invalid_key(r).1, "camera.hfov_deg");
    }

    #[test]
    fn one_class_is_not_enough() {
        let r = with(|s| {
            let start = s.find("[[obstacle_class]]\nname = \"blue\"").unwrap();
            let end = s[start..].find("\n\n").unwrap() + start;
            let mut t = s.to_owned();
            t.replace_range(start..end, "");
            t.replace("class = \"blue\"", "class = \"red\"")
        });
        assert_eq!(invalid_key(r).1, "obstacle_class");
    }

    #[test]
    fn every_motion_override_of_the_default_scene_is_valid() {
        for m in [
            MotionKind::Line,
            MotionKind::Sine,
            MotionKind::Walk,
            MotionKind::Adversarial,
        ] {
            let o = Overrides {
                motion: Some(m),
                speed_m_s: Some(0.45),
                ..Overrides::default()
            };
            let cfg = WorldConfig::default_with(&o).unwrap_or_else(|e| panic!("{m:?}: {e}"));
            assert_eq!(cfg.obstacle[0].motion, m);
        }
    }

    #[test]
    fn overrides_replace_the_first_obstacle_and_are_checked() {
        let o = Overrides {
            seed: Some(7),
            motion: Some(MotionKind::Adversarial),
            speed_m_s: Some(0.5),
            camera_hz: Some(10.0),
            noise_std: Some(0.0),
            ..Overrides::default()
        };
        let cfg = WorldConfig::default_with(&o).unwrap();
        assert_eq!(cfg.seed, 7);
        assert_eq!(cfg.obstacle[0].motion, MotionKind::Adversarial);
        assert_eq!(cfg.obstacle[0].speed_m_s, 0.5);
        assert_eq!(cfg.camera.rate_hz, 10.0);
        let bad = Overrides {
            speed_m_s: Some(2.5),
            ..Overrides::default()
        };
        let (file, key, value) = invalid_key(WorldConfig::default_with(&bad));
        assert_eq!(
            (file.as_str(), key.as_str(), value.as_str()),
            ("<command line>", "--speed", "2.5")
        );
    }

    #[test]
    fn keep_clear_is_overridden_within_its_range() {
        let o = Overrides {
            keep_clear_m: Some(0.0),
            ..Overrides::default()
        };
        assert_eq!(
            WorldConfig::default_with(&o).unwrap().physics.keep_clear_m,
            0.0
        );
        for bad in [-0.01, 0.6, f64::NAN] {
            let o = Overrides {
                keep_clear_m: Some(bad),
                ..Overrides::default()
            };
            let (file, key, _) = invalid_key(WorldConfig::default_with(&o));
            assert_eq!(
                (file.as_str(), key.as_str()),
                ("<command line>", "--keep-clear")
            );
        }
    }

    #[test]
    fn a_single_static_obstacle_can_be_placed() {
        let o = Overrides {
            motion: Some(MotionKind::Static),
            first_start_m: Some([0.5, -0.1]),
            single_obstacle: true,
            ..Overrides::default()
        };
        let cfg = WorldConfig::default_with(&o).unwrap();
        assert_eq!(cfg.obstacle.len(), 1);
        assert_eq!(cfg.obstacle[0].motion, MotionKind::Static);
        assert_eq!(cfg.obstacle[0].start_m, [0.5, -0.1]);
        // Off the table: refused with the key.
        let off = Overrides {
            first_start_m: Some([5.0, 0.0]),
            ..o.clone()
        };
        assert!(WorldConfig::default_with(&off).is_err());
        let mut m = crate::person::PersonMotion::new(&cfg.obstacle[0], &cfg.table, 0.05, 0);
        for _ in 0..100 {
            m.step(0.01, Some([0.3, 0.0]));
        }
        assert_eq!(m.position_m(), [0.5, -0.1]);
    }
}
