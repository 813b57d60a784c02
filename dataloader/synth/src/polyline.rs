//! Arc-length parameterised polylines (pedestrian paths, kerb curves) and small planar helpers.

use glam::DVec2;
use momad_dataloader::portable_math::PortableMath;

/// A polyline with cumulative arc lengths.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    pts: Vec<DVec2>,
    cum: Vec<f64>,
}

impl Polyline {
    /// A polyline through `pts` (consecutive duplicates removed).
    pub fn new(pts: Vec<DVec2>) -> Self {
        let mut clean: Vec<DVec2> = Vec::with_capacity(pts.len());
        for p in pts {
            if clean.last().is_none_or(|q| q.distance(p) > 1e-6) {
                clean.push(p);
            }
        }
        let mut cum = Vec::with_capacity(clean.len());
        let mut acc = 0.0;
        for (i, p) in clean.iter().enumerate() {
            if i > 0 {
                acc += clean[i - 1].distance(*p);
            }
            cum.push(acc);
        }
        Self { pts: clean, cum }
    }

    /// The points.
    pub fn points(&self) -> &[DVec2] {
        &self.pts
    }

    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// Position and heading at arc length `s` (clamped).
    pub fn at(&self, s: f64) -> (DVec2, f64) {
        match self.pts.len() {
            0 => (DVec2::ZERO, 0.0),
            1 => (self.pts[0], 0.0),
            n => {
                let s = s.clamp(0.0, self.length());
                let i = self.cum.partition_point(|&c| c <= s).clamp(1, n - 1) - 1;
                let (a, b) = (self.pts[i], self.pts[i + 1]);
                let seg = self.cum[i + 1] - self.cum[i];
                let t = if seg > 0.0 {
                    (s - self.cum[i]) / seg
                } else {
                    0.0
                };
                let d = b - a;
                (a + d * t, d.y.patan2(d.x))
            }
        }
    }

    /// Position and a smooth heading at arc length `s`: the tangent is interpolated along each piece
    /// between the vertex tangents (the mean of the adjacent piece directions), so a curve offset
    /// sideways along this heading has no jumps at the vertices.
    pub fn at_smooth(&self, s: f64) -> (DVec2, f64) {
        let n = self.pts.len();
        if n < 3 {
            return self.at(s);
        }
        let s = s.clamp(0.0, self.length());
        let i = self.cum.partition_point(|&c| c <= s).clamp(1, n - 1) - 1;
        let dir = |k: usize| (self.pts[k + 1] - self.pts[k]).normalize_or_zero();
        let tangent = |v: usize| {
            if v == 0 {
                dir(0)
            } else if v == n - 1 {
                dir(n - 2)
            } else {
                (dir(v - 1) + dir(v)).normalize_or(dir(v))
            }
        };
        let seg = self.cum[i + 1] - self.cum[i];
        let t = if seg > 0.0 {
            (s - self.cum[i]) / seg
        } else {
            0.0
        };
        let p = self.pts[i] + (self.pts[i + 1] - self.pts[i]) * t;
        let h = (tangent(i) * (1.0 - t) + tangent(i + 1) * t).normalize_or(dir(i));
        (p, h.y.patan2(h.x))
    }

    /// The same polyline traversed the other way.
    pub fn reversed(&self) -> Self {
        Self::new(self.pts.iter().rev().copied().collect())
    }

    /// Appends `other`'s points.
    pub fn concat(&self, other: &Polyline) -> Self {
        let mut pts = self.pts.clone();
        pts.extend_from_slice(&other.pts);
        Self::new(pts)
    }
}

/// Points of the quadratic Bézier `p0 → p2` with control point `c`, `n + 1` points.
pub fn quad_bezier(p0: DVec2, c: DVec2, p2: DVec2, n: usize) -> Vec<DVec2> {
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            p0 * (1.0 - t) * (1.0 - t) + c * 2.0 * t * (1.0 - t) + p2 * t * t
        })
        .collect()
}

/// Intersection of the lines `p + t·u` and `q + s·v`, as `(t, s)`; `None` when (nearly) parallel.
pub fn line_intersection(p: DVec2, u: DVec2, q: DVec2, v: DVec2) -> Option<(f64, f64)> {
    let den = u.perp_dot(v);
    if den.abs() < 1e-9 {
        return None;
    }
    let w = q - p;
    Some((w.perp_dot(v) / den, w.perp_dot(u) / den))
}

/// Signed area of a polygon (positive when counter-clockwise).
pub fn signed_area(poly: &[DVec2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].perp_dot(poly[(i + 1) % n]))
        .sum::<f64>()
        * 0.5
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: DVec2, poly: &[DVec2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_walks_by_arc_length() {
        let p = Polyline::new(vec![
            DVec2::ZERO,
            DVec2::new(3.0, 0.0),
            DVec2::new(3.0, 4.0),
            DVec2::new(3.0, 4.0),
        ]);
        assert_eq!(p.points().len(), 3);
        assert!((p.length() - 7.0).abs() < 1e-12);
        let (q, h) = p.at(5.0);
        assert!((q - DVec2::new(3.0, 2.0)).length() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let r = p.reversed();
        assert!((r.at(0.0).0 - DVec2::new(3.0, 4.0)).length() < 1e-12);
    }

    #[test]
    fn planar_helpers() {
        let sq = [
            DVec2::ZERO,
            DVec2::new(2.0, 0.0),
            DVec2::new(2.0, 2.0),
            DVec2::new(0.0, 2.0),
        ];
        assert!((signed_area(&sq) - 4.0).abs() < 1e-12);
        assert!(point_in_polygon(DVec2::new(1.0, 1.0), &sq));
        assert!(!point_in_polygon(DVec2::new(3.0, 1.0), &sq));
        let (t, s) = line_intersection(DVec2::ZERO, DVec2::X, DVec2::new(1.0, -1.0), DVec2::Y)
            .expect("meet");
        assert!((t - 1.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
        let b = quad_bezier(DVec2::ZERO, DVec2::new(1.0, 1.0), DVec2::new(2.0, 0.0), 4);
        assert_eq!(b.len(), 5);
        assert!((b[2] - DVec2::new(1.0, 0.5)).length() < 1e-12);
    }
}
