//! Vectorised map ground truth: the MapTR/VAD recipe that SparseDrive's converter inherits
//! (formats reference §6.4, `docs/frames.md` "Map vectors").
//!
//! The patch is centred on the LIDAR_TOP origin and rotated by the yaw of `lidar2global`; its
//! local frame is the lidar frame's xy plane (x right, 30 m; y forward, 60 m). Per sample:
//! - **divider**: every `road_divider` and `lane_divider` line, clipped to the patch;
//! - **ped_crossing**: every (valid) `ped_crossing` polygon ∩ patch, unioned; the rings of the
//!   union (exteriors clockwise, interiors counter-clockwise) clipped to the patch enlarged by the
//!   margin — the rings lie inside the patch, so they come out closed;
//! - **boundary**: every (valid) `road_segment` and `lane` polygon ∩ patch, unioned; the rings
//!   (same orientation rule) clipped to the patch shrunk by the margin, which drops the patch
//!   edges, then line-merged.
//!
//! Polygon booleans (intersection, union) and line clipping use `geo`'s `BooleanOps`. The rings
//! are oriented like MapTR before clipping, so every polyline's direction is deterministic; the
//! clipped pieces are re-aligned with their source ring (the clipper keeps no direction promise)
//! and merged end-to-start. Output is the raw clipped polylines, in SparseDrive class order
//! (ped_crossing, divider, boundary) and map-file order within a class.

use crate::portable_math::PortableMath;
use geo::{
    BooleanOps, Coord, Intersects, LineString, MultiLineString, MultiPolygon, Orient, Polygon,
    Rect, Validation, Winding, orient::Direction, unary_union,
};
use glam::{DAffine3, DVec2};

use crate::classes::MapClass;
use crate::geometry::yaw_of;
use crate::nuscenes::map_expansion::{LineLayer, MapExpansion, PolygonLayer};
use crate::sample::MapElement;

/// Size of the map ROI and the clip margins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapVectorConfig {
    /// Patch extent along lidar x (lateral), m. Default 30.
    pub lateral_m: f64,
    /// Patch extent along lidar y (longitudinal), m. Default 60.
    pub longitudinal_m: f64,
    /// Enlargement (ped crossings) / shrinkage (boundaries) of the clip box, m. Default 0.2.
    pub margin_m: f64,
}

impl Default for MapVectorConfig {
    fn default() -> Self {
        Self {
            lateral_m: 30.0,
            longitudinal_m: 60.0,
            margin_m: 0.2,
        }
    }
}

/// Patch geometry: global → patch-local transform and the candidate filter.
struct Patch {
    center: DVec2,
    cos: f64,
    sin: f64,
    half: DVec2,
    search: Rect<f64>,
}

impl Patch {
    fn new(lidar2global: &DAffine3, config: &MapVectorConfig) -> Self {
        let center = lidar2global.translation.truncate();
        let angle = yaw_of(&lidar2global.matrix3);
        let half = DVec2::new(config.lateral_m / 2.0, config.longitudinal_m / 2.0);
        let r = half.length() + config.margin_m.abs() + 1e-6;
        let search = Rect::new(
            Coord {
                x: center.x - r,
                y: center.y - r,
            },
            Coord {
                x: center.x + r,
                y: center.y + r,
            },
        );
        Self {
            center,
            cos: angle.pcos(),
            sin: angle.psin(),
            half,
            search,
        }
    }

    /// Global → patch-local (rotation by −angle about the centre, then translation).
    fn local(&self, c: Coord<f64>) -> Coord<f64> {
        let dx = c.x - self.center.x;
        let dy = c.y - self.center.y;
        Coord {
            x: self.cos * dx + self.sin * dy,
            y: -self.sin * dx + self.cos * dy,
        }
    }

    fn local_line(&self, l: &LineString<f64>) -> LineString<f64> {
        LineString::new(l.0.iter().map(|c| self.local(*c)).collect())
    }

    fn local_polygon(&self, p: &Polygon<f64>) -> Polygon<f64> {
        Polygon::new(
            self.local_line(p.exterior()),
            p.interiors().iter().map(|r| self.local_line(r)).collect(),
        )
    }

    /// The local clip box grown by `grow` metres on every side.
    fn rect(&self, grow: f64) -> Rect<f64> {
        Rect::new(
            Coord {
                x: -self.half.x - grow,
                y: -self.half.y - grow,
            },
            Coord {
                x: self.half.x + grow,
                y: self.half.y + grow,
            },
        )
    }
}

