//! The obstacle tracker on synthetic frames rendered here, independently of
//! the tracker: cylinders' top faces drawn as the projected polygon of their
//! edge circle (`PinholeCamera::project`), on a neutral table with
//! vignetting-like shading and seeded Gaussian pixel noise.
//!
//! Accuracy target: the measured base position within 5 mm of the truth at
//! 320x240 (the ground sample distance at the top faces is ~5 mm/px, so this
//! is a one-pixel bound). The coarse pass must find exactly the blobs that
//! labelling every pixel finds. `process` is also proven allocation-free
//! over 1,000 frames and timed (printed only).

use std::time::Instant;

use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};
use apprentice_daemon::tgp::camera::{CameraError, PinholeCamera};
use apprentice_daemon::tgp::tracker::{
    FrameError, ObstacleClassConfig, TrackEstimate, Tracker, TrackerConfig, TrackerOutput,
};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shm_schemas::CameraFrameHeader;

const W: u32 = 320;
const H: u32 = 240;
const TABLE_Z_M: f64 = 0.0;
const DT_NS: u64 = 20_000_000; // 50 Hz
const TABLE_RGB: [f64; 3] = [150.0, 148.0, 142.0];
const RED_RGB: [u8; 3] = [200, 40, 40];
const BLUE_RGB: [u8; 3] = [40, 70, 200];
const TOL_M: f64 = 0.005;

fn camera() -> PinholeCamera {
    PinholeCamera::top_down(W, H, 60f64.to_radians(), 0.5, 0.0, 1.5)
}

fn classes() -> Vec<ObstacleClassConfig> {
    vec![
        ObstacleClassConfig {
            name: "red".into(),
            rgb: RED_RGB,
            chroma_tolerance: 0.15,
            radius_m: 0.04,
            height_m: 0.10,
        },
        ObstacleClassConfig {
            name: "blue".into(),
            rgb: BLUE_RGB,
            chroma_tolerance: 0.12,
            radius_m: 0.03,
            height_m: 0.15,
        },
    ]
}

fn config() -> TrackerConfig {
    let mut c = TrackerConfig::with_classes(classes());
    c.table_z_m = TABLE_Z_M;
    c.min_blob_area_px = 30;
    c.max_blob_area_px = 2_000;
    c.gate_m = 0.05;
    c.birth_frames = 3;
    c.loss_frames = 8;
    c.max_tracks = 16;
    c
}

/// One cylinder of the scene, by class index.
#[derive(Clone, Copy, Debug)]
struct Disc {
    class: usize,
    x_m: f64,
    y_m: f64,
}

impl Disc {
    fn new(class: usize, x_m: f64, y_m: f64) -> Self {
        Self { class, x_m, y_m }
    }

    fn truth(&self) -> Vector3<f64> {
        Vector3::new(self.x_m, self.y_m, TABLE_Z_M)
    }
}

/// Renders a frame into `px` (RGB8, stride = 3 W).
struct Renderer {
    cam: PinholeCamera,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    classes: Vec<ObstacleClassConfig>,
    shade: Vec<f64>,
    clean: Vec<[f64; 3]>,
}

impl Renderer {
    fn new(seed: u64, sigma: f64) -> Self {
        let cam = camera();
        // Illumination falling off by 25 % towards the corners.
        let (cx, cy) = (cam.cx_px, cam.cy_px);
        let mut shade = Vec::with_capacity((W * H) as usize);
        for v in 0..H {
            for u in 0..W {
                let r2 = ((u as f64 - cx).powi(2) + (v as f64 - cy).powi(2)) / (cx * cx + cy * cy);
                shade.push(1.0 - 0.25 * r2);
            }
        }
        Self {
            cam,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: Normal::new(0.0, sigma).unwrap(),
            classes: classes(),
            shade,
            clean: vec![[0.0; 3]; (W * H) as usize],
        }
    }

    fn header(&self, stamp_ns: u64) -> CameraFrameHeader {
        let mut h = CameraFrameHeader::default();
        self.cam.fill_header(&mut h);
        h.stamp_ns = stamp_ns;
        h.seq = stamp_ns / DT_NS;
        h
    }

