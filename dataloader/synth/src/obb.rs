//! Yaw-oriented 3-D boxes: the one solid of the synthetic world (agents, buildings). The camera
//! renderer, the lidar ray caster, the point counter and the collision checks all use this type, so
//! what a sensor sees is exactly the annotated geometry.

use glam::{DVec2, DVec3};
use momad_dataloader::portable_math::PortableMath;

/// A box rotated about +z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    /// Centre (global frame, m).
    pub center: DVec3,
    /// Half extents along the box's local x (length), y (width) and z (height).
    pub half: DVec3,
    /// Heading (rad): local +x in the global frame.
    pub yaw: f64,
}

/// Which face of a box a point or ray hit lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Face {
    /// +x (front).
    Front,
    /// −x (back).
    Back,
    /// +y (left side).
    Left,
    /// −y (right side).
    Right,
    /// +z.
    Top,
    /// −z.
    Bottom,
}

impl Face {
    /// All faces.
    pub const ALL: [Face; 6] = [
        Face::Front,
        Face::Back,
        Face::Left,
        Face::Right,
        Face::Top,
        Face::Bottom,
    ];

    /// Outward normal in the box frame.
    pub fn normal(self) -> DVec3 {
        match self {
            Face::Front => DVec3::X,
            Face::Back => DVec3::NEG_X,
            Face::Left => DVec3::Y,
            Face::Right => DVec3::NEG_Y,
            Face::Top => DVec3::Z,
            Face::Bottom => DVec3::NEG_Z,
        }
    }

    /// The face's 4 corner indices (into [`Obb::corners`]), counter-clockwise seen from outside.
    pub fn corners(self) -> [usize; 4] {
        match self {
            Face::Front => [0, 3, 7, 4],
            Face::Back => [1, 5, 6, 2],
            Face::Left => [3, 2, 6, 7],
            Face::Right => [0, 4, 5, 1],
            Face::Top => [4, 7, 6, 5],
            Face::Bottom => [0, 1, 2, 3],
        }
    }
}

impl Obb {
    /// A box standing on `bottom_z` with centre `xy`, size `[l, w, h]` and heading `yaw`.
    pub fn standing(xy: DVec2, bottom_z: f64, lwh: [f64; 3], yaw: f64) -> Self {
        Self {
            center: DVec3::new(xy.x, xy.y, bottom_z + lwh[2] / 2.0),
            half: DVec3::new(lwh[0], lwh[1], lwh[2]) / 2.0,
            yaw,
        }
    }

    /// Global point → box frame.
    pub fn to_local(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let (s, c) = self.yaw.psin_cos();
        DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }

    /// Box-frame vector → global (no translation).
    pub fn rotate_out(&self, v: DVec3) -> DVec3 {
        let (s, c) = self.yaw.psin_cos();
        DVec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
    }

    /// Box-frame point → global.
    pub fn to_global(&self, q: DVec3) -> DVec3 {
        self.center + self.rotate_out(q)
    }

    /// Corners; bottom ring `0..4` then top ring `4..8`, each ring (+x+y… order): (+,−), (−,−), (−,+), (+,+).
    pub fn corners(&self) -> [DVec3; 8] {
        let h = self.half;
        let local = [
            DVec3::new(h.x, -h.y, -h.z),
            DVec3::new(-h.x, -h.y, -h.z),
            DVec3::new(-h.x, h.y, -h.z),
            DVec3::new(h.x, h.y, -h.z),
            DVec3::new(h.x, -h.y, h.z),
            DVec3::new(-h.x, -h.y, h.z),
            DVec3::new(-h.x, h.y, h.z),
            DVec3::new(h.x, h.y, h.z),
        ];
        local.map(|q| self.to_global(q))
    }

    /// Footprint corners (counter-clockwise).
    pub fn footprint(&self) -> [DVec2; 4] {
        let c = self.corners();
        [
            c[0].truncate(),
            c[3].truncate(),
            c[2].truncate(),
            c[1].truncate(),
        ]
    }

    /// Largest `|q_i| − half_i` over the axes for a box-frame point: negative inside, positive outside.
    pub fn margin_local(&self, q: DVec3) -> f64 {
        (q.x.abs() - self.half.x)
            .max(q.y.abs() - self.half.y)
            .max(q.z.abs() - self.half.z)
    }