/// The vectorised map elements around one lidar pose, in the lidar frame.
///
/// # Shapes
/// Returns `M` elements, each a polyline of `≥ 2` points `[x, y]` (m).
pub fn vectorize(
    map: &MapExpansion,
    lidar2global: &DAffine3,
    config: &MapVectorConfig,
) -> Vec<MapElement> {
    let patch = Patch::new(lidar2global, config);
    let patch_poly = patch.rect(0.0).to_polygon();
    let mut out = Vec::new();

    // ped_crossing
    let peds = clipped_polygons(map, &patch, &patch_poly, &[PolygonLayer::PedCrossing]);
    push_rings(
        &mut out,
        MapClass::PedCrossing,
        &peds,
        &patch.rect(config.margin_m),
    );

    // divider
    for layer in [LineLayer::RoadDivider, LineLayer::LaneDivider] {
        for l in map
            .lines(layer)
            .iter()
            .filter(|l| l.bbox.intersects(&patch.search))
        {
            let line = patch.local_line(&l.line);
            for piece in clip_line(&line, &patch.rect(0.0)) {
                push_element(&mut out, MapClass::Divider, piece);
            }
        }
    }

    // boundary
    let roads = clipped_polygons(
        map,
        &patch,
        &patch_poly,
        &[PolygonLayer::RoadSegment, PolygonLayer::Lane],
    );
    push_rings(
        &mut out,
        MapClass::Boundary,
        &roads,
        &patch.rect(-config.margin_m),
    );
    out
}

/// Valid polygons of `layers` near the patch, in patch-local coordinates, intersected with the
/// patch and unioned.
fn clipped_polygons(
    map: &MapExpansion,
    patch: &Patch,
    patch_poly: &Polygon<f64>,
    layers: &[PolygonLayer],
) -> MultiPolygon<f64> {
    let mut parts: Vec<Polygon<f64>> = Vec::new();
    for &layer in layers {
        for p in map
            .polygons(layer)
            .iter()
            .filter(|p| p.bbox.intersects(&patch.search))
        {
            if !p.polygon.is_valid() {
                continue;
            }
            let local = patch.local_polygon(&p.polygon).orient(Direction::Default);
            let clipped = local.intersection(patch_poly);
            parts.extend(clipped.0.into_iter().map(|q| q.orient(Direction::Default)));
        }
    }
    if parts.is_empty() {
        return MultiPolygon::new(Vec::new());
    }
    unary_union(&parts)
}

/// Rings of `polys` (exterior clockwise, interiors counter-clockwise) clipped to `clip`.
fn push_rings(
    out: &mut Vec<MapElement>,
    class: MapClass,
    polys: &MultiPolygon<f64>,
    clip: &Rect<f64>,
) {
    for poly in polys {
        let mut ext = poly.exterior().clone();
        ext.make_cw_winding();
        let mut rings = vec![ext];
        for r in poly.interiors() {
            let mut r = r.clone();
            r.make_ccw_winding();
            rings.push(r);
        }
        for ring in &rings {
            for piece in clip_line(ring, clip) {
                push_element(out, class, piece);
            }
        }
    }
}

/// The parts of `line` inside `clip` (boundary included), each in the direction of `line`, with
/// pieces that continue one another merged. A line entirely inside comes back unchanged (a
/// closed ring stays closed).
fn clip_line(line: &LineString<f64>, clip: &Rect<f64>) -> Vec<LineString<f64>> {
    if line.0.len() < 2 {
        return Vec::new();
    }
    if line.0.iter().all(|c| inside(clip, *c)) {
        return vec![line.clone()];
    }
    let pieces = clip
        .to_polygon()
        .clip(&MultiLineString::new(vec![line.clone()]), false);
    let pieces: Vec<Vec<Coord<f64>>> = pieces
        .0
        .into_iter()
        .map(|p| align_with(dedup(p.0), line))
        .filter(|p| p.len() >= 2)
        .collect();
    merge_directed(pieces)
        .into_iter()
        .map(LineString::new)
        .collect()
}

fn inside(r: &Rect<f64>, c: Coord<f64>) -> bool {
    c.x >= r.min().x && c.x <= r.max().x && c.y >= r.min().y && c.y <= r.max().y
}