    fn render(&mut self, discs: &[Disc], px: &mut [u8]) {
        self.clean.fill(TABLE_RGB);
        for d in discs {
            let c = &self.classes[d.class];
            let z = TABLE_Z_M + c.height_m;
            // The top face's edge circle, projected: a polygon.
            let poly: Vec<(f64, f64)> = (0..96)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 96.0;
                    let p = Vector3::new(
                        d.x_m + c.radius_m * a.cos(),
                        d.y_m + c.radius_m * a.sin(),
                        z,
                    );
                    self.cam.project(&p).unwrap()
                })
                .collect();
            let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &(u, v) in &poly {
                u0 = u0.min(u);
                u1 = u1.max(u);
                v0 = v0.min(v);
                v1 = v1.max(v);
            }
            let rgb = [c.rgb[0] as f64, c.rgb[1] as f64, c.rgb[2] as f64];
            let ur = (u0.floor().max(0.0) as u32)..=(u1.ceil().min(W as f64 - 1.0).max(0.0) as u32);
            for v in (v0.floor().max(0.0) as u32)..=(v1.ceil().min(H as f64 - 1.0).max(0.0) as u32)
            {
                for u in ur.clone() {
                    if inside(&poly, u as f64, v as f64) {
                        self.clean[(v * W + u) as usize] = rgb;
                    }
                }
            }
        }
        for (i, c) in self.clean.iter().enumerate() {
            let s = self.shade[i];
            for k in 0..3 {
                let val = c[k] * s + self.noise.sample(&mut self.rng);
                px[i * 3 + k] = val.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Even-odd point-in-polygon test.
fn inside(poly: &[(f64, f64)], x: f64, y: f64) -> bool {
    let mut c = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (xi, yi) = poly[i];
        let (xj, yj) = poly[j];
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            c = !c;
        }
        j = i;
    }
    c
}

fn planar_error(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// The confirmed track of `class` nearest to `p`.
fn nearest<'a>(
    out: &'a TrackerOutput,
    class: usize,
    p: &Vector3<f64>,
) -> Option<&'a TrackEstimate> {
    out.tracks()
        .iter()
        .filter(|t| t.class_id as usize == class)
        .min_by(|a, b| planar_error(&a.base_p_m, p).total_cmp(&planar_error(&b.base_p_m, p)))
}

fn pixels() -> Vec<u8> {
    vec![0; (W * H * 3) as usize]
}

#[test]
fn static_discs_of_two_classes_are_located_within_5_mm_across_the_image() {
    // Positions spread over the image (the view at the top faces spans about
    // x 0.0..1.0, y -0.78..0.78), both classes at once.
    let layouts = [
        vec![
            Disc::new(0, 0.5, 0.0),
            Disc::new(1, 0.2, 0.5),
            Disc::new(0, 0.85, -0.6),
        ],
        vec![
            Disc::new(1, 0.5, 0.0),
            Disc::new(0, 0.15, -0.55),
            Disc::new(1, 0.85, 0.62),
            Disc::new(0, 0.73, 0.31),
        ],
        vec![Disc::new(0, 0.33, 0.21), Disc::new(1, 0.61, -0.37)],
    ];
    let mut r = Renderer::new(1, 10.0);
    let mut px = pixels();
    let mut worst: f64 = 0.0;
    let mut sum = 0.0;
    let mut n = 0;
    for (k, discs) in layouts.iter().enumerate() {
        let mut tracker = Tracker::new(config()).unwrap();
        let mut out = TrackerOutput::default();
        for f in 0..10u64 {
            r.render(discs, &mut px);
            tracker
                .process(&r.header((f + 1) * DT_NS), &px, &mut out)
                .unwrap();
            if f < 2 {
                assert!(out.tracks().is_empty(), "birth needs 3 frames");
                continue;
            }
            assert_eq!(out.tracks().len(), discs.len(), "layout {k} frame {f}");
            for d in discs {
                let t = nearest(&out, d.class, &d.truth()).unwrap();
                let m = t.measured_base_p_m.expect("seen this frame");
                let e = planar_error(&m, &d.truth());
                assert!(e < TOL_M, "layout {k} frame {f} {d:?}: error {e} m");
                assert!((m.z - TABLE_Z_M).abs() < 1e-12);
                worst = worst.max(e);
                sum += e;
                n += 1;
            }
        }
    }
    println!(
        "static, sigma 10: mean error {:.2} mm, worst {:.2} mm over {n} measurements",
        sum / n as f64 * 1e3,
        worst * 1e3
    );
}

