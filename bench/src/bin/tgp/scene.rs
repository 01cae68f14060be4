//! The bench scene: the world, its rendered frames, the tracker and MPC
//! configurations, the nominal path.

use apprentice_daemon::tgp::min_jerk;
use apprentice_daemon::tgp::mpc::{MpcConfig, ObstacleClass, ObstacleDims};
use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_daemon::tgp::tracker::{ObstacleClassConfig, TrackerConfig};
use apprentice_sim_world::config::{Axis, MotionKind, Overrides, WorldConfig};
use apprentice_sim_world::render::Renderer;
use apprentice_sim_world::world::World;
use nalgebra::Vector3;
use shm_schemas::CameraFrameHeader;

use crate::{DT_S, LOW_Z_M, PICK_XY_M, PLACE_XY_M, SIGMA_M};

/// The scene's period, s: the ring of frames covers it exactly.
pub(crate) const SCENE_PERIOD_S: f64 = 5.0;

/// The default scene with two obstacles that cross the pick-and-place path
/// (x = 0.45, y 0.2 -> -0.25), both periodic with 5 s: red back and forth
/// along y = 0 between x = 0.30 and 0.60 at 0.12 m/s, blue a sinusoid along
/// x about (0.45, -0.10) with amplitude 0.12 m and period 5 s. The arm blob
/// is not drawn (the nominal path's period differs from the ring's).
///
/// `obstacles` (2..=10) adds lines across the table beside the two, red
/// and blue in turn; `speed_m_s` sets every obstacle's speed (the line's
/// length or the sine's amplitude adjusted so that its period still divides
/// the scene's 5 s: a line of at most 0.3 m, a sine of at most 0.12 m).
pub(crate) fn scene(
    seed: u64,
    obstacles: usize,
    speed_m_s: Option<f64>,
) -> Result<WorldConfig, String> {
    if !(2..=10).contains(&obstacles) {
        return Err(format!("--obstacles {obstacles}: must be within 2..=10"));
    }
    let mut cfg = WorldConfig::default_with(&Overrides {
        seed: Some(seed),
        ..Overrides::default()
    })
    .map_err(|e| e.to_string())?;
    cfg.arm.draw = false;
    // The person's keep-clear zones (world.toml, 10 cm around the pick spot
    // and the goal) bend the red line near the pick spot, and the ring is
    // then not periodic (a 5 cm jump at the wrap): the bench measures the
    // pipeline on the scene it had before them.
    cfg.physics.keep_clear_m = 0.0;
    if cfg.obstacle.len() < 2 {
        return Err("the default scene no longer has two obstacles".into());
    }
    cfg.obstacle.truncate(2);
    let red = &mut cfg.obstacle[0];
    red.class = "red".into();
    red.motion = MotionKind::Line;
    let (a, b) = periodic_line([0.45, 0.0], 0, speed_m_s.unwrap_or(0.12));
    red.start_m = a;
    red.end_m = Some(b);
    red.speed_m_s = speed_m_s.unwrap_or(0.12);
    let blue = &mut cfg.obstacle[1];
    blue.class = "blue".into();
    blue.motion = MotionKind::Sine;
    blue.start_m = [0.45, -0.10];
    blue.axis = Some(Axis::X);
    let (amplitude, speed) = periodic_sine(speed_m_s);
    blue.amplitude_m = Some(amplitude);
    blue.speed_m_s = speed;
    // Further obstacles: lines along x across the transfer (y within
    // +-0.12 m: clear of the object and the goal box, which obstacles do
    // not cross), alternating class, each with its own centre and speed.
    for i in 2..obstacles {
        let mut o = cfg.obstacle[i % 2].clone();
        o.class = if i % 2 == 0 { "red" } else { "blue" }.into();
        o.motion = MotionKind::Line;
        o.axis = None;
        o.amplitude_m = None;
        let x = 0.40 + 0.025 * ((i * 3) % 5) as f64;
        let y = -0.12 + 0.24 * ((i * 5) % 8) as f64 / 7.0;
        let v = speed_m_s.unwrap_or(0.1 + 0.02 * i as f64);
        let (a, b) = periodic_line([x, y], 0, v);
        o.start_m = a;
        o.end_m = Some(b);
        o.speed_m_s = v;
        cfg.obstacle.push(o);
    }
    cfg.validate("<tgp bench scene>")
        .map_err(|e| e.to_string())?;
    Ok(cfg)
}

