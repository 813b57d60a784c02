//! Planar paths made of straight lines and circular arcs: the geometry of every lane, lane
//! connector and road reference line of the synthetic town. It is the same model as the map
//! expansion's `arcline_path_3` (piecewise constant curvature), so a lane's centreline is written
//! exactly and the devkit's `discretize` reproduces it.

use glam::DVec2;
use momad_dataloader::portable_math::PortableMath;

use momad_dataloader::geometry::wrap_angle;

/// A planar pose: position (m) and heading (rad, from +x towards +y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
}

impl Pose2 {
    /// A pose from a position and a heading.
    pub fn new(p: DVec2, yaw: f64) -> Self {
        Self {
            x: p.x,
            y: p.y,
            yaw: wrap_angle(yaw),
        }
    }

    /// Position.
    pub fn pos(&self) -> DVec2 {
        DVec2::new(self.x, self.y)
    }

    /// Unit heading vector.
    pub fn dir(&self) -> DVec2 {
        DVec2::new(self.yaw.pcos(), self.yaw.psin())
    }

    /// Unit vector to the left of the heading.
    pub fn left(&self) -> DVec2 {
        DVec2::new(-self.yaw.psin(), self.yaw.pcos())
    }

    /// The pose moved `d` metres to the left (negative: right), same heading.
    pub fn shifted(&self, d: f64) -> Self {
        Self::new(self.pos() + self.left() * d, self.yaw)
    }

    /// The same point facing the other way.
    pub fn reversed(&self) -> Self {
        Self::new(self.pos(), self.yaw + std::f64::consts::PI)
    }
}

/// One piece of constant curvature: a straight line (`kappa = 0`) or a circular arc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcSeg {
    /// Pose at the start.
    pub start: Pose2,
    /// Signed curvature (1/m, positive turns left).
    pub kappa: f64,
    /// Length (m).
    pub len: f64,
}

impl ArcSeg {
    /// Pose `s` metres from the start (not clamped).
    pub fn at(&self, s: f64) -> Pose2 {
        let th = self.kappa * s;
        let (lx, ly) = if self.kappa.abs() < 1e-12 {
            (s, 0.0)
        } else {
            (
                th.psin() / self.kappa,
                2.0 * (th / 2.0).psin().powi(2) / self.kappa,
            )
        };
        let (c, sn) = (self.start.yaw.pcos(), self.start.yaw.psin());
        Pose2 {
            x: self.start.x + c * lx - sn * ly,
            y: self.start.y + sn * lx + c * ly,
            yaw: wrap_angle(self.start.yaw + th),
        }
    }

    /// Pose at the end.
    pub fn end(&self) -> Pose2 {
        self.at(self.len)
    }

    /// An arc from `start` that ends at `target` (tangent at `start`), or a straight line when the
    /// target lies on the heading. `None` when the target is (almost) at the start or behind it.
    pub fn towards(start: Pose2, target: DVec2) -> Option<Self> {
        let c = target - start.pos();
        let dist = c.length();
        if dist < 1e-9 {
            return None;
        }
        let d = start.dir();
        let phi = d.perp_dot(c).patan2(d.dot(c));
        if phi.abs() >= std::f64::consts::FRAC_PI_2 * 1.98 {
            return None;
        }
        if phi.abs() < 1e-12 {
            return Some(Self {
                start,
                kappa: 0.0,
                len: dist,
            });
        }
        Some(Self {
            start,
            kappa: 2.0 * phi.psin() / dist,
            len: dist * phi / phi.psin(),
        })
    }
}

/// A G1-continuous sequence of [`ArcSeg`]s with arc-length parameterisation.
#[derive(Debug, Clone, PartialEq)]
pub struct ArcPath {
    segs: Vec<ArcSeg>,
    starts: Vec<f64>,
    length: f64,
}