#[test]
fn moving_discs_keep_their_ids_within_5_mm_and_get_their_velocity() {
    let v_red = (0.20, -0.30);
    let v_blue = (-0.25, 0.10);
    let scene = |f: u64| {
        let t = f as f64 * DT_NS as f64 * 1e-9;
        vec![
            Disc::new(0, 0.35 + v_red.0 * t, 0.3 + v_red.1 * t),
            Disc::new(1, 0.75 + v_blue.0 * t, -0.2 + v_blue.1 * t),
        ]
    };
    let mut r = Renderer::new(2, 8.0);
    let mut px = pixels();
    let mut tracker = Tracker::new(config()).unwrap();
    let mut out = TrackerOutput::default();
    let mut ids: [Option<u32>; 2] = [None; 2];
    let mut worst: f64 = 0.0;
    let mut worst_v: f64 = 0.0;
    for f in 0..50u64 {
        let discs = scene(f);
        r.render(&discs, &mut px);
        tracker
            .process(&r.header(f * DT_NS + 1), &px, &mut out)
            .unwrap();
        if f < 2 {
            continue;
        }
        assert_eq!(out.tracks().len(), 2, "frame {f}");
        for (k, d) in discs.iter().enumerate() {
            let t = nearest(&out, d.class, &d.truth()).unwrap();
            assert_eq!(*ids[k].get_or_insert(t.id), t.id, "frame {f}: id changed");
            let e = planar_error(&t.measured_base_p_m.unwrap(), &d.truth());
            assert!(e < TOL_M, "frame {f} {d:?}: error {e} m");
            worst = worst.max(e);
            if f >= 15 {
                let v = if k == 0 { v_red } else { v_blue };
                let ev = ((t.base_v_m_s.x - v.0).powi(2) + (t.base_v_m_s.y - v.1).powi(2)).sqrt();
                assert!(ev < 0.06, "frame {f}: velocity {} vs {v:?}", t.base_v_m_s);
                worst_v = worst_v.max(ev);
            }
        }
    }
    assert_ne!(ids[0], ids[1]);
    println!(
        "moving, sigma 8: worst position error {:.2} mm, worst velocity error {:.3} m/s",
        worst * 1e3,
        worst_v
    );
}

#[test]
fn an_occluded_disc_keeps_its_id_and_is_reassociated() {
    let v = (0.0, -0.25);
    let pos = |f: u64| {
        let t = f as f64 * DT_NS as f64 * 1e-9;
        Disc::new(0, 0.5 + v.0 * t, 0.3 + v.1 * t)
    };
    let occluded = 12..17u64; // 5 frames, loss_frames = 8
    let mut r = Renderer::new(3, 10.0);
    let mut px = pixels();
    let mut tracker = Tracker::new(config()).unwrap();
    let mut out = TrackerOutput::default();
    let mut id = None;
    for f in 0..30u64 {
        let d = pos(f);
        let discs = if occluded.contains(&f) {
            vec![]
        } else {
            vec![d]
        };
        r.render(&discs, &mut px);
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
        if f < 2 {
            continue;
        }
        assert_eq!(out.tracks().len(), 1, "frame {f}");
        let t = out.tracks()[0];
        assert_eq!(*id.get_or_insert(t.id), t.id, "frame {f}");
        if occluded.contains(&f) {
            assert_eq!(t.measured_base_p_m, None);
            assert_eq!(t.frames_since_seen as u64, f - occluded.start + 1);
            // Coasting on the velocity estimate.
            assert!(planar_error(&t.base_p_m, &d.truth()) < 0.02, "frame {f}");
        } else {
            assert_eq!(t.frames_since_seen, 0);
            let e = planar_error(&t.measured_base_p_m.unwrap(), &d.truth());
            assert!(e < TOL_M, "frame {f}: {e}");
        }
    }
}

