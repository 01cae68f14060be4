//! The synthetic top-down camera: renders a [`WorldTruth`] snapshot into an
//! RGB8 image (row-major, `width_px * 3` bytes per row).
//!
//! The camera is a [`PinholeCamera::top_down`] over the table: image right =
//! base -y, image down = base -x, so horizontal discs and axis-aligned
//! rectangles project to discs and axis-aligned rectangles. Each shape is
//! drawn at its own height (an obstacle's top face at `table z + height`,
//! the goal box rim at its wall height, the arm blob at the flange): at every
//! pixel the highest shape wins (the arm occludes what is under it). The
//! goal box is a filled rectangle (its floor colour) with a wall-coloured
//! outline of the wall thickness (`WALL_M`). Noise: independent per pixel
//! and channel, a Gaussian of `noise_std` grey levels rounded to whole grey
//! levels (the image is 8-bit), drawn by inverse CDF from a 65,536-entry
//! table with 16 bits of a seeded ChaCha8 generator per draw (same seed,
//! same noise).
//!
//! Speed: shapes are painted in height order, each only over the pixels of
//! its bounding box, and a noise draw is one table look-up; at 320x240 with
//! obstacles a frame costs a fraction of the per-pixel shape test and
//! per-pixel Gaussian it replaced (`bench render` times both in one run;
//! figures in docs/BENCHMARKS.md).
//!
//! Pure: no IPC, no OS.

use core::mem::MaybeUninit;

use apprentice_daemon::tgp::camera::PinholeCamera;
use nalgebra::Vector3;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shm_schemas::{MAX_OBSTACLES, WorldTruth};

use crate::config::{ObjectShape, Rgb, WorldConfig};

/// Drawn thickness of the goal box walls, m.
pub const WALL_M: f64 = 0.01;

/// The camera the scene config describes.
pub fn camera_of(cfg: &WorldConfig) -> PinholeCamera {
    let c = &cfg.camera;
    PinholeCamera::top_down(
        c.width_px,
        c.height_px,
        c.hfov_deg.to_radians(),
        c.x_m,
        c.y_m,
        c.z_m,
    )
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    /// Centre (u, v) and radius, px.
    Disc { u: f64, v: f64, r: f64 },
    /// u and v ranges, px (inclusive pixel centres inside).
    Rect { u0: f64, u1: f64, v0: f64, v1: f64 },
}

impl Shape {
    #[inline]
    fn covers(&self, u: f64, v: f64) -> bool {
        match *self {
            Shape::Disc { u: cu, v: cv, r } => (u - cu).powi(2) + (v - cv).powi(2) <= r * r,
            Shape::Rect { u0, u1, v0, v1 } => u >= u0 && u <= u1 && v >= v0 && v <= v1,
        }
    }

    /// Rows the shape touches, clipped to the image.
    fn rows(&self, h: u32) -> (u32, u32) {
        match *self {
            Shape::Disc { v, r, .. } => pixel_span(v - r, v + r, h),
            Shape::Rect { v0, v1, .. } => pixel_span(v0, v1, h),
        }
    }

    /// Columns the shape touches, clipped to the image.
    fn columns(&self, w: u32) -> (u32, u32) {
        match *self {
            Shape::Disc { u, r, .. } => pixel_span(u - r, u + r, w),
            Shape::Rect { u0, u1, .. } => pixel_span(u0, u1, w),
        }
    }
}

/// The pixel indices `a..=b` of an image `n` pixels wide holds: `(1, 0)`
/// (empty) when none.
fn pixel_span(a: f64, b: f64, n: u32) -> (u32, u32) {
    let lo = a.ceil().max(0.0);
    let hi = b.floor().min(n as f64 - 1.0);
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return (1, 0);
    }
    (lo as u32, hi as u32)
}

#[derive(Debug, Clone, Copy)]
struct Item {
    shape: Shape,
    z_m: f64,
    rgb: Rgb,
}

/// Upper bound of shapes in one frame: table, goal (fill + 4 walls),
/// object, obstacles, arm.
const MAX_ITEMS: usize = 8 + MAX_OBSTACLES;