impl ArcPath {
    /// A path from consecutive segments (zero-length segments are dropped).
    pub fn new(segs: Vec<ArcSeg>) -> Self {
        let segs: Vec<ArcSeg> = segs.into_iter().filter(|s| s.len > 1e-9).collect();
        let mut starts = Vec::with_capacity(segs.len());
        let mut acc = 0.0;
        for s in &segs {
            starts.push(acc);
            acc += s.len;
        }
        Self {
            segs,
            starts,
            length: acc,
        }
    }

    /// A straight line from `start`, `len` metres long.
    pub fn straight(start: Pose2, len: f64) -> Self {
        Self::new(vec![ArcSeg {
            start,
            kappa: 0.0,
            len,
        }])
    }

    /// The biarc (two tangent-continuous arcs, equal tangent lengths) from `from` to `to`, which
    /// degenerates to one straight line when the poses are aligned. `None` when no biarc exists
    /// (coincident points or a tangent pointing backwards).
    pub fn biarc(from: Pose2, to: Pose2) -> Option<Self> {
        let v = to.pos() - from.pos();
        let vl = v.length();
        if vl < 1e-6 {
            return None;
        }
        let (t0, t1) = (from.dir(), to.dir());
        if (t0.perp_dot(v) / vl).abs() < 1e-9
            && (t1.perp_dot(v) / vl).abs() < 1e-9
            && t0.dot(v) > 0.0
            && t1.dot(v) > 0.0
        {
            return Some(Self::straight(from, vl));
        }
        let t = t0 + t1;
        let denom = 2.0 * (1.0 - t0.dot(t1));
        let d = if denom.abs() < 1e-12 {
            let vt = v.dot(t1);
            if vt <= 0.0 {
                return None;
            }
            v.length_squared() / (4.0 * vt)
        } else {
            let vt = v.dot(t);
            (-vt + (vt * vt + denom * v.length_squared()).sqrt()) / denom
        };
        if d.is_nan() || d <= 1e-9 {
            return None;
        }
        let mid = (from.pos() + t0 * d + to.pos() - t1 * d) * 0.5;
        let a = ArcSeg::towards(from, mid)?;
        let b = ArcSeg::towards(a.end(), to.pos())?;
        let path = Self::new(vec![a, b]);
        let end = path.end();
        if wrap_angle(end.yaw - to.yaw).abs() > 1e-6 || end.pos().distance(to.pos()) > 1e-6 {
            return None;
        }
        Some(path)
    }

