//! The sensor rig of the synthetic ego: six cameras laid out like nuScenes (yaws ≈ 0/∓55/±110/180°,
//! nuScenes mounting positions and focal lengths, intrinsics scaled to the image size) and a
//! 32-beam LIDAR_TOP mounted at −90° yaw, as in the real rig.

use glam::{DMat3, DQuat, DVec3};

/// One camera of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    /// Channel name.
    pub channel: &'static str,
    /// Optical-axis yaw in the ego frame (deg, left positive).
    pub yaw_deg: f64,
    /// Translation in the ego frame (m).
    pub translation: [f64; 3],
    /// Focal length (px) at the nuScenes resolution of 1600 × 900.
    pub focal_full: f64,
    /// Capture time relative to the LIDAR_TOP keyframe (µs): cameras fire as the lidar sweeps past.
    pub offset_us: i64,
}

/// The six cameras in `classes::CAMERAS` order.
pub const CAMERAS: [CameraMount; 6] = [
    CameraMount {
        channel: "CAM_FRONT",
        yaw_deg: 0.0,
        translation: [1.70, 0.016, 1.51],
        focal_full: 1266.4,
        offset_us: 12_500,
    },
    CameraMount {
        channel: "CAM_FRONT_RIGHT",
        yaw_deg: -55.0,
        translation: [1.55, -0.493, 1.50],
        focal_full: 1260.8,
        offset_us: 20_800,
    },
    CameraMount {
        channel: "CAM_FRONT_LEFT",
        yaw_deg: 55.0,
        translation: [1.52, 0.495, 1.51],
        focal_full: 1272.6,
        offset_us: 4_100,
    },
    CameraMount {
        channel: "CAM_BACK",
        yaw_deg: 180.0,
        translation: [0.028, 0.003, 1.58],
        focal_full: 809.2,
        offset_us: 45_700,
    },
    CameraMount {
        channel: "CAM_BACK_LEFT",
        yaw_deg: 110.0,
        translation: [1.04, 0.485, 1.59],
        focal_full: 1256.7,
        offset_us: -8_300,
    },
    CameraMount {
        channel: "CAM_BACK_RIGHT",
        yaw_deg: -110.0,
        translation: [1.01, -0.481, 1.56],
        focal_full: 1259.5,
        offset_us: 37_300,
    },
];

/// LIDAR_TOP translation in the ego frame (m).
pub const LIDAR_TRANSLATION: [f64; 3] = [0.943, 0.0, 1.84];
/// LIDAR_TOP yaw in the ego frame (deg).
pub const LIDAR_YAW_DEG: f64 = -90.0;

/// Pinhole intrinsics of an undistorted camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl Intrinsics {
    /// The nuScenes intrinsics (focal `focal_full`, principal point at the centre of 1600 × 900)
    /// scaled to `width × height`.
    pub fn scaled(focal_full: f64, width: u32, height: u32) -> Self {
        let (sx, sy) = (f64::from(width) / 1600.0, f64::from(height) / 900.0);
        Self {
            fx: focal_full * sx,
            fy: focal_full * sy,
            cx: 800.0 * sx,
            cy: 450.0 * sy,
            width,
            height,
        }
    }

    /// Row-major 3×3 matrix `K`.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// Optical frame (x right, y down, z forward) → ego-aligned axes (x forward, y left, z up).
pub fn optical_to_body() -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(0.0, 0.0, -1.0),
        DVec3::new(1.0, 0.0, 0.0),
    )
}

/// Camera → ego rotation of a mount.
pub fn camera_rotation(mount: &CameraMount) -> DQuat {
    DQuat::from_mat3(&(DMat3::from_rotation_z(mount.yaw_deg.to_radians()) * optical_to_body()))
        .normalize()
}

/// LIDAR_TOP → ego rotation.
pub fn lidar_rotation() -> DQuat {
    DQuat::from_rotation_z(LIDAR_YAW_DEG.to_radians())
}

#[cfg(test)]
mod tests {
    use super::*;
    use momad_dataloader::geometry::quat_yaw;
    use momad_dataloader::portable_math::PortableMath;

    #[test]
    fn camera_axes_point_where_the_channel_says() {
        for m in &CAMERAS {
            let q = camera_rotation(m);
            let axis = q * DVec3::Z;
            let yaw = axis.y.patan2(axis.x).to_degrees();
            let d = (yaw - m.yaw_deg + 540.0).rem_euclid(360.0) - 180.0;
            assert!(d.abs() < 1e-9, "{}: {yaw}", m.channel);
            assert!((q * DVec3::Y).z < -0.99, "image y must point down");
        }
        let l = lidar_rotation();
        assert!(
            ((l * DVec3::Y) - DVec3::X).length() < 1e-12,
            "lidar +y is ego forward"
        );
        assert!((quat_yaw(l) + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let k = Intrinsics::scaled(1266.4, 320, 180);
        assert!(
            (k.fx - 253.28).abs() < 1e-9
                && (k.cx - 160.0).abs() < 1e-12
                && (k.cy - 90.0).abs() < 1e-12
        );
    }
}