#[test]
fn a_disc_that_turns_while_hidden_is_reassociated_not_born_again() {
    // Hidden for 6 frames (120 ms), it reverses at 0.5 m/s: it comes back
    // 0.12 m from the track's coasting prediction, beyond the 5 cm gate.
    // The missed frames widen the gate (max_speed x time unseen), so the
    // track takes it again: one track, one id, measured at once.
    let hidden = 12..18u64;
    let y_at = |f: u64| {
        let t_s = |k: u64| k as f64 * DT_NS as f64 * 1e-9;
        if f < hidden.start {
            0.3 - 0.5 * t_s(f)
        } else {
            0.3 - 0.5 * t_s(hidden.start) + 0.5 * t_s(f - hidden.start)
        }
    };
    let mut r = Renderer::new(4, 10.0);
    let mut px = pixels();
    let mut tracker = Tracker::new(config()).unwrap();
    let mut out = TrackerOutput::default();
    let mut id = None;
    for f in 0..26u64 {
        let d = Disc::new(0, 0.5, y_at(f));
        let discs = if hidden.contains(&f) { vec![] } else { vec![d] };
        r.render(&discs, &mut px);
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
        if f < 2 {
            continue;
        }
        assert_eq!(out.tracks().len(), 1, "frame {f}: {:?}", out.tracks());
        let t = out.tracks()[0];
        assert_eq!(*id.get_or_insert(t.id), t.id, "frame {f}");
        if f == hidden.end {
            let predicted_off = planar_error(&t.base_p_m, &d.truth());
            let e = planar_error(&t.measured_base_p_m.unwrap(), &d.truth());
            assert!(
                e < TOL_M,
                "frame {f}: {e} (prediction was {predicted_off} m off)"
            );
        }
    }
}

#[test]
fn a_new_disc_is_confirmed_after_birth_frames() {
    let mut cfg = config();
    cfg.birth_frames = 4;
    let mut tracker = Tracker::new(cfg).unwrap();
    let mut r = Renderer::new(4, 10.0);
    let mut px = pixels();
    let mut out = TrackerOutput::default();
    let a = Disc::new(0, 0.5, 0.2);
    let b = Disc::new(1, 0.3, -0.4);
    // `a` from the start; `b` appears at frame 10.
    for f in 0..20u64 {
        let discs = if f < 10 { vec![a] } else { vec![a, b] };
        r.render(&discs, &mut px);
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
        let expected = match f {
            0..=2 => 0,
            3..=12 => 1,
            _ => 2,
        };
        assert_eq!(out.tracks().len(), expected, "frame {f}");
        if f == 13 {
            let t = nearest(&out, 1, &b.truth()).unwrap();
            assert!(planar_error(&t.measured_base_p_m.unwrap(), &b.truth()) < TOL_M);
        }
    }
}

#[test]
fn a_disc_faster_than_the_gate_per_frame_is_confirmed_within_max_speed() {
    // 3 m/s at 50 Hz: 60 mm per frame against a 50 mm gate. Before it has
    // a velocity, a track gates at gate + max_speed x dt; without that
    // allowance (max speed 0) each frame starts a new tentative track and
    // the disc is never confirmed.
    let speed_m_s = 3.0;
    let run = |max_speed_m_s: f64| {
        let mut cfg = config();
        cfg.max_speed_m_s = max_speed_m_s;
        let mut tracker = Tracker::new(cfg).unwrap();
        let mut r = Renderer::new(5, 8.0);
        let mut px = pixels();
        let mut out = TrackerOutput::default();
        let mut counts = Vec::new();
        let mut last = None;
        for f in 0..8u64 {
            let t = f as f64 * DT_NS as f64 * 1e-9;
            let d = Disc::new(0, 0.1 + speed_m_s * t, 0.05);
            r.render(&[d], &mut px);
            tracker
                .process(&r.header(f * DT_NS + 1), &px, &mut out)
                .unwrap();
            counts.push(out.tracks().len());
            last = out.tracks().first().copied().map(|e| (e, d));
        }
        (counts, last)
    };
    let (counts, last) = run(3.5);
    assert_eq!(counts, [0, 0, 1, 1, 1, 1, 1, 1]);
    let (e, d) = last.unwrap();
    assert!(planar_error(&e.measured_base_p_m.unwrap(), &d.truth()) < TOL_M);
    assert!((e.base_v_m_s.x - speed_m_s).abs() < 0.1, "{}", e.base_v_m_s);
    let (counts, _) = run(0.0);
    assert_eq!(counts, [0; 8]);
}