fn dedup(mut pts: Vec<Coord<f64>>) -> Vec<Coord<f64>> {
    pts.dedup_by(|a, b| (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
    pts
}

/// Reverses `piece` if its first segment runs against the segment of `source` it lies on.
fn align_with(mut piece: Vec<Coord<f64>>, source: &LineString<f64>) -> Vec<Coord<f64>> {
    if piece.len() < 2 {
        return piece;
    }
    let a = DVec2::new(piece[0].x, piece[0].y);
    let b = DVec2::new(piece[1].x, piece[1].y);
    let mid = (a + b) / 2.0;
    let dir = b - a;
    let best = source
        .lines()
        .map(|seg| {
            let s = DVec2::new(seg.start.x, seg.start.y);
            let e = DVec2::new(seg.end.x, seg.end.y);
            let d = e - s;
            let t = if d.length_squared() > 0.0 {
                ((mid - s).dot(d) / d.length_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            ((s + d * t).distance_squared(mid), d)
        })
        .min_by(|x, y| x.0.total_cmp(&y.0));
    if let Some((_, d)) = best
        && d.dot(dir) < 0.0
    {
        piece.reverse();
    }
    piece
}

/// Joins pieces whose end is another piece's start (like shapely's `linemerge` on pieces of one
/// directed ring or line).
fn merge_directed(mut pieces: Vec<Vec<Coord<f64>>>) -> Vec<Vec<Coord<f64>>> {
    let same = |a: Coord<f64>, b: Coord<f64>| (a.x - b.x).abs() < 1e-7 && (a.y - b.y).abs() < 1e-7;
    let mut merged = true;
    while merged && pieces.len() > 1 {
        merged = false;
        'outer: for i in 0..pieces.len() {
            for j in 0..pieces.len() {
                if i == j {
                    continue;
                }
                let (end_i, start_j) = (pieces[i][pieces[i].len() - 1], pieces[j][0]);
                let closed_j = same(pieces[j][0], pieces[j][pieces[j].len() - 1]);
                if same(end_i, start_j) && !closed_j {
                    let tail = pieces.remove(j);
                    let i = if j < i { i - 1 } else { i };
                    pieces[i].extend(tail.into_iter().skip(1));
                    merged = true;
                    break 'outer;
                }
            }
        }
    }
    pieces
}

fn push_element(out: &mut Vec<MapElement>, class: MapClass, line: LineString<f64>) {
    let pts = dedup(line.0);
    if pts.len() < 2 {
        return;
    }
    let first = pts[0];
    let last = pts[pts.len() - 1];
    let closed =
        pts.len() > 2 && (first.x - last.x).abs() < 1e-9 && (first.y - last.y).abs() < 1e-9;
    out.push(MapElement {
        class,
        points: pts.iter().map(|c| [c.x as f32, c.y as f32]).collect(),
        closed,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose;
    use momad_testkit::fixture::{self, MapBuilder, SceneSpec};

    /// A map expansion holding the fixture road of `scene`, plus extra records.
    fn map_of(build: impl FnOnce(&mut MapBuilder)) -> MapExpansion {
        let dir = tempfile::tempdir().unwrap();
        let mut b = MapBuilder::default();
        build(&mut b);
        let p = dir.path().join("m.json");
        std::fs::write(&p, serde_json::to_vec(&b.to_json()).unwrap()).unwrap();
        MapExpansion::read(&p, "m").unwrap()
    }

    /// lidar2global of an ego at `xy` heading `yaw`, lidar mounted at −90° yaw at the origin.
    fn lidar_at(xy: [f64; 2], yaw: f64) -> DAffine3 {
        pose([xy[0], xy[1], 0.0], fixture::q_yaw(yaw))
            * pose([0.0; 3], fixture::q_yaw(-std::f64::consts::FRAC_PI_2))
    }

    fn of(elems: &[MapElement], class: MapClass) -> Vec<&MapElement> {
        elems.iter().filter(|e| e.class == class).collect()
    }

    #[test]
    fn straight_road_gives_boundaries_dividers_and_a_closed_crossing() {
        let scene = SceneSpec::new("scene-0001", "boston-seaport", 1, 0.0, 0.0);
        let map = map_of(|b| b.road(&scene));
        // Ego at the road origin heading along it: lidar x = −v (right), lidar y = u (forward).
        let elems = vectorize(
            &map,
            &lidar_at(scene.start, scene.yaw0),
            &MapVectorConfig::default(),
        );

        let dividers = of(&elems, MapClass::Divider);
        assert_eq!(dividers.len(), 2);
        for (d, v) in dividers
            .iter()
            .zip([fixture::ROAD_DIVIDER_V, fixture::LANE_DIVIDER_V])
        {
            // full patch length, at lidar x = −v, running forward like the map line
            assert!(
                d.points.iter().all(|p| (p[0] as f64 + v).abs() < 1e-4),
                "{:?}",
                d.points
            );
            assert!(
                (d.points[0][1] + 30.0).abs() < 1e-4
                    && (d.points.last().unwrap()[1] - 30.0).abs() < 1e-4
            );
            assert!(!d.closed);
        }

        let bounds = of(&elems, MapClass::Boundary);
        assert_eq!(bounds.len(), 2, "{bounds:?}");
        let mut xs: Vec<f64> = bounds.iter().map(|b| b.points[0][0] as f64).collect();
        xs.sort_by(f64::total_cmp);
        assert!(
            (xs[0] + fixture::ROAD_HALF_WIDTH).abs() < 1e-4
                && (xs[1] - fixture::ROAD_HALF_WIDTH).abs() < 1e-4
        );
        for b in &bounds {
            let x = b.points[0][0];
            assert!(b.points.iter().all(|p| (p[0] - x).abs() < 1e-4));
            let (y0, y1) = (b.points[0][1] as f64, b.points.last().unwrap()[1] as f64);
            assert!(
                (y0.abs() - 29.8).abs() < 1e-4 && (y1.abs() - 29.8).abs() < 1e-4,
                "clipped to the shrunk patch"
            );
            // clockwise exterior: the right edge (x > 0) runs backwards (−y), the left forwards
            assert_eq!(x > 0.0, y1 < y0, "direction of {:?}", b.points);
        }

        let peds = of(&elems, MapClass::PedCrossing);
        assert_eq!(peds.len(), 1);
        let ring = &peds[0];
        assert!(ring.closed);
        assert_eq!(ring.points.len(), 5);
        let ys: Vec<f32> = ring.points.iter().map(|p| p[1]).collect();
        assert!(
            ys.iter()
                .all(|y| (*y - 25.0).abs() < 1e-4 || (*y - 29.0).abs() < 1e-4)
        );
        let ls = LineString::new(
            ring.points
                .iter()
                .map(|p| Coord {
                    x: p[0] as f64,
                    y: p[1] as f64,
                })
                .collect(),
        );
        assert!(ls.is_cw(), "exterior rings are clockwise");
    }

    #[test]
    fn crossing_cut_by_the_patch_is_closed_on_the_patch_edge() {
        let scene = SceneSpec::new("scene-0001", "boston-seaport", 1, 0.0, 0.0);
        let map = map_of(|b| b.road(&scene));
        // Ego at u = -3: the crossing (u 25..29) lies at y ∈ [28, 32] and is cut at the patch edge y = 30.
        let (c, s) = (scene.yaw0.pcos(), scene.yaw0.psin());
        let at = [scene.start[0] - 3.0 * c, scene.start[1] - 3.0 * s];
        let elems = vectorize(&map, &lidar_at(at, scene.yaw0), &MapVectorConfig::default());
        let peds = of(&elems, MapClass::PedCrossing);
        assert_eq!(peds.len(), 1);
        assert!(peds[0].closed);
        let max_y = peds[0].points.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
        assert!((max_y - 30.0).abs() < 1e-4, "{max_y}");
        // the boundaries now end at y = 29.8 in front and y = -29.8 behind
        assert_eq!(of(&elems, MapClass::Boundary).len(), 2);
    }

    #[test]
    fn far_away_map_gives_nothing_and_union_merges_touching_pieces() {
        let scene = SceneSpec::new("scene-0001", "boston-seaport", 1, 0.0, 0.0);
        let map = map_of(|b| b.road(&scene));
        assert!(
            vectorize(
                &map,
                &lidar_at([900.0, 900.0], 0.0),
                &MapVectorConfig::default()
            )
            .is_empty()
        );

        // Two adjacent squares (a road segment and a lane sharing an edge) union into one ring,
        // fully inside the shrunk patch: one closed boundary with 5 points (4 corners + closure).
        let map = map_of(|b| {
            b.polygon_record(
                "road_segment",
                &[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]],
            );
            b.polygon_record("lane", &[[4.0, 0.0], [8.0, 0.0], [8.0, 4.0], [4.0, 4.0]]);
        });
        let elems = vectorize(
            &map,
            &lidar_at([4.0, 2.0], std::f64::consts::FRAC_PI_2),
            &MapVectorConfig::default(),
        );
        let b = of(&elems, MapClass::Boundary);
        assert_eq!(b.len(), 1);
        assert!(b[0].closed);
        assert_eq!(b[0].points.len(), 5, "{:?}", b[0].points);
    }

    #[test]
    fn ring_with_start_inside_is_merged_into_one_piece() {
        // A ring whose first vertex is inside the clip box: the clipper splits it there; the merge
        // must rejoin it into a single open polyline.
        let ring = LineString::new(vec![
            Coord { x: 0.0, y: 0.0 },
            Coord { x: 20.0, y: 0.0 },
            Coord { x: 20.0, y: 5.0 },
            Coord { x: 0.0, y: 5.0 },
            Coord { x: 0.0, y: 0.0 },
        ]);
        let clip = Rect::new(Coord { x: -1.0, y: -1.0 }, Coord { x: 10.0, y: 10.0 });
        let pieces = clip_line(&ring, &clip);
        assert_eq!(pieces.len(), 1, "{pieces:?}");
        let p = &pieces[0].0;
        assert_eq!(p.first().copied(), Some(Coord { x: 10.0, y: 5.0 }));
        assert_eq!(p.last().copied(), Some(Coord { x: 10.0, y: 0.0 }));
        assert_eq!(p.len(), 4);
    }
}