    /// First intersection of the ray `o + t·d` (t > 0) with the box surface from outside:
    /// `(t, face)`. `None` when the ray misses or starts inside.
    pub fn ray_hit(&self, o: DVec3, d: DVec3) -> Option<(f64, Face)> {
        let lo = self.to_local(o);
        let (s, c) = self.yaw.psin_cos();
        let ld = DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
        let mut t_near = f64::NEG_INFINITY;
        let mut t_far = f64::INFINITY;
        let mut face = Face::Top;
        for axis in 0..3 {
            let (oa, da, ha) = (lo[axis], ld[axis], self.half[axis]);
            if da.abs() < 1e-15 {
                if oa.abs() > ha {
                    return None;
                }
                continue;
            }
            let (t1, t2) = ((-ha - oa) / da, (ha - oa) / da);
            let (ta, tb, f) = if t1 < t2 {
                (t1, t2, negative_face(axis))
            } else {
                (t2, t1, positive_face(axis))
            };
            if ta > t_near {
                t_near = ta;
                face = f;
            }
            t_far = t_far.min(tb);
            if t_near > t_far {
                return None;
            }
        }
        (t_near > 0.0).then_some((t_near, face))
    }

    /// Whether the footprints of two boxes, each grown by `margin` metres on every side, overlap
    /// (separating-axis test).
    pub fn footprints_overlap(&self, other: &Obb, margin: f64) -> bool {
        let grow = |b: &Obb| Obb {
            half: b.half + DVec3::new(margin, margin, 0.0),
            ..*b
        };
        let (a, b) = (grow(self), grow(other));
        let (pa, pb) = (a.footprint(), b.footprint());
        for yaw in [a.yaw, b.yaw] {
            for axis in [
                DVec2::new(yaw.pcos(), yaw.psin()),
                DVec2::new(-yaw.psin(), yaw.pcos()),
            ] {
                let proj = |pts: &[DVec2; 4]| {
                    pts.iter()
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                            (lo.min(p.dot(axis)), hi.max(p.dot(axis)))
                        })
                };
                let (a0, a1) = proj(&pa);
                let (b0, b1) = proj(&pb);
                if a1 < b0 || b1 < a0 {
                    return false;
                }
            }
        }
        true
    }
}

fn negative_face(axis: usize) -> Face {
    [Face::Back, Face::Right, Face::Bottom][axis]
}

fn positive_face(axis: usize) -> Face {
    [Face::Front, Face::Left, Face::Top][axis]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_are_outward_and_ccw() {
        let b = Obb::standing(DVec2::new(3.0, -2.0), 0.0, [4.0, 2.0, 1.5], 0.7);
        let c = b.corners();
        for f in Face::ALL {
            let idx = f.corners();
            let (p0, p1, p2) = (c[idx[0]], c[idx[1]], c[idx[2]]);
            let n = (p1 - p0).cross(p2 - p0).normalize();
            assert!((n - b.rotate_out(f.normal())).length() < 1e-9, "{f:?}");
        }
    }

    #[test]
    fn ray_hits_the_near_face() {
        let b = Obb::standing(DVec2::new(10.0, 0.0), 0.0, [4.0, 2.0, 2.0], 0.0);
        let (t, f) = b.ray_hit(DVec3::new(0.0, 0.0, 1.0), DVec3::X).expect("hit");
        assert!((t - 8.0).abs() < 1e-12);
        assert_eq!(f, Face::Back);
        assert!(b.ray_hit(DVec3::new(0.0, 5.0, 1.0), DVec3::X).is_none());
        assert!(
            b.ray_hit(DVec3::new(10.0, 0.0, 1.0), DVec3::X).is_none(),
            "inside"
        );
        let (t, f) = b
            .ray_hit(DVec3::new(10.0, 0.0, 5.0), DVec3::NEG_Z)
            .expect("from above");
        assert!((t - 3.0).abs() < 1e-12);
        assert_eq!(f, Face::Top);
    }

    #[test]
    fn footprint_overlap() {
        let a = Obb::standing(DVec2::ZERO, 0.0, [4.0, 2.0, 1.5], 0.0);
        let b = Obb::standing(DVec2::new(4.2, 0.0), 0.0, [4.0, 2.0, 1.5], 0.0);
        assert!(!a.footprints_overlap(&b, 0.0));
        assert!(a.footprints_overlap(&b, 0.15));
        let c = Obb::standing(
            DVec2::new(2.5, 2.5),
            0.0,
            [4.0, 2.0, 1.5],
            std::f64::consts::FRAC_PI_4,
        );
        assert!(a.footprints_overlap(&c, 0.0));
        assert!(b.margin_local(b.to_local(DVec3::new(4.2, 0.0, 0.75))) < 0.0);
    }
}