#[test]
fn a_disc_leaving_the_image_is_dropped_after_loss_frames() {
    let cfg = config();
    let loss = cfg.loss_frames as u64;
    let mut tracker = Tracker::new(cfg).unwrap();
    let mut r = Renderer::new(5, 10.0);
    let mut px = pixels();
    let mut out = TrackerOutput::default();
    // Towards image right (base -y) at 1 m/s from y = -0.5: the top face's
    // edge of view is at y = -1.4 tan(30 deg) = -0.81.
    let pos = |f: u64| Disc::new(0, 0.5, -0.5 - 1.0 * f as f64 * DT_NS as f64 * 1e-9);
    let mut id = None;
    let mut last_seen = None;
    let mut dropped_at = None;
    for f in 0..60u64 {
        r.render(&[pos(f)], &mut px);
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
        match out.tracks() {
            [] if f >= 2 => {
                dropped_at.get_or_insert(f);
            }
            [] => {}
            [t] => {
                assert!(dropped_at.is_none(), "frame {f}: a dropped track came back");
                assert_eq!(*id.get_or_insert(t.id), t.id);
                if t.frames_since_seen == 0 {
                    last_seen = Some(f);
                } else {
                    assert_eq!(t.frames_since_seen as u64, f - last_seen.unwrap());
                }
            }
            more => panic!("frame {f}: {more:?}"),
        }
    }
    let last_seen = last_seen.unwrap();
    assert!(last_seen > 5, "{last_seen}");
    assert_eq!(dropped_at, Some(last_seen + loss + 1));
    // The disc was really out of (or at the border of) the image by then.
    assert!(pos(last_seen + 1).y_m < -0.75);
}

#[test]
fn two_discs_of_one_class_far_apart_get_two_tracks() {
    let discs = [Disc::new(0, 0.3, 0.4), Disc::new(0, 0.7, -0.3)];
    let mut tracker = Tracker::new(config()).unwrap();
    let mut r = Renderer::new(6, 10.0);
    let mut px = pixels();
    let mut out = TrackerOutput::default();
    for f in 0..6u64 {
        r.render(&discs, &mut px);
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
    }
    assert_eq!(out.tracks().len(), 2);
    let a = nearest(&out, 0, &discs[0].truth()).unwrap();
    let b = nearest(&out, 0, &discs[1].truth()).unwrap();
    assert_ne!(a.id, b.id);
    assert!(planar_error(&a.base_p_m, &discs[0].truth()) < TOL_M);
    assert!(planar_error(&b.base_p_m, &discs[1].truth()) < TOL_M);
}

