//! LIDAR_TOP: a 32-beam spinning lidar (elevations −30.67° … +10.67° like the HDL-32E of
//! nuScenes) ray-cast against the ground plane and every box (agents and buildings), first hit
//! within range. Points are written in the sensor frame as nuScenes `.pcd.bin` (x, y, z, intensity,
//! ring). Returns on a box are pulled 2 cm inside it and any point within 5 mm of an annotated
//! box's surface is dropped, so the devkit's `points_in_box` on the stored floats counts exactly
//! what [`Scan::counts`] says.

use glam::{DVec2, DVec3};
use momad_dataloader::portable_math::PortableMath;

use super::obb::Obb;
use super::raster::{GroundRaster, Material};
use super::seed::lattice_noise;

/// Number of beams.
pub const BEAMS: usize = 32;
/// Lowest beam elevation (deg).
pub const MIN_ELEVATION_DEG: f64 = -30.67;
/// Highest beam elevation (deg).
pub const MAX_ELEVATION_DEG: f64 = 10.67;
/// Azimuth steps per revolution.
pub const AZIMUTH_STEPS: usize = 384;
/// Maximum range (m).
pub const MAX_RANGE: f64 = 70.0;
/// How far box returns are pulled inside their box (m).
const INSET: f64 = 0.02;
/// Points closer than this to an annotated box surface are dropped (m).
const AMBIGUOUS: f64 = 0.005;

/// Something the lidar can hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Geometry (global frame).
    pub obb: Obb,
    /// Base return intensity (0–255).
    pub intensity: f32,
    /// Index of the annotation this box is, if any.
    pub annotation: Option<usize>,
}

/// One sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Points in the sensor frame: x, y, z, intensity, ring.
    pub points: Vec<[f32; 5]>,
    /// Points inside each annotated box (indexed by [`Target::annotation`]).
    pub counts: Vec<u32>,
}