/// End points of a back-and-forth line about `centre` along `axis` (0: x,
/// 1: y) at `speed`, at most 0.3 m long, whose period (twice its length
/// over the speed) divides [`SCENE_PERIOD_S`].
fn periodic_line(centre: [f64; 2], axis: usize, speed_m_s: f64) -> ([f64; 2], [f64; 2]) {
    // 2 L / v = T / m  =>  L = v T / (2 m), the smallest m with L <= 0.3.
    let m = (speed_m_s * SCENE_PERIOD_S / (2.0 * 0.3)).ceil().max(1.0);
    let half = 0.5 * speed_m_s * SCENE_PERIOD_S / (2.0 * m);
    let (mut a, mut b) = (centre, centre);
    a[axis] -= half;
    b[axis] += half;
    (a, b)
}

/// Amplitude and peak speed of the blue sinusoid: 0.12 m and a 5 s period
/// by default; at `speed` the amplitude that makes a period of 5 s / m with
/// the smallest m keeping it at most 0.12 m.
fn periodic_sine(speed_m_s: Option<f64>) -> (f64, f64) {
    let Some(v) = speed_m_s else {
        return (0.12, 2.0 * std::f64::consts::PI * 0.12 / SCENE_PERIOD_S);
    };
    // v = 2 pi A / (T / m)  =>  A = v T / (2 pi m).
    let m = (v * SCENE_PERIOD_S / (2.0 * std::f64::consts::PI * 0.12))
        .ceil()
        .max(1.0);
    (v * SCENE_PERIOD_S / (2.0 * std::f64::consts::PI * m), v)
}

/// Frames rendered ahead: one buffer each, allocated before the loop.
pub(crate) struct FrameRing {
    pub(crate) header: CameraFrameHeader,
    pub(crate) frames: Vec<Vec<u8>>,
    /// Largest obstacle displacement between the last frame and frame 0
    /// advanced by one period, m (how periodic the ring is).
    pub(crate) wrap_jump_m: f64,
}

pub(crate) fn render_ring(cfg: &WorldConfig, frames: usize) -> FrameRing {
    let mut world = World::new(cfg);
    let mut renderer = Renderer::new(cfg, cfg.seed);
    let mut header = CameraFrameHeader::default();
    renderer.camera().fill_header(&mut header);
    let physics_steps = (DT_S * cfg.physics.rate_hz).round().max(1.0) as usize;
    let physics_dt = DT_S / physics_steps as f64;
    let mut ring = Vec::with_capacity(frames);
    let n_obs = cfg.obstacle.len();
    let first: Vec<Option<[f64; 2]>> = (0..n_obs).map(|i| world.obstacle_position(i)).collect();
    for k in 0..frames {
        let truth = world.truth(k as u64, k as u64);
        let mut buf = vec![0u8; renderer.frame_len()];
        renderer.render_bytes(&truth, &mut buf);
        ring.push(buf);
        for _ in 0..physics_steps {
            world.step(physics_dt);
        }
    }
    let wrap_jump_m = (0..n_obs)
        .filter_map(|i| Some((first[i]?, world.obstacle_position(i)?)))
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    FrameRing {
        header,
        frames: ring,
        wrap_jump_m,
    }
}