#[test]
fn a_corrupt_header_or_short_slice_is_refused_without_disturbing_tracks() {
    let mut tracker = Tracker::new(config()).unwrap();
    let mut r = Renderer::new(7, 10.0);
    let mut px = pixels();
    let mut out = TrackerOutput::default();
    let d = Disc::new(0, 0.5, 0.1);
    r.render(&[d], &mut px);
    for f in 0..3u64 {
        tracker
            .process(&r.header((f + 1) * DT_NS), &px, &mut out)
            .unwrap();
    }
    let id = out.tracks()[0].id;
    let good = r.header(10 * DT_NS);
    let refusals: Vec<(CameraFrameHeader, usize, FrameError)> = vec![
        (
            good,
            px.len() - 3,
            FrameError::ShortSlice {
                needed: px.len() as u64,
                got: px.len() as u64 - 3,
            },
        ),
        (
            CameraFrameHeader {
                stride_bytes: W * 3 + 16,
                ..good
            },
            px.len(),
            FrameError::ShortSlice {
                needed: (H as u64 - 1) * (W as u64 * 3 + 16) + W as u64 * 3,
                got: px.len() as u64,
            },
        ),
        (
            CameraFrameHeader {
                stride_bytes: W * 3 - 1,
                ..good
            },
            px.len(),
            FrameError::Camera(CameraError::BadEncoding),
        ),
        (
            CameraFrameHeader {
                encoding: 7,
                ..good
            },
            px.len(),
            FrameError::Camera(CameraError::BadEncoding),
        ),
        (
            CameraFrameHeader {
                width_px: 0,
                ..good
            },
            px.len(),
            FrameError::Camera(CameraError::BadSize),
        ),
        (
            CameraFrameHeader {
                fx_px: f64::NAN,
                ..good
            },
            px.len(),
            FrameError::Camera(CameraError::BadCalibration),
        ),
        (
            CameraFrameHeader {
                base_quat_camera_xyzw: [0.0; 4],
                ..good
            },
            px.len(),
            FrameError::Camera(CameraError::BadCalibration),
        ),
        (
            CameraFrameHeader {
                width_px: 1000,
                stride_bytes: 3000,
                ..good
            },
            px.len(),
            FrameError::TooLarge {
                width_px: 1000,
                height_px: H,
            },
        ),
        (
            r.header(3 * DT_NS),
            px.len(),
            FrameError::StaleStamp {
                stamp_ns: 3 * DT_NS,
                last_ns: 3 * DT_NS,
            },
        ),
    ];
    for (h, len, err) in refusals {
        assert_eq!(tracker.process(&h, &px[..len], &mut out), Err(err));
        // The output of the last accepted frame is untouched.
        assert_eq!(out.tracks()[0].id, id);
    }
    tracker.process(&good, &px, &mut out).unwrap();
    assert_eq!(out.tracks().len(), 1);
    assert_eq!(out.tracks()[0].id, id);
    assert_eq!(out.tracks()[0].frames_since_seen, 0);
}

#[test]
fn process_allocates_nothing_over_1000_frames_and_is_timed() {
    let mut tracker = Tracker::new(config()).unwrap();
    let mut r = Renderer::new(8, 10.0);
    let mut px = pixels();
    let mut out = TrackerOutput::default();
    // A small set of pre-rendered frames of a moving scene with a disc that
    // comes and goes, so births, losses, occlusion and coasting all happen.
    let frames: Vec<Vec<u8>> = (0..25u64)
        .map(|f| {
            let t = f as f64 * 0.02;
            let mut discs = vec![
                Disc::new(0, 0.3 + 0.2 * t, 0.2 - 0.3 * t),
                Disc::new(1, 0.7, -0.4 + 0.4 * t),
            ];
            if f % 25 < 12 {
                discs.push(Disc::new(0, 0.8, 0.5));
            }
            r.render(&discs, &mut px);
            px.clone()
        })
        .collect();
    let before = thread_heap_allocations();
    let mut times_ns = vec![0u64; 1000];
    for (f, slot) in times_ns.iter_mut().enumerate() {
        // Ping-pong through the frames so consecutive positions stay close.
        let k = f % 48;
        let k = if k < 25 { k } else { 48 - k };
        let h = r.header((f as u64 + 1) * DT_NS);
        let img = &frames[k];
        let t0 = Instant::now();
        count_allocations_in(|| tracker.process(&h, img, &mut out)).unwrap();
        *slot = t0.elapsed().as_nanos() as u64;
    }
    let allocations = thread_heap_allocations() - before;
    assert_eq!(allocations, 0, "process allocated {allocations} times");
    assert!(!out.tracks().is_empty());
    times_ns.sort_unstable();
    println!(
        "process 320x240, 2 classes: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (coarse grid {}x{} px, {} px labelled at full resolution, {} profile)",
        times_ns[500] as f64 * 1e-6,
        times_ns[990] as f64 * 1e-6,
        times_ns[999] as f64 * 1e-6,
        tracker.config().coarse_step_u_px,
        tracker.config().coarse_step_v_px,
        out.stats.region_px,
        if cfg!(debug_assertions) {
            "dev"
        } else {
            "release"
        }
    );
}

