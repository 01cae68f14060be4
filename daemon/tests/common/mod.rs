//! Shared by the task-pipeline tests: a synthetic top-down camera scene.

use apprentice_daemon::tgp::camera::PinholeCamera;
use nalgebra::Vector3;
use shm_schemas::CameraFrameHeader;

/// A synthetic top-down camera like sim_world's (320x240, 36 deg, 1.5 m
/// above (0.5, 0)); each obstacle's top face is drawn as a disc (the exact
/// projection of the circle for a camera looking straight down).
pub struct Scene {
    pub cam: PinholeCamera,
    pub image: Vec<u8>,
    seq: u64,
}

impl Scene {
    pub fn new() -> Self {
        Self {
            cam: PinholeCamera::top_down(320, 240, 36f64.to_radians(), 0.5, 0.0, 1.5),
            image: vec![0; 320 * 240 * 3],
            seq: 0,
        }
    }

    /// Renders obstacles `(x, y, radius, height, rgb)`; returns the header.
    pub fn render(
        &mut self,
        stamp_ns: u64,
        obstacles: &[(f64, f64, f64, f64, [u8; 3])],
    ) -> CameraFrameHeader {
        for px in self.image.chunks_exact_mut(3) {
            px.copy_from_slice(&[150, 120, 90]);
        }
        let cz = self.cam.base_t_camera.translation.z;
        for &(x, y, r, h, rgb) in obstacles {
            let Some((cu, cv)) = self.cam.project(&Vector3::new(x, y, h)) else {
                continue;
            };
            let r_px = r * self.cam.fx_px / (cz - h);
            let (u0, u1) = ((cu - r_px).floor().max(0.0), (cu + r_px).ceil().min(319.0));
            let (v0, v1) = ((cv - r_px).floor().max(0.0), (cv + r_px).ceil().min(239.0));
            for v in v0 as usize..=v1 as usize {
                for u in u0 as usize..=u1 as usize {
                    let (du, dv) = (u as f64 - cu, v as f64 - cv);
                    if du * du + dv * dv <= r_px * r_px {
                        let i = (v * 320 + u) * 3;
                        self.image[i..i + 3].copy_from_slice(&rgb);
                    }
                }
            }
        }
        self.seq += 1;
        let mut h = CameraFrameHeader {
            stamp_ns,
            seq: self.seq,
            ..CameraFrameHeader::default()
        };
        self.cam.fill_header(&mut h);
        h
    }
}
