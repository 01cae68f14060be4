//! Pinhole camera model shared by the synthetic camera (rendering) and the
//! tracker (pixel -> table coordinates).
//!
//! Frames: `camera` is the OpenCV optical frame (z along the optical axis, x
//! right, y down); pixel (u, v) = (column, row) with the top-left pixel's
//! centre at (0, 0).
//!
//! Pure: no IPC, no OS.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use shm_schemas::{CameraFrameHeader, ENCODING_RGB8};

/// Intrinsics and extrinsics of a pinhole camera without distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Focal length along x, px.
    pub fx_px: f64,
    /// Focal length along y, px.
    pub fy_px: f64,
    /// Principal point x, px.
    pub cx_px: f64,
    /// Principal point y, px.
    pub cy_px: f64,
    /// Camera pose in the robot base frame.
    pub base_t_camera: Isometry3<f64>,
}

/// Why a camera header was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraError {
    /// Zero or oversized image.
    BadSize,
    /// Not RGB8, or a stride shorter than a row.
    BadEncoding,
    /// A non-finite or non-positive intrinsic, or a bad pose.
    BadCalibration,
}

impl PinholeCamera {
    /// A camera looking straight down at `(x_m, y_m)` from `height_m` above
    /// the base frame's z = 0 plane, with a horizontal field of view of
    /// `hfov_rad`. Image right is base -y, image down is base -x (a robot
    /// at the top of the image, looking at the table in front of it).
    pub fn top_down(
        width_px: u32,
        height_px: u32,
        hfov_rad: f64,
        x_m: f64,
        y_m: f64,
        height_m: f64,
    ) -> Self {
        let fx = (width_px as f64 * 0.5) / (hfov_rad * 0.5).tan();
        // Optical z = base -z (down); optical x = base -y; optical y = base -x.
        let r = nalgebra::Matrix3::new(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let rot = UnitQuaternion::from_matrix(&r);
        Self {
            width_px,
            height_px,
            fx_px: fx,
            fy_px: fx,
            cx_px: (width_px as f64 - 1.0) * 0.5,
            cy_px: (height_px as f64 - 1.0) * 0.5,
            base_t_camera: Isometry3::from_parts(Translation3::new(x_m, y_m, height_m), rot),
        }
    }

    /// The calibration carried in a frame header, checked.
    pub fn from_header(h: &CameraFrameHeader) -> Result<Self, CameraError> {
        if h.width_px == 0 || h.height_px == 0 || h.width_px > 8192 || h.height_px > 8192 {
            return Err(CameraError::BadSize);
        }
        if h.encoding != ENCODING_RGB8 || (h.stride_bytes as u64) < h.width_px as u64 * 3 {
            return Err(CameraError::BadEncoding);
        }
        let intr = [h.fx_px, h.fy_px, h.cx_px, h.cy_px];
        if intr.iter().any(|v| !v.is_finite()) || h.fx_px <= 0.0 || h.fy_px <= 0.0 {
            return Err(CameraError::BadCalibration);
        }
        let pose = crate::robot::pose_from_arrays(&h.base_p_camera_m, &h.base_quat_camera_xyzw)
            .ok_or(CameraError::BadCalibration)?;
        Ok(Self {
            width_px: h.width_px,
            height_px: h.height_px,
            fx_px: h.fx_px,
            fy_px: h.fy_px,
            cx_px: h.cx_px,
            cy_px: h.cy_px,
            base_t_camera: pose,
        })
    }

    /// Writes the calibration into a frame header (size, encoding, stride too).
    pub fn fill_header(&self, h: &mut CameraFrameHeader) {
        let (p, q) = crate::robot::pose_to_arrays(&self.base_t_camera);
        h.width_px = self.width_px;
        h.height_px = self.height_px;
        h.stride_bytes = self.width_px * 3;
        h.encoding = ENCODING_RGB8;
        h.fx_px = self.fx_px;
        h.fy_px = self.fy_px;
        h.cx_px = self.cx_px;
        h.cy_px = self.cy_px;
        h.base_p_camera_m = p;
        h.base_quat_camera_xyzw = q;
    }

    /// Pixel of a point in the base frame; `None` behind the camera.
    ///
    /// # Real-time
    /// No allocation.
    pub fn project(&self, base_p_m: &Vector3<f64>) -> Option<(f64, f64)> {
        let c = self
            .base_t_camera
            .inverse_transform_point(&Point3::from(*base_p_m));
        if c.z <= 1e-9 {
            return None;
        }
        Some((
            self.fx_px * c.x / c.z + self.cx_px,
            self.fy_px * c.y / c.z + self.cy_px,
        ))
    }

    /// Where the viewing ray through pixel (u, v) meets the horizontal plane
    /// z = `plane_z_m` of the base frame; `None` if it never does in front of
    /// the camera.
    ///
    /// # Real-time
    /// No allocation.
    pub fn pixel_to_plane(&self, u: f64, v: f64, plane_z_m: f64) -> Option<Vector3<f64>> {
        let dir_c = Vector3::new(
            (u - self.cx_px) / self.fx_px,
            (v - self.cy_px) / self.fy_px,
            1.0,
        );
        let dir_b = self.base_t_camera.rotation * dir_c;
        let origin = self.base_t_camera.translation.vector;
        if dir_b.z.abs() < 1e-12 {
            return None;
        }
        let t = (plane_z_m - origin.z) / dir_b.z;
        (t > 0.0).then(|| origin + dir_b * t)
    }

    /// Size of one pixel on the plane z = `plane_z_m` at the image centre, m.
    pub fn ground_sample_distance_m(&self, plane_z_m: f64) -> f64 {
        let depth = (self.base_t_camera.translation.vector.z - plane_z_m).abs();
        depth / self.fx_px
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_down_axes_and_round_trip() {
        let cam = PinholeCamera::top_down(320, 240, 60f64.to_radians(), 0.5, 0.0, 1.5);
        // The point under the camera is at the principal point.
        let (u, v) = cam.project(&Vector3::new(0.5, 0.0, 0.0)).unwrap();
        assert!((u - 159.5).abs() < 1e-9 && (v - 119.5).abs() < 1e-9);
        // Image right = base -y, image down = base -x.
        let (u, v) = cam.project(&Vector3::new(0.5, -0.1, 0.0)).unwrap();
        assert!(u > 159.5 && (v - 119.5).abs() < 1e-9);
        let (u, v) = cam.project(&Vector3::new(0.4, 0.0, 0.0)).unwrap();
        assert!((u - 159.5).abs() < 1e-9 && v > 119.5);
        // Pixel -> plane inverts projection exactly.
        for p in [
            Vector3::new(0.3, 0.2, 0.0),
            Vector3::new(0.7, -0.25, 0.0),
            Vector3::new(0.55, 0.1, 0.12),
        ] {
            let (u, v) = cam.project(&p).unwrap();
            let back = cam.pixel_to_plane(u, v, p.z).unwrap();
            assert!((back - p).norm() < 1e-12, "{back} vs {p}");
        }
        // 60 deg over 320 px at 1.5 m: 1.5 * 2 tan(30 deg) / 320 = 5.4 mm/px.
        let gsd = cam.ground_sample_distance_m(0.0);
        assert!((gsd - 1.5 * 2.0 * 30f64.to_radians().tan() / 320.0).abs() < 1e-12);
    }

    #[test]
    fn header_round_trip_and_refusals() {
        let cam = PinholeCamera::top_down(320, 240, 1.0, 0.5, 0.0, 1.5);
        let mut h = CameraFrameHeader::default();
        cam.fill_header(&mut h);
        let back = PinholeCamera::from_header(&h).unwrap();
        assert_eq!(back.width_px, 320);
        assert!(
            (back.base_t_camera.translation.vector - cam.base_t_camera.translation.vector).norm()
                < 1e-15
        );
        assert!(
            back.base_t_camera
                .rotation
                .angle_to(&cam.base_t_camera.rotation)
                < 1e-12
        );
        let mut bad = h;
        bad.fx_px = f64::NAN;
        assert_eq!(
            PinholeCamera::from_header(&bad),
            Err(CameraError::BadCalibration)
        );
        let mut bad = h;
        bad.stride_bytes = 10;
        assert_eq!(
            PinholeCamera::from_header(&bad),
            Err(CameraError::BadEncoding)
        );
        let mut bad = h;
        bad.width_px = 0;
        assert_eq!(PinholeCamera::from_header(&bad), Err(CameraError::BadSize));
        let mut bad = h;
        bad.base_quat_camera_xyzw = [0.0; 4];
        assert_eq!(
            PinholeCamera::from_header(&bad),
            Err(CameraError::BadCalibration)
        );
    }
}