#[test]
fn the_coarse_pass_finds_exactly_the_blobs_of_labelling_every_pixel() {
    const GRIDS: [(u32, u32); 6] = [(2, 2), (2, 3), (3, 3), (3, 4), (4, 3), (4, 4)];
    // Layouts over the whole image, discs cut by every border, two discs
    // side by side, and no disc; grids up to the largest that
    // min_blob_area_px = 30 allows (4 x 4: pi / 4 * 32 = 25.1 px).
    let layouts = [
        vec![
            Disc::new(0, 0.5, 0.0),
            Disc::new(1, 0.2, 0.5),
            Disc::new(0, 0.85, -0.6),
            Disc::new(1, 0.73, 0.31),
        ],
        // The view of the top faces ends near x = -0.1 and 1.1, y = +-0.8.
        vec![
            Disc::new(0, -0.1, 0.1),
            Disc::new(1, 1.08, -0.2),
            Disc::new(0, 0.4, 0.8),
            Disc::new(1, 0.6, -0.77),
        ],
        vec![Disc::new(0, 0.45, 0.1), Disc::new(1, 0.45, 0.165)],
        vec![],
    ];
    let mut r = Renderer::new(10, 10.0);
    let mut px = pixels();
    let h = r.header(DT_NS);
    let mut exhaustive_cfg = config();
    exhaustive_cfg.coarse_step_u_px = 1;
    exhaustive_cfg.coarse_step_v_px = 1;
    let mut exhaustive = Tracker::new(exhaustive_cfg).unwrap();
    let mut all = TrackerOutput::default();
    let mut out = TrackerOutput::default();
    let mut compared = 0;
    for (k, discs) in layouts.iter().enumerate() {
        for frame in 0..3 {
            r.render(discs, &mut px);
            exhaustive.reset();
            exhaustive.process(&h, &px, &mut all).unwrap();
            assert!(all.stats.full_frame);
            assert_eq!(all.stats.region_px, W * H);
            for (step_u, step_v) in GRIDS {
                let mut cfg = config();
                cfg.coarse_step_u_px = step_u;
                cfg.coarse_step_v_px = step_v;
                let mut coarse = Tracker::new(cfg).unwrap();
                coarse.process(&h, &px, &mut out).unwrap();
                let at = format!("layout {k} frame {frame} grid {step_u}x{step_v}");
                assert_eq!(out.detections(), all.detections(), "{at}");
                assert!(!out.stats.full_frame, "{at}");
                assert!(out.stats.region_px < W * H / 8, "{at}: {:?}", out.stats);
                assert_eq!(out.detections().len(), discs.len(), "{at}");
                let cut = out.detections().iter().filter(|d| d.truncated).count();
                assert_eq!(cut, if k == 1 { 4 } else { 0 }, "{at}");
                compared += out.detections().len();
            }
        }
    }
    assert_eq!(compared, 3 * GRIDS.len() * (4 + 4 + 2));
}

#[test]
fn a_padded_stride_gives_the_same_detections() {
    let mut r = Renderer::new(9, 10.0);
    let mut px = pixels();
    let discs = [Disc::new(0, 0.4, 0.2), Disc::new(1, 0.6, -0.3)];
    r.render(&discs, &mut px);
    let pad = 16usize;
    let row = W as usize * 3;
    // Padding bytes set to the reference red: they must be ignored.
    let mut padded = vec![0u8; (row + pad) * H as usize];
    for (v, chunk) in padded.chunks_exact_mut(row + pad).enumerate() {
        chunk[..row].copy_from_slice(&px[v * row..(v + 1) * row]);
        for p in chunk[row..].chunks_exact_mut(4) {
            p[..3].copy_from_slice(&RED_RGB);
        }
    }
    let (mut a, mut b) = (TrackerOutput::default(), TrackerOutput::default());
    let h = r.header(DT_NS);
    Tracker::new(config())
        .unwrap()
        .process(&h, &px, &mut a)
        .unwrap();
    let hp = CameraFrameHeader {
        stride_bytes: (row + pad) as u32,
        ..h
    };
    Tracker::new(config())
        .unwrap()
        .process(&hp, &padded, &mut b)
        .unwrap();
    assert_eq!(a.detections().len(), 2);
    assert_eq!(a.detections(), b.detections());
}