/// Renders frames; owns the noise generator.
pub struct Renderer {
    cam: PinholeCamera,
    background: Rgb,
    table: Item,
    goal_fill: Rgb,
    goal_wall: Rgb,
    goal_size_m: [f64; 2],
    goal_height_m: f64,
    object_shape: ObjectShape,
    object_size_m: f64,
    object_height_m: f64,
    object_rgb: Rgb,
    class_rgb: [Rgb; 16],
    arm: Option<(f64, Rgb)>,
    /// Inverse CDF of the rounded noise, grey levels; `None`: no noise.
    noise: Option<Box<NoiseTable>>,
    rng: ChaCha8Rng,
    /// One row of colours before the noise (width entries).
    row: Vec<Rgb>,
}

/// Entries of the noise's inverse-CDF table (16 bits per draw).
const NOISE_TABLE_LEN: usize = 1 << 16;

/// `table[i]` = the smallest integer k with P(round(sigma Z) <= k) >
/// (i + 0.5) / 65,536, Z standard normal: each grey-level offset k fills a
/// share of the table equal to its probability, to within one entry.
pub struct NoiseTable([i16; NOISE_TABLE_LEN]);

impl NoiseTable {
    /// The table for a standard deviation of `sigma` grey levels (> 0).
    pub fn new(sigma: f64) -> Box<Self> {
        let mut t = Box::new(Self([0; NOISE_TABLE_LEN]));
        // P(round(sigma Z) <= k) = Phi((k + 1/2) / sigma).
        let cdf =
            |k: i32| 0.5 * libm::erfc(-(f64::from(k) + 0.5) / (sigma * core::f64::consts::SQRT_2));
        // Beyond 255 the offset saturates any 8-bit value anyway.
        let mut k = -256i32;
        let mut below = cdf(k);
        for (i, slot) in t.0.iter_mut().enumerate() {
            let p = (i as f64 + 0.5) / NOISE_TABLE_LEN as f64;
            while below <= p && k < 256 {
                k += 1;
                below = cdf(k);
            }
            *slot = k as i16;
        }
        t
    }

    /// The offset for 16 random bits.
    #[inline]
    pub fn offset(&self, bits: u16) -> i16 {
        self.0[bits as usize]
    }

    /// How many entries hold `k`: the table's probability of k is this /
    /// 65,536.
    pub fn count(&self, k: i16) -> usize {
        self.0.iter().filter(|&&v| v == k).count()
    }
}

