//! A synthetic surround camera rig (nuScenes-like layout) for benchmarks and tests, so that
//! projected key points are visible in realistic numbers of cameras.

/// Camera headings (degrees, measured from lidar +x towards +y) in nuScenes camera order:
/// FRONT, FRONT_RIGHT, FRONT_LEFT, BACK, BACK_LEFT, BACK_RIGHT.
pub const HEADINGS_DEG: [f64; 6] = [90.0, 35.0, 145.0, 270.0, 200.0, 340.0];
/// Horizontal field of view of the front cameras (degrees); the back camera has 110°.
pub const FOV_DEG: f64 = 70.0;

/// Row-major lidar → pixel projections `[K 0; 0 1]·lidar2cam` of `num_cameras` cameras (cycling
/// [`HEADINGS_DEG`]), for images of `width × height` pixels. Cameras sit 0.5 m from the lidar
/// along their heading, at the lidar's height, looking horizontally.
pub fn surround_projections(num_cameras: usize, width: usize, height: usize) -> Vec<[[f32; 4]; 4]> {
    (0..num_cameras)
        .map(|c| {
            let heading = HEADINGS_DEG[c % HEADINGS_DEG.len()].to_radians();
            let fov = if c % HEADINGS_DEG.len() == 3 {
                110.0f64
            } else {
                FOV_DEG
            }
            .to_radians();
            let f = [heading.cos(), heading.sin(), 0.0];
            let r = [heading.sin(), -heading.cos(), 0.0];
            let d = [0.0, 0.0, -1.0];
            let rot = [r, d, f];
            let pos = [0.5 * f[0], 0.5 * f[1], 0.0];
            let focal = width as f64 / (2.0 * (fov / 2.0).tan());
            let k = [
                [focal, 0.0, width as f64 / 2.0],
                [0.0, focal, height as f64 / 2.0],
                [0.0, 0.0, 1.0],
            ];
            let mut m = [[0.0f32; 4]; 4];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = (0..3).map(|q| k[i][q] * rot[q][j]).sum::<f64>() as f32;
                }
                // t = −R·pos, then K·t
                let t: Vec<f64> = (0..3)
                    .map(|q| -(0..3).map(|j| rot[q][j] * pos[j]).sum::<f64>())
                    .collect();
                m[i][3] = (0..3).map(|q| k[i][q] * t[q]).sum::<f64>() as f32;
            }
            m[3][3] = 1.0;
            m
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn project(m: &[[f32; 4]; 4], p: [f32; 3]) -> Option<(f32, f32)> {
        let v: Vec<f32> = (0..3)
            .map(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3])
            .collect();
        (v[2] > 0.0).then(|| (v[0] / v[2], v[1] / v[2]))
    }

    #[test]
    fn front_camera_sees_ahead_and_back_camera_behind() {
        let rig = surround_projections(6, 176, 64);
        let (u, v) = project(&rig[0], [0.0, 20.0, -1.0]).unwrap();
        assert!((u - 88.0).abs() < 1e-3 && v > 32.0 && v < 64.0, "{u} {v}");
        // a point to the right appears right of centre in the front camera
        let (u2, _) = project(&rig[0], [3.0, 20.0, -1.0]).unwrap();
        assert!(u2 > u);
        assert!(project(&rig[0], [0.0, -20.0, -1.0]).is_none());
        let (ub, _) = project(&rig[3], [0.0, -20.0, -1.0]).unwrap();
        assert!((ub - 88.0).abs() < 1e-3);
    }
}