    /// The segments.
    pub fn segs(&self) -> &[ArcSeg] {
        &self.segs
    }

    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.length
    }

    fn seg_index(&self, s: f64) -> usize {
        match self.starts.partition_point(|&st| st <= s) {
            0 => 0,
            i => i - 1,
        }
    }

    /// Pose at arc length `s`, clamped to the path.
    pub fn at(&self, s: f64) -> Pose2 {
        if self.segs.is_empty() {
            return Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            };
        }
        let s = s.clamp(0.0, self.length);
        let i = self.seg_index(s);
        self.segs[i].at(s - self.starts[i])
    }

    /// Signed curvature at arc length `s`.
    pub fn curvature_at(&self, s: f64) -> f64 {
        if self.segs.is_empty() {
            return 0.0;
        }
        self.segs[self.seg_index(s.clamp(0.0, self.length))].kappa
    }

    /// Arc length where the segment containing `s` ends.
    pub fn segment_end(&self, s: f64) -> f64 {
        if self.segs.is_empty() {
            return 0.0;
        }
        let i = self.seg_index(s.clamp(0.0, self.length));
        self.starts[i] + self.segs[i].len
    }

    /// Start pose (exactly the first segment's start).
    pub fn start(&self) -> Pose2 {
        self.segs.first().map(|s| s.start).unwrap_or(Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        })
    }

    /// End pose.
    pub fn end(&self) -> Pose2 {
        self.segs.last().map(|s| s.end()).unwrap_or(Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        })
    }

    /// Largest absolute curvature.
    pub fn max_curvature(&self) -> f64 {
        self.segs.iter().map(|s| s.kappa.abs()).fold(0.0, f64::max)
    }

    /// The parallel path `d` metres to the left (negative: right). `None` when the offset crosses a
    /// centre of curvature.
    pub fn offset(&self, d: f64) -> Option<Self> {
        let mut segs = Vec::with_capacity(self.segs.len());
        for s in &self.segs {
            let f = 1.0 - s.kappa * d;
            if f < 0.05 {
                return None;
            }
            segs.push(ArcSeg {
                start: s.start.shifted(d),
                kappa: s.kappa / f,
                len: s.len * f,
            });
        }
        Some(Self::new(segs))
    }

    /// Arc length on `self.offset(d)` that corresponds to arc length `s` on `self`.
    pub fn offset_length(&self, s: f64, d: f64) -> f64 {
        let s = s.clamp(0.0, self.length);
        let mut acc = 0.0;
        for (seg, &st) in self.segs.iter().zip(&self.starts) {
            let f = 1.0 - seg.kappa * d;
            if s >= st + seg.len {
                acc += seg.len * f;
            } else {
                acc += (s - st).max(0.0) * f;
                break;
            }
        }
        acc
    }

    /// The same curve traversed the other way.
    pub fn reversed(&self) -> Self {
        Self::new(
            self.segs
                .iter()
                .rev()
                .map(|s| ArcSeg {
                    start: s.end().reversed(),
                    kappa: -s.kappa,
                    len: s.len,
                })
                .collect(),
        )
    }

    /// Points along the path, at most `max_step` metres and about 3° of heading apart, including both
    /// ends and every segment boundary.
    pub fn sample(&self, max_step: f64) -> Vec<DVec2> {
        let mut out = Vec::new();
        for seg in &self.segs {
            let by_angle = if seg.kappa.abs() > 1e-12 {
                0.05 / seg.kappa.abs()
            } else {
                f64::INFINITY
            };
            let step = max_step.min(by_angle).max(1e-3);
            let n = (seg.len / step).ceil().max(1.0) as usize;
            if out.is_empty() {
                out.push(seg.start.pos());
            }
            for i in 1..=n {
                out.push(seg.at(seg.len * i as f64 / n as f64).pos());
            }
        }
        out
    }

    /// Poses along the path (see [`ArcPath::sample`]).
    pub fn sample_poses(&self, max_step: f64) -> Vec<Pose2> {
        let mut out = Vec::new();
        for seg in &self.segs {
            let by_angle = if seg.kappa.abs() > 1e-12 {
                0.05 / seg.kappa.abs()
            } else {
                f64::INFINITY
            };
            let step = max_step.min(by_angle).max(1e-3);
            let n = (seg.len / step).ceil().max(1.0) as usize;
            if out.is_empty() {
                out.push(seg.start);
            }
            for i in 1..=n {
                out.push(seg.at(seg.len * i as f64 / n as f64));
            }
        }
        out
    }

    /// Points of the parallel at `d` (see [`ArcPath::sample`]) whose first and last points are
    /// exactly `start().shifted(d)` and `end().shifted(d)`, so shapes built from the same path
    /// share their end vertices bit for bit.
    pub fn parallel_points(&self, d: f64, max_step: f64) -> Option<Vec<DVec2>> {
        let mut pts = self.offset(d)?.sample(max_step);
        let n = pts.len();
        if n >= 2 {
            pts[0] = self.start().shifted(d).pos();
            pts[n - 1] = self.end().shifted(d).pos();
        }
        Some(pts)
    }

    /// The band between the parallels at `d_right` and `d_left` (`d_right < d_left`), as a closed
    /// polygon (counter-clockwise: right side forward, left side backward). `None` when an offset fails.
    pub fn band(&self, d_right: f64, d_left: f64, max_step: f64) -> Option<Vec<DVec2>> {
        let right = self.parallel_points(d_right, max_step)?;
        let mut left = self.parallel_points(d_left, max_step)?;
        left.reverse();
        let mut poly = right;
        poly.extend(left);
        Some(poly)
    }

    /// Minimum distance between the sampled centrelines of two paths.
    pub fn min_distance(&self, other: &ArcPath, step: f64) -> f64 {
        let a = self.sample(step);
        let b = other.sample(step);
        let mut best = f64::INFINITY;
        for p in &a {
            for q in &b {
                best = best.min(p.distance_squared(*q));
            }
        }
        best.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: Pose2, b: Pose2, tol: f64) -> bool {
        a.pos().distance(b.pos()) < tol && wrap_angle(a.yaw - b.yaw).abs() < tol
    }

    #[test]
    fn arc_quarter_circle() {
        let seg = ArcSeg {
            start: Pose2::new(DVec2::ZERO, 0.0),
            kappa: 0.1,
            len: 10.0 * FRAC_PI_2,
        };
        assert!(close(
            seg.end(),
            Pose2::new(DVec2::new(10.0, 10.0), FRAC_PI_2),
            1e-9
        ));
        let right = ArcSeg { kappa: -0.1, ..seg };
        assert!(close(
            right.end(),
            Pose2::new(DVec2::new(10.0, -10.0), -FRAC_PI_2),
            1e-9
        ));
    }

    #[test]
    fn biarc_hits_both_poses() {
        let cases = [
            (
                Pose2::new(DVec2::ZERO, 0.0),
                Pose2::new(DVec2::new(12.0, 12.0), FRAC_PI_2),
            ),
            (
                Pose2::new(DVec2::ZERO, 0.0),
                Pose2::new(DVec2::new(30.0, 4.0), 0.0),
            ),
            (
                Pose2::new(DVec2::new(3.0, 1.0), 0.3),
                Pose2::new(DVec2::new(40.0, -6.0), -0.4),
            ),
            (
                Pose2::new(DVec2::ZERO, 0.0),
                Pose2::new(DVec2::new(25.0, 0.0), 0.0),
            ),
        ];
        for (a, b) in cases {
            let p = ArcPath::biarc(a, b).expect("biarc");
            assert!(close(p.start(), a, 1e-9));
            assert!(close(p.end(), b, 1e-6), "{:?} vs {:?}", p.end(), b);
            for w in p.segs().windows(2) {
                assert!(close(w[0].end(), w[1].start, 1e-9));
            }
        }
        let straight = ArcPath::biarc(cases[3].0, cases[3].1).expect("straight");
        assert_eq!(straight.segs().len(), 1);
        assert_eq!(straight.max_curvature(), 0.0);
        // A symmetric 90° turn is one circle: both arcs share the curvature.
        let turn = ArcPath::biarc(cases[0].0, cases[0].1).expect("turn");
        assert!((turn.segs()[0].kappa - turn.segs()[1].kappa).abs() < 1e-9);
        assert!((turn.segs()[0].kappa - 1.0 / 12.0).abs() < 1e-9);
    }

    #[test]
    fn offset_and_reverse() {
        let p = ArcPath::new(vec![
            ArcSeg {
                start: Pose2::new(DVec2::ZERO, 0.0),
                kappa: 0.0,
                len: 10.0,
            },
            ArcSeg {
                start: Pose2::new(DVec2::new(10.0, 0.0), 0.0),
                kappa: 0.05,
                len: 20.0 * FRAC_PI_2,
            },
        ]);
        let o = p.offset(-2.0).expect("offset");
        // The right parallel of a left turn is longer: radius 22 instead of 20.
        assert!((o.length() - (10.0 + 22.0 * FRAC_PI_2)).abs() < 1e-9);
        assert!(close(o.end(), p.end().shifted(-2.0), 1e-9));
        assert!((p.offset_length(p.length(), -2.0) - o.length()).abs() < 1e-9);
        let r = p.reversed();
        assert!(close(r.start(), p.end().reversed(), 1e-9));
        assert!(close(r.end(), p.start().reversed(), 1e-9));
        assert!((r.length() - p.length()).abs() < 1e-12);
        let mid = p.at(17.0);
        assert!(close(r.at(p.length() - 17.0), mid.reversed(), 1e-9));
        assert!(p.offset(25.0).is_none());
        let _ = PI;
    }
}