impl Renderer {
    /// A renderer for the validated scene; the noise is seeded with `seed`.
    pub fn new(cfg: &WorldConfig, seed: u64) -> Self {
        let cam = camera_of(cfg);
        let t = &cfg.table;
        let table = Item {
            shape: rect_shape(&cam, [t.x_min_m, t.x_max_m], [t.y_min_m, t.y_max_m], t.z_m),
            z_m: t.z_m,
            rgb: t.colour_rgb,
        };
        let mut class_rgb = [[0u8; 3]; 16];
        for (slot, k) in class_rgb.iter_mut().zip(&cfg.obstacle_class) {
            *slot = k.colour_rgb;
        }
        let sigma = cfg.camera.noise_std;
        Self {
            cam,
            background: cfg.camera.background_rgb,
            table,
            goal_fill: cfg.goal.colour_rgb,
            goal_wall: cfg.goal.wall_colour_rgb,
            goal_size_m: cfg.goal.size_m,
            goal_height_m: cfg.goal.height_m,
            object_shape: cfg.object.shape,
            object_size_m: cfg.object.size_m,
            object_height_m: cfg.object.height_m,
            object_rgb: cfg.object.colour_rgb,
            class_rgb,
            arm: cfg
                .arm
                .draw
                .then_some((cfg.arm.blob_radius_m, cfg.arm.colour_rgb)),
            noise: (sigma > 0.0 && sigma.is_finite()).then(|| NoiseTable::new(sigma)),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xCA3E_2A00_0000_0001),
            row: vec![[0; 3]; cam.width_px as usize],
        }
    }

    /// The camera model (for the frame header).
    pub fn camera(&self) -> &PinholeCamera {
        &self.cam
    }

    /// Image size in bytes (`height * width * 3`).
    pub fn frame_len(&self) -> usize {
        self.cam.width_px as usize * self.cam.height_px as usize * 3
    }

    fn items(&self, s: &WorldTruth, out: &mut [Option<Item>; MAX_ITEMS]) {
        let cam = &self.cam;
        let mut n = 0;
        let mut push = |it: Item| {
            if n < MAX_ITEMS {
                out[n] = Some(it);
                n += 1;
            }
        };
        push(self.table);
        let z0 = self.table.z_m;
        let g = s.goal_base_p_m;
        let (hx, hy) = (0.5 * self.goal_size_m[0], 0.5 * self.goal_size_m[1]);
        // The floor a hair above the table, walls at the rim height.
        push(Item {
            shape: rect_shape(cam, [g[0] - hx, g[0] + hx], [g[1] - hy, g[1] + hy], z0),
            z_m: z0 + 1e-6,
            rgb: self.goal_fill,
        });
        let zr = z0 + self.goal_height_m;
        for (xs, ys) in [
            ([g[0] - hx, g[0] - hx + WALL_M], [g[1] - hy, g[1] + hy]),
            ([g[0] + hx - WALL_M, g[0] + hx], [g[1] - hy, g[1] + hy]),
            ([g[0] - hx, g[0] + hx], [g[1] - hy, g[1] - hy + WALL_M]),
            ([g[0] - hx, g[0] + hx], [g[1] + hy - WALL_M, g[1] + hy]),
        ] {
            push(Item {
                shape: rect_shape(cam, xs, ys, zr),
                z_m: zr,
                rgb: self.goal_wall,
            });
        }
        let o = s.object_base_p_m;
        let top = o[2] + self.object_height_m;
        let half = 0.5 * self.object_size_m;
        if o.iter().all(|v| v.is_finite()) {
            let shape = match self.object_shape {
                ObjectShape::Box => rect_shape(
                    cam,
                    [o[0] - half, o[0] + half],
                    [o[1] - half, o[1] + half],
                    top,
                ),
                ObjectShape::Cylinder => disc_shape(cam, [o[0], o[1]], half, top),
            };
            push(Item {
                shape,
                z_m: top,
                rgb: self.object_rgb,
            });
        }
        for ob in s.obstacles.iter().take(s.obstacle_count as usize) {
            if ob.active == 0 {
                continue;
            }
            let top = ob.base_p_m[2] + ob.height_m;
            push(Item {
                shape: disc_shape(cam, [ob.base_p_m[0], ob.base_p_m[1]], ob.radius_m, top),
                z_m: top,
                rgb: self.class_rgb[(ob.class_id as usize).min(15)],
            });
        }
        if let Some((r, rgb)) = self.arm {
            let p = s.ee_base_p_m;
            if p.iter().all(|v| v.is_finite()) && p[2] < cam.base_t_camera.translation.z {
                push(Item {
                    shape: disc_shape(cam, [p[0], p[1]], r, p[2]),
                    z_m: p[2],
                    rgb,
                });
            }
        }
    }

    /// Renders the snapshot into `out` (`frame_len()` bytes; extra bytes
    /// are left alone, a short buffer renders only the rows that fit).
    ///
    /// At every pixel the highest shape covering it wins, the later one of
    /// equal height: the shapes are painted lowest first (a stable sort),
    /// each over its bounding box only.
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall; O(pixels + shape areas).
    pub fn render(&mut self, s: &WorldTruth, out: &mut [MaybeUninit<u8>]) {
        let mut items = [None; MAX_ITEMS];
        self.items(s, &mut items);
        let (w, h) = (self.cam.width_px as usize, self.cam.height_px as usize);
        // Painter's order: lowest first; `sort_by` is stable, so of equal
        // heights the later item is painted last and wins, as before.
        items.sort_by(|a, b| match (a, b) {
            (Some(a), Some(b)) => a.z_m.total_cmp(&b.z_m),
            (Some(_), None) => core::cmp::Ordering::Less,
            (None, Some(_)) => core::cmp::Ordering::Greater,
            (None, None) => core::cmp::Ordering::Equal,
        });
        // Each shape's rows and columns, clipped to the image.
        let mut boxes = [((1u32, 0u32), (1u32, 0u32)); MAX_ITEMS];
        for (b, it) in boxes.iter_mut().zip(items.iter()) {
            if let Some(it) = it {
                *b = (it.shape.rows(h as u32), it.shape.columns(w as u32));
            }
        }
        let row = &mut self.row[..w];
        for (v, out_row) in out.chunks_exact_mut(w * 3).take(h).enumerate() {
            let vf = v as f64;
            row.fill(self.background);
            for (it, &((r0, r1), (c0, c1))) in items.iter().zip(boxes.iter()) {
                let Some(it) = it else { break };
                if (v as u32) < r0 || (v as u32) > r1 || c0 > c1 {
                    continue;
                }
                for (u, px) in row
                    .iter_mut()
                    .enumerate()
                    .take(c1 as usize + 1)
                    .skip(c0 as usize)
                {
                    if it.shape.covers(u as f64, vf) {
                        *px = it.rgb;
                    }
                }
            }
            match &self.noise {
                None => {
                    for (bytes, rgb) in out_row.chunks_exact_mut(3).zip(row.iter()) {
                        for (b, c) in bytes.iter_mut().zip(rgb) {
                            b.write(*c);
                        }
                    }
                }
                Some(table) => {
                    // Four 16-bit draws per 64-bit word of the generator.
                    let mut bits = 0u64;
                    let mut left = 0u32;
                    for (b, c) in out_row.iter_mut().zip(row.iter().flatten()) {
                        if left == 0 {
                            bits = self.rng.next_u64();
                            left = 4;
                        }
                        let k = table.offset(bits as u16);
                        bits >>= 16;
                        left -= 1;
                        b.write((i16::from(*c) + k).clamp(0, 255) as u8);
                    }
                }
            }
        }
    }

    /// The renderer this one replaced, kept as the reference of the tests
    /// and the baseline of `bench render`: every shape tested at every
    /// pixel, the highest wins, and a `rand_distr` Gaussian per channel
    /// rounded to the nearest grey level (its own generator, seeded as
    /// [`new`](Self::new) seeds this one's). Same image as
    /// [`render`](Self::render) without noise; the same distribution of
    /// noise, not the same draws.
    #[doc(hidden)]
    pub fn render_per_pixel(
        &mut self,
        s: &WorldTruth,
        sigma: f64,
        rng: &mut ChaCha8Rng,
        out: &mut [u8],
    ) {
        use rand_distr::{Distribution, Normal};
        let noise = (sigma > 0.0)
            .then(|| Normal::new(0.0, sigma).ok())
            .flatten();
        let mut items = [None; MAX_ITEMS];
        self.items(s, &mut items);
        let (w, h) = (self.cam.width_px as usize, self.cam.height_px as usize);
        let mut rows = [(1u32, 0u32); MAX_ITEMS];
        for (r, it) in rows.iter_mut().zip(items.iter()) {
            if let Some(it) = it {
                *r = it.shape.rows(h as u32);
            }
        }
        for (v, row) in out.chunks_exact_mut(w * 3).take(h).enumerate() {
            let vf = v as f64;
            for (u, px) in row.chunks_exact_mut(3).enumerate() {
                let uf = u as f64;
                let mut best_z = f64::NEG_INFINITY;
                let mut rgb = self.background;
                for (it, &(r0, r1)) in items.iter().zip(rows.iter()) {
                    let Some(it) = it else { continue };
                    if (v as u32) < r0 || (v as u32) > r1 || it.z_m < best_z {
                        continue;
                    }
                    if it.shape.covers(uf, vf) {
                        best_z = it.z_m;
                        rgb = it.rgb;
                    }
                }
                for (byte, c) in px.iter_mut().zip(rgb) {
                    *byte = match &noise {
                        Some(n) => (c as f64 + n.sample(rng)).round().clamp(0.0, 255.0) as u8,
                        None => c,
                    };
                }
            }
        }
    }

    /// [`render`](Self::render) into initialised bytes.
    pub fn render_bytes(&mut self, s: &WorldTruth, out: &mut [u8]) {
        // SAFETY: `MaybeUninit<u8>` has the layout of `u8`, and `render`
        // only ever writes initialised values, so `out` stays initialised.
        let out = unsafe {
            core::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<MaybeUninit<u8>>(), out.len())
        };
        self.render(s, out);
    }
}

