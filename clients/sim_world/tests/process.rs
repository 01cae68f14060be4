//! Starts the real `apprentice-sim-world` binary on its own bus prefix,
//! reads camera frames and ground truth, and stops it with SIGTERM.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use apprentice_daemon::tgp::camera::PinholeCamera;
use iceoryx2::prelude::*;
use nalgebra::Vector3;
use shm_schemas::services;
use shm_schemas::{ENCODING_RGB8, WorldTruth};

/// Kills the child if the test panics before stopping it.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn unique_prefix() -> String {
    format!(
        "apw_test_{}_{}_",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0)
    )
}

/// Class colours of the embedded default scene (red, blue).
const CLASS_RGB: [[u8; 3]; 2] = [[210, 30, 30], [30, 60, 210]];

#[test]
fn process_publishes_camera_frames_and_truth_and_exits_0_on_sigterm() {
    let prefix = unique_prefix();
    let child = Command::new(env!("CARGO_BIN_EXE_apprentice-sim-world"))
        .args([
            "--bus-prefix",
            &prefix,
            "--seed",
            "3",
            "--obstacle",
            "line",
            "--speed",
            "0.1",
            "--noise-std",
            "4",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start apprentice-sim-world");
    let mut guard = Guard(Some(child));

    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("sim-world-test", &config).unwrap();
    let cam_sub = services::camera_top(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let truth_sub = services::world_truth(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();

    let mut truths: Vec<WorldTruth> = Vec::new();
    let mut frames = 0;
    let mut last_seq = 0u64;
    let mut checked_pixels = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while frames < 5 && Instant::now() < deadline {
        while let Some(t) = truth_sub.receive().unwrap() {
            truths.push(*t.payload());
        }
        while let Some(f) = cam_sub.receive().unwrap() {
            let h = *f.user_header();
            assert_eq!((h.width_px, h.height_px), (320, 240));
            assert_eq!(h.stride_bytes, 320 * 3);
            assert_eq!(h.encoding, ENCODING_RGB8);
            assert_eq!(f.payload().len(), (h.height_px * h.stride_bytes) as usize);
            assert!(h.seq > last_seq, "frame seq {} after {last_seq}", h.seq);
            last_seq = h.seq;
            assert!(h.stamp_ns > 0);
            let cam = PinholeCamera::from_header(&h).expect("valid calibration");
            // The frame shows the scene of the truth sample with its stamp.
            if let Some(t) = truths.iter().find(|t| t.stamp_ns == h.stamp_ns) {
                for ob in &t.obstacles[..t.obstacle_count as usize] {
                    let top = Vector3::new(ob.base_p_m[0], ob.base_p_m[1], ob.height_m);
                    let (u, v) = cam.project(&top).unwrap();
                    let (u, v) = (u.round() as usize, v.round() as usize);
                    let want = CLASS_RGB[ob.class_id as usize];
                    // Mean over a 3x3 patch: noise std 4 -> ~1.3 per channel.
                    let mut sum = [0f64; 3];
                    for dv in 0..3 {
                        for du in 0..3 {
                            let i = (v + dv - 1) * h.stride_bytes as usize + (u + du - 1) * 3;
                            for (acc, byte) in sum.iter_mut().zip(&f.payload()[i..i + 3]) {
                                *acc += *byte as f64;
                            }
                        }
                    }
                    for (c, total) in sum.iter().enumerate() {
                        let mean = total / 9.0;
                        assert!(
                            (mean - want[c] as f64).abs() < 8.0,
                            "obstacle class {} at ({u}, {v}): channel {c} is {mean}, want {}",
                            ob.class_id,
                            want[c]
                        );
                    }
                    checked_pixels += 1;
                }
            }
            frames += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(frames >= 5, "only {frames} camera frames in 20 s");
    assert!(
        checked_pixels >= 2,
        "no frame matched a truth sample by stamp"
    );
    let t = truths.last().expect("a WorldTruth sample");
    assert_eq!(t.obstacle_count, 2);
    assert!(t.seq > 0 && t.stamp_ns > 0);
    // No joint state on this bus: no flange, no contact.
    assert!(t.ee_base_p_m[0].is_nan());
    assert_eq!(t.collisions, 0);
    assert!(truths.windows(2).all(|w| w[1].seq > w[0].seq));

    let mut child = guard.0.take().unwrap();
    // SAFETY: sending a signal to our own child process by its pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let mut err = String::new();
    use std::io::Read;
    let _ = child.stderr.take().unwrap().read_to_string(&mut err);
    assert_eq!(status.code(), Some(0), "stderr:\n{err}");
    assert!(
        err.contains("apprentice-sim-world:"),
        "no startup line:\n{err}"
    );
}

#[test]
fn a_bad_scene_file_exits_2_naming_file_and_key() {
    let dir = std::env::temp_dir().join(format!("apw_cfg_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad_world.toml");
    let text = apprentice_sim_world::config::DEFAULT_WORLD_TOML
        .replace("speed_m_s = 0.2", "speed_m_s = 3.0");
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_apprentice-sim-world"))
        .args(["--bus-prefix", &unique_prefix(), "--config"])
        .arg(&path)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bad_world.toml"), "{err}");
    assert!(err.contains("obstacle[0].speed_m_s = 3"), "{err}");
}