impl Scan {
    /// The `.pcd.bin` bytes: little-endian float32, 5 per point.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.points.len() * 20);
        for p in &self.points {
            for v in p {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

fn ground_intensity(m: Material) -> f32 {
    match m {
        Material::PaintWhite | Material::PaintYellow => 85.0,
        Material::Kerb => 40.0,
        Material::Sidewalk => 24.0,
        Material::Asphalt | Material::Shoulder => 8.0,
        Material::Grass | Material::Building => 4.0,
    }
}

/// The sensor's pose: its origin (global) and the sine and cosine of its heading.
#[derive(Debug, Clone, Copy)]
struct SensorFrame {
    origin: DVec3,
    sy: f64,
    cy: f64,
}

impl SensorFrame {
    /// A sensor-frame direction in the global frame.
    fn to_global(&self, v: DVec3) -> DVec3 {
        let (sy, cy) = (self.sy, self.cy);
        DVec3::new(cy * v.x - sy * v.y, sy * v.x + cy * v.y, v.z)
    }

    /// A global direction in the sensor frame.
    fn to_sensor(&self, v: DVec3) -> DVec3 {
        let (sy, cy) = (self.sy, self.cy);
        DVec3::new(cy * v.x + sy * v.y, -sy * v.x + cy * v.y, v.z)
    }
}

/// Casts one sweep from a sensor at `origin` (global) whose x axis has heading `yaw` (z up).
/// `annotations` is the number of annotated targets (the length of [`Scan::counts`]).
pub fn scan(
    origin: DVec3,
    yaw: f64,
    targets: &[Target],
    raster: &GroundRaster,
    annotations: usize,
    salt: u64,
) -> Scan {
    let (sy, cy) = yaw.psin_cos();
    let f = SensorFrame { origin, sy, cy };
    let buckets = azimuth_buckets(&f, targets);
    let points = cast_rays(&f, &buckets, targets, raster, salt);
    count_points(&f, targets, points, annotations)
}

/// The targets each azimuth step's rays may meet (every step for a target around the sensor).
fn azimuth_buckets(f: &SensorFrame, targets: &[Target]) -> Vec<Vec<usize>> {
    let step = std::f64::consts::TAU / AZIMUTH_STEPS as f64;
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); AZIMUTH_STEPS];
    for (ti, t) in targets.iter().enumerate() {
        let c = f.to_sensor(t.obb.center - f.origin).truncate();
        let reach = t.obb.half.truncate().length();
        if c.length() - reach > MAX_RANGE {
            continue;
        }
        if c.length() <= reach + 0.5 {
            for b in buckets.iter_mut() {
                b.push(ti);
            }
            continue;
        }
        let ac = c.y.patan2(c.x);
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for p in t.obb.footprint() {
            let q = f
                .to_sensor((p - f.origin.truncate()).extend(0.0))
                .truncate();
            let d = momad_dataloader::geometry::wrap_angle(q.y.patan2(q.x) - ac);
            lo = lo.min(d);
            hi = hi.max(d);
        }
        let (k0, k1) = (
            ((ac + lo - 0.01 + std::f64::consts::PI) / step).floor() as i64,
            ((ac + hi + 0.01 + std::f64::consts::PI) / step).floor() as i64,
        );
        for k in k0..=k1 {
            buckets[k.rem_euclid(AZIMUTH_STEPS as i64) as usize].push(ti);
        }
    }
    buckets
}

/// Every beam × azimuth ray (a few dropped at random) against the ground and the targets of its
/// bucket: the nearest hit within range as `[x, y, z, intensity, ring]` in the sensor frame.
fn cast_rays(
    f: &SensorFrame,
    buckets: &[Vec<usize>],
    targets: &[Target],
    raster: &GroundRaster,
    salt: u64,
) -> Vec<[f32; 5]> {
    let step = std::f64::consts::TAU / AZIMUTH_STEPS as f64;
    let mut points = Vec::new();
    for ring in 0..BEAMS {
        let el = (MIN_ELEVATION_DEG
            + (MAX_ELEVATION_DEG - MIN_ELEVATION_DEG) * ring as f64 / (BEAMS - 1) as f64)
            .to_radians();
        for (k, bucket) in buckets.iter().enumerate() {
            let ray_id = (ring * AZIMUTH_STEPS + k) as i64;
            if lattice_noise(ray_id, 17, salt) < 0.02 {
                continue;
            }
            let az = -std::f64::consts::PI + (k as f64 + 0.5) * step;
            let ds = DVec3::new(el.pcos() * az.pcos(), el.pcos() * az.psin(), el.psin());
            let dg = f.to_global(ds);
            let mut best_t = MAX_RANGE;
            let mut best: Option<usize> = None;
            let mut ground = false;
            if dg.z < -1e-9 {
                let t = -f.origin.z / dg.z;
                if t < best_t {
                    best_t = t;
                    ground = true;
                }
            }
            for &ti in bucket {
                if let Some((t, _)) = targets[ti].obb.ray_hit(f.origin, dg)
                    && t < best_t
                {
                    best_t = t;
                    best = Some(ti);
                    ground = false;
                }
            }
            let noise = lattice_noise(ray_id, 29, salt);
            let (pg, intensity) = if let Some(ti) = best {
                let t = &targets[ti];
                let local = t.obb.to_local(f.origin + dg * best_t);
                let h = t.obb.half - DVec3::splat(INSET);
                let inside = local.clamp(-h, h);
                (
                    t.obb.to_global(inside),
                    (t.intensity + 20.0 * (noise - 0.5)).clamp(1.0, 255.0),
                )
            } else if ground {
                let p = f.origin + dg * best_t;
                let p = DVec3::new(p.x, p.y, 0.0);
                (
                    p,
                    (ground_intensity(raster.at(DVec2::new(p.x, p.y))) * (0.7 + 0.6 * noise))
                        .round()
                        .max(1.0),
                )
            } else {
                continue;
            };
            let ps = f.to_sensor(pg - f.origin);
            points.push([
                ps.x as f32,
                ps.y as f32,
                ps.z as f32,
                intensity.round(),
                ring as f32,
            ]);
        }
    }
    points
}

/// Counts the points per annotated box from the stored floats, dropping ambiguous ones (too
/// close to a box surface to say whether inside).
fn count_points(
    f: &SensorFrame,
    targets: &[Target],
    points: Vec<[f32; 5]>,
    annotations: usize,
) -> Scan {
    let annotated: Vec<(usize, &Target)> = targets
        .iter()
        .filter_map(|t| t.annotation.map(|a| (a, t)))
        .collect();
    let mut counts = vec![0u32; annotations];
    let mut kept = Vec::with_capacity(points.len());
    for p in points {
        let g = f.origin
            + f.to_global(DVec3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ));
        let mut ambiguous = false;
        let mut inside: Vec<usize> = Vec::new();
        for (a, t) in &annotated {
            if (g - t.obb.center).truncate().length() > t.obb.half.truncate().length() + 0.1 {
                continue;
            }
            let m = t.obb.margin_local(t.obb.to_local(g));
            if m.abs() < AMBIGUOUS {
                ambiguous = true;
                break;
            }
            if m <= 0.0 {
                inside.push(*a);
            }
        }
        if ambiguous {
            continue;
        }
        for a in inside {
            counts[a] += 1;
        }
        kept.push(p);
    }
    Scan {
        points: kept,
        counts,
    }
}