fn disc_shape(cam: &PinholeCamera, c: [f64; 2], r: f64, z: f64) -> Shape {
    let centre = cam.project(&Vector3::new(c[0], c[1], z));
    let rim = cam.project(&Vector3::new(c[0] + r, c[1], z));
    match (centre, rim) {
        (Some((u, v)), Some((ru, rv))) => Shape::Disc {
            u,
            v,
            r: (ru - u).hypot(rv - v),
        },
        _ => Shape::Rect {
            u0: 1.0,
            u1: 0.0,
            v0: 1.0,
            v1: 0.0,
        },
    }
}

fn rect_shape(cam: &PinholeCamera, xs: [f64; 2], ys: [f64; 2], z: f64) -> Shape {
    let a = cam.project(&Vector3::new(xs[0], ys[0], z));
    let b = cam.project(&Vector3::new(xs[1], ys[1], z));
    match (a, b) {
        (Some((ua, va)), Some((ub, vb))) => Shape::Rect {
            u0: ua.min(ub),
            u1: ua.max(ub),
            v0: va.min(vb),
            v1: va.max(vb),
        },
        _ => Shape::Rect {
            u0: 1.0,
            u1: 0.0,
            v0: 1.0,
            v1: 0.0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Overrides;
    use crate::world::World;

    fn scene(noise: f64) -> (WorldConfig, World) {
        let cfg = WorldConfig::default_with(&Overrides {
            noise_std: Some(noise),
            ..Overrides::default()
        })
        .unwrap();
        let w = World::new(&cfg);
        (cfg, w)
    }

    fn pixel(img: &[u8], w: u32, u: f64, v: f64) -> [u8; 3] {
        let i = (v.round() as usize * w as usize + u.round() as usize) * 3;
        [img[i], img[i + 1], img[i + 2]]
    }

    #[test]
    fn obstacles_appear_as_discs_of_their_class_colour_at_the_projected_top() {
        let (cfg, w) = scene(0.0);
        let mut r = Renderer::new(&cfg, 1);
        let truth = w.truth(0, 0);
        let mut img = vec![0u8; r.frame_len()];
        r.render_bytes(&truth, &mut img);
        let cam = camera_of(&cfg);
        for ob in &truth.obstacles[..truth.obstacle_count as usize] {
            let colour = cfg.obstacle_class[ob.class_id as usize].colour_rgb;
            let top = Vector3::new(ob.base_p_m[0], ob.base_p_m[1], ob.height_m);
            let (u, v) = cam.project(&top).unwrap();
            assert_eq!(pixel(&img, 320, u, v), colour);
            // Projected radius at the top face: f r / depth.
            let r_px = cam.fx_px * ob.radius_m / (cfg.camera.z_m - ob.height_m);
            assert_eq!(pixel(&img, 320, u + r_px - 1.5, v), colour);
            assert_ne!(pixel(&img, 320, u + r_px + 1.5, v), colour);
        }
        // Table colour under the camera's principal point (0.5, 0, table).
        let (u, v) = cam.project(&Vector3::new(0.5, 0.1, 0.0)).unwrap();
        assert_eq!(pixel(&img, 320, u, v), cfg.table.colour_rgb);
        // Goal floor and object.
        let g = cfg.goal.position_m;
        let (u, v) = cam.project(&Vector3::new(g[0], g[1], 0.0)).unwrap();
        assert_eq!(pixel(&img, 320, u, v), cfg.goal.colour_rgb);
        let o = cfg.object.position_m;
        let (u, v) = cam.project(&Vector3::new(o[0], o[1], 0.04)).unwrap();
        assert_eq!(pixel(&img, 320, u, v), cfg.object.colour_rgb);
        // Outside the table: background (image corner, beyond y = 0.4 m).
        assert_eq!(pixel(&img, 320, 0.0, 0.0), cfg.camera.background_rgb);
    }

    #[test]
    fn arm_blob_occludes_what_is_below_it() {
        let (cfg, mut w) = scene(0.0);
        let q = w.obstacle_position(0).unwrap();
        w.set_flange(Vector3::new(q[0], q[1], 0.4), 1);
        let mut r = Renderer::new(&cfg, 1);
        let mut img = vec![0u8; r.frame_len()];
        r.render_bytes(&w.truth(0, 0), &mut img);
        let (u, v) = camera_of(&cfg)
            .project(&Vector3::new(q[0], q[1], 0.4))
            .unwrap();
        assert_eq!(pixel(&img, 320, u, v), cfg.arm.colour_rgb);
    }

    #[test]
    fn noise_is_seeded_and_has_the_configured_spread() {
        let (cfg, w) = scene(4.0);
        let truth = w.truth(0, 0);
        let frame = |seed| {
            let mut r = Renderer::new(&cfg, seed);
            let mut img = vec![0u8; r.frame_len()];
            r.render_bytes(&truth, &mut img);
            img
        };
        let (a, b, c) = (frame(5), frame(5), frame(6));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let (cfg0, _) = scene(0.0);
        let mut r0 = Renderer::new(&cfg0, 5);
        let mut clean = vec![0u8; r0.frame_len()];
        r0.render_bytes(&truth, &mut clean);
        // Over mid-grey pixels (no clipping) the deviation has std ~ 4.
        let d: Vec<f64> = a
            .iter()
            .zip(&clean)
            .filter(|(_, c)| (20..235).contains(*c))
            .map(|(x, c)| *x as f64 - *c as f64)
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        assert!(mean.abs() < 0.1, "mean {mean}");
        assert!((std - 4.0).abs() < 0.15, "std {std}");
    }

    /// The painter's order over bounding boxes draws exactly the image of
    /// the per-pixel highest-wins test, scene after scene (obstacles
    /// walking, the arm over an obstacle, over the goal, out of view).
    #[test]
    fn render_matches_the_per_pixel_reference_without_noise() {
        let (cfg, mut w) = scene(0.0);
        let mut r = Renderer::new(&cfg, 3);
        let mut fast = vec![0u8; r.frame_len()];
        let mut slow = vec![1u8; r.frame_len()];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let q = w.obstacle_position(0).unwrap();
        let g = cfg.goal.position_m;
        let flanges = [
            Vector3::new(q[0], q[1], 0.4),
            Vector3::new(g[0], g[1], 0.05),
            Vector3::new(0.5, 0.0, 5.0),
        ];
        let mut frames = 0;
        for step in 0..600 {
            w.set_flange(flanges[step % 3], step as u64 * 5_000_000);
            w.step(0.005);
            if step % 20 != 0 {
                continue;
            }
            let truth = w.truth(step as u64, step as u64);
            r.render_bytes(&truth, &mut fast);
            r.render_per_pixel(&truth, 0.0, &mut rng, &mut slow);
            assert!(fast == slow, "frame of step {step} differs");
            frames += 1;
        }
        assert_eq!(frames, 30);
    }

    /// Each offset's share of the noise table is its probability under a
    /// rounded Gaussian, from scipy (scripts/goldens/camera_noise_goldens.py),
    /// to within one of the 65,536 entries.
    #[test]
    fn noise_table_holds_the_rounded_gaussian_of_scipy() {
        #[derive(serde::Deserialize)]
        struct Case {
            sigma: f64,
            k_min: i32,
            p: Vec<f64>,
        }
        #[derive(serde::Deserialize)]
        struct Golden {
            case: Vec<Case>,
        }
        let g: Golden = toml::from_str(include_str!("../tests/data/camera_noise.toml")).unwrap();
        assert_eq!(g.case.len(), 5);
        for c in &g.case {
            let t = NoiseTable::new(c.sigma);
            let mut counted = 0;
            for (i, p) in c.p.iter().enumerate() {
                let k = c.k_min + i as i32;
                let n = t.count(k as i16);
                let want = p * NOISE_TABLE_LEN as f64;
                assert!(
                    (n as f64 - want).abs() <= 1.0,
                    "sigma {}: offset {k} fills {n} entries, scipy's probability {want}",
                    c.sigma
                );
                counted += n;
            }
            assert_eq!(
                counted, NOISE_TABLE_LEN,
                "sigma {}: offsets outside scipy's range",
                c.sigma
            );
        }
    }
}