pub(crate) fn tracker_config(cfg: &WorldConfig) -> TrackerConfig {
    let classes = cfg
        .obstacle_class
        .iter()
        .map(|k| ObstacleClassConfig {
            name: k.name.clone(),
            rgb: k.colour_rgb,
            chroma_tolerance: 0.12,
            radius_m: k.radius_m,
            height_m: k.height_m,
        })
        .collect();
    TrackerConfig {
        table_z_m: cfg.table.z_m,
        max_width_px: cfg.camera.width_px,
        max_height_px: cfg.camera.height_px,
        ..TrackerConfig::with_classes(classes)
    }
}

/// Weight of an isotropic term whose equilibrium clearance against the
/// attraction is `d` (inverse of `clearance_m`).
pub(crate) fn weight_for_clearance(d_m: f64, attraction: f64) -> f64 {
    2.0 * attraction * SIGMA_M * SIGMA_M * (d_m * d_m / (2.0 * SIGMA_M * SIGMA_M)).exp()
}

/// One planar class per scene class: clearance = cylinder radius + the
/// flange radius + 1 cm.
pub(crate) fn mpc_classes(cfg: &WorldConfig, attraction: f64) -> Vec<ObstacleClass> {
    cfg.obstacle_class
        .iter()
        .map(|k| {
            let d = k.radius_m + cfg.arm.flange_radius_m + 0.01;
            ObstacleClass::isotropic(
                ObstacleDims::Planar,
                SIGMA_M,
                weight_for_clearance(d, attraction),
            )
        })
        .collect()
}

/// The daemon's obstacle terms (config/task.toml, columns), checked to
/// name the scene's classes in the same order.
pub(crate) fn column_classes(cfg: &WorldConfig) -> Result<Vec<ObstacleClass>, String> {
    let task = TaskConfig::embedded().map_err(|e| e.to_string())?;
    let names: Vec<&str> = task
        .obstacle_term
        .iter()
        .map(|t| t.class.as_str())
        .collect();
    let scene: Vec<&str> = cfg.obstacle_class.iter().map(|k| k.name.as_str()).collect();
    if names != scene {
        return Err(format!(
            "task.toml's obstacle terms {names:?} do not match the scene's classes {scene:?}"
        ));
    }
    Ok(task.obstacle_classes())
}

/// A closed pick-and-place cycle sampled at 20 ms: rest at the pick, lift,
/// transfer, lower, rest at the place, lift, transfer back, lower (380
/// samples, 7.6 s, minimum-jerk segments; peak 8.4 mm per step, below the
/// 10 mm action bound), repeated to `len` samples.
pub(crate) fn nominal(len: usize, high_z_m: f64) -> Vec<Vector3<f64>> {
    let pick_lo = Vector3::new(PICK_XY_M[0], PICK_XY_M[1], LOW_Z_M);
    let pick_hi = Vector3::new(PICK_XY_M[0], PICK_XY_M[1], high_z_m);
    let place_lo = Vector3::new(PLACE_XY_M[0], PLACE_XY_M[1], LOW_Z_M);
    let place_hi = Vector3::new(PLACE_XY_M[0], PLACE_XY_M[1], high_z_m);
    let segments = [
        (pick_lo, pick_lo, 10),
        (pick_lo, pick_hi, 40),
        (pick_hi, place_hi, 100),
        (place_hi, place_lo, 40),
        (place_lo, place_lo, 10),
        (place_lo, place_hi, 40),
        (place_hi, pick_hi, 100),
        (pick_hi, pick_lo, 40),
    ];
    let mut cycle = Vec::new();
    for (a, b, n) in segments {
        for i in 0..n {
            let (s, _) = min_jerk(i as f64 / n as f64);
            cycle.push(a + (b - a) * s);
        }
    }
    (0..len).map(|i| cycle[i % cycle.len()]).collect()
}

pub(crate) fn mpc_config(horizon: usize, nominal_len: usize) -> MpcConfig {
    MpcConfig {
        horizon_steps: horizon,
        max_nominal_len: nominal_len,
        ..MpcConfig::default()
    }
}