/// Points of `scan` inside `obb` (global frame) for a sensor at `origin` with heading `yaw`,
/// inclusive bounds, as the devkit's `points_in_box` counts them.
pub fn count_inside(scan: &Scan, origin: DVec3, yaw: f64, obb: &Obb) -> u32 {
    let (sy, cy) = yaw.psin_cos();
    scan.points
        .iter()
        .filter(|p| {
            let v = DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let g = origin + DVec3::new(cy * v.x - sy * v.y, sy * v.x + cy * v.y, v.z);
            obb.margin_local(obb.to_local(g)) <= 0.0
        })
        .count() as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_an_independent_count_and_occlusion_holds() {
        let raster = GroundRaster::new(200.0, 200.0);
        let near = Obb::standing(DVec2::new(110.0, 100.0), 0.03, [4.5, 1.9, 1.6], 0.3);
        let far = Obb::standing(DVec2::new(125.0, 100.0), 0.03, [4.5, 1.9, 1.6], 0.0);
        let side = Obb::standing(DVec2::new(100.0, 112.0), 0.03, [0.6, 0.6, 1.8], 1.0);
        let targets = [
            Target {
                obb: near,
                intensity: 30.0,
                annotation: Some(0),
            },
            Target {
                obb: far,
                intensity: 30.0,
                annotation: Some(1),
            },
            Target {
                obb: side,
                intensity: 15.0,
                annotation: Some(2),
            },
        ];
        let origin = DVec3::new(100.0, 100.0, 1.84);
        let yaw = 0.4;
        let s = scan(origin, yaw, &targets, &raster, 3, 9);
        for (i, t) in targets.iter().enumerate() {
            assert_eq!(
                s.counts[i],
                count_inside(&s, origin, yaw, &t.obb),
                "target {i}"
            );
        }
        assert!(s.counts[0] > 30, "near car {}", s.counts[0]);
        assert!(s.counts[2] > 3, "pedestrian {}", s.counts[2]);
        // The far car is mostly hidden behind the near one (same bearing, lower than it).
        assert!(
            s.counts[1] < s.counts[0] / 2,
            "far {} vs near {}",
            s.counts[1],
            s.counts[0]
        );
        // Ground returns exist, all within range, 5 floats each.
        assert!(s.points.len() > 5000);
        assert!(
            s.points.iter().all(
                |p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() <= MAX_RANGE as f32 + 0.01
            )
        );
        assert_eq!(s.to_bytes().len(), s.points.len() * 20);
        // No point sits within the ambiguity band of a box.
        for p in &s.points {
            let (sn, cs) = yaw.psin_cos();
            let v = DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let g = origin + DVec3::new(cs * v.x - sn * v.y, sn * v.x + cs * v.y, v.z);
            for t in &targets {
                assert!(t.obb.margin_local(t.obb.to_local(g)).abs() >= AMBIGUOUS);
            }
        }
    }
}
