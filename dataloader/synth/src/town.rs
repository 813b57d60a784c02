//! The procedural town of one location: a jittered grid of junctions joined by two-way roads
//! (straight, C- and S-curved), 4-way and T intersections and plain bends; lanes, lane connectors
//! with their conflicts, traffic lights or all-way stops, stop lines, zebra crossings, sidewalks,
//! a pedestrian network, and buildings behind the sidewalks. Every shape is built from
//! [`ArcPath`]s, so the map expansion, the simulation, the ground raster and the renderer all use
//! the same geometry.

use glam::{DVec2, DVec3};
use momad_dataloader::portable_math::PortableMath;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::arc_path::{ArcPath, Pose2};
use super::error::SynthError;
use super::obb::Obb;
use super::polyline::{Polyline, line_intersection, quad_bezier};
use super::raster::{GroundRaster, Material};
use super::seed::stream;
use super::signal::SignalPlan;
use momad_dataloader::geometry::wrap_angle;

/// Lane width (m).
pub const LANE_WIDTH: f64 = 3.5;
/// Sidewalk width (m).
pub const SIDEWALK_WIDTH: f64 = 3.5;
/// Distance from a junction's arm end to the near edge of its zebra crossing (m).
pub const CROSSING_OFFSET: f64 = 1.0;
/// Depth of a zebra crossing along the road (m).
pub const CROSSING_DEPTH: f64 = 4.0;
/// Gap between a stop line and the zebra crossing behind it (m).
pub const STOP_LINE_GAP: f64 = 1.0;
/// Depth of a painted stop line (m).
pub const STOP_LINE_DEPTH: f64 = 0.4;
/// Width of a parking shoulder (m).
pub const SHOULDER_WIDTH: f64 = 2.5;
/// Lateral distance of a pedestrian-network node from the sidewalk's kerb (its centreline).
const PED_LINE: f64 = SIDEWALK_WIDTH / 2.0;
/// Minimum centreline distance for two lane connectors to be free of conflict (m).
const CONFLICT_DISTANCE: f64 = 3.6;

/// Turn of a movement through a junction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// Straight on (also every movement through a plain bend).
    Straight,
    /// Left turn.
    Left,
    /// Right turn.
    Right,
}

/// How a junction is controlled.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// A bend between two roads: no control.
    None,
    /// Fixed-time traffic lights.
    Signal(SignalPlan),
    /// All-way stop: stop at the line, go in arrival order when clear.
    AllWayStop,
}

/// One arm of a junction: where a road leaves it.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// The road.
    pub road: usize,
    /// Whether the road starts (its reference line begins) at this junction.
    pub road_start: bool,
    /// Outward unit direction.
    pub dir: DVec2,
    /// Angle of `dir` (rad).
    pub angle: f64,
    /// The zebra crossing across this arm, if any.
    pub crossing: Option<usize>,
    /// The stop line of the arm's incoming lanes, if any.
    pub stop_line: Option<usize>,
}

/// A node of the road graph: a 3- or 4-way intersection or a 2-arm bend.
#[derive(Debug, Clone, PartialEq)]
pub struct Junction {
    /// Centre (global, m).
    pub center: DVec2,
    /// Distance from the centre to the arm ends (m).
    pub radius: f64,
    /// Arms in counter-clockwise order.
    pub arms: Vec<Arm>,
    /// Boundary polygon (counter-clockwise).
    pub polygon: Vec<DVec2>,
    /// The kerb curves between consecutive arms.
    pub kerbs: Vec<Vec<DVec2>>,
    /// Corner sidewalk polygons between consecutive arms.
    pub corner_walkways: Vec<Vec<DVec2>>,
    /// `true` for 3- and 4-way intersections, `false` for bends.
    pub is_intersection: bool,
    /// Control.
    pub control: Control,
    /// The lanes through the junction (connectors).
    pub connectors: Vec<usize>,
}

/// A two-way road between two junctions.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// Junction at the start and at the end of the reference line.
    pub junctions: [usize; 2],
    /// Arm index at each of those junctions.
    pub arms: [usize; 2],
    /// Centre (reference) line from the start junction's arm end to the end junction's.
    pub reference: ArcPath,
    /// Lanes per direction.
    pub lanes_per_dir: usize,
    /// Shoulder width on each side (m, 0 or [`SHOULDER_WIDTH`]).
    pub shoulder: f64,
    /// Half width kerb to kerb (m).
    pub half_width: f64,
    /// Speed limit (m/s).
    pub speed_limit: f64,
    /// Lane ids per direction (0: along the reference, 1: against it), inner lane first.
    pub lanes: [Vec<usize>; 2],
    /// Whether the shoulder on the kerb side of each direction has parked cars.
    pub parking: [bool; 2],
    /// Zebra crossings on this road.
    pub crossings: Vec<usize>,
}

impl Road {
    /// The reference line in the travel direction of `dir`.
    pub fn travel_reference(&self, dir: usize) -> ArcPath {
        if dir == 0 {
            self.reference.clone()
        } else {
            self.reference.reversed()
        }
    }

    /// Arc length along the travel reference of `dir` of the point at `s_ref` on the reference.
    pub fn travel_s(&self, dir: usize, s_ref: f64) -> f64 {
        if dir == 0 {
            s_ref
        } else {
            self.reference.length() - s_ref
        }
    }
}

/// What a lane belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    /// A lane of a road.
    Road {
        /// Road id.
        road: usize,
        /// Direction (0 along the reference).
        dir: usize,
        /// Index from the centre (0 = inner).
        index: usize,
    },
    /// A lane through a junction.
    Connector {
        /// Junction id.
        junction: usize,
        /// Incoming road lane.
        from: usize,
        /// Outgoing road lane.
        to: usize,
        /// Movement.
        turn: Turn,
    },
}

/// Where vehicles of a lane must stop for a junction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopPoint {
    /// Arc length of the stop position (a vehicle's front) on the lane.
    pub s: f64,
    /// Junction.
    pub junction: usize,
    /// Arm of the junction the lane arrives on.
    pub arm: usize,
}

/// A zebra crossing traversed by a lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneCrossing {
    /// Crossing id.
    pub crossing: usize,
    /// Lane arc length where the zebra starts.
    pub s0: f64,
    /// Lane arc length where it ends.
    pub s1: f64,
}

/// A drivable lane (road lane or junction connector).
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    /// What it belongs to.
    pub kind: LaneKind,
    /// Centreline in the travel direction.
    pub center: ArcPath,
    /// Speed limit (m/s).
    pub speed_limit: f64,
    /// Successor lanes.
    pub next: Vec<usize>,
    /// Predecessor lanes.
    pub prev: Vec<usize>,
    /// Stop position before the junction at the lane's end.
    pub stop: Option<StopPoint>,
    /// Zebra crossings along the lane.
    pub crossings: Vec<LaneCrossing>,
    /// Connectors of the same junction whose paths conflict with this one.
    pub conflicts: Vec<usize>,
    /// Connectors that leave the same incoming lane.
    pub siblings: Vec<usize>,
}

impl Lane {
    /// The connector's movement (road lanes: straight).
    pub fn turn(&self) -> Turn {
        match self.kind {
            LaneKind::Connector { turn, .. } => turn,
            LaneKind::Road { .. } => Turn::Straight,
        }
    }

    /// The junction of a connector.
    pub fn junction(&self) -> Option<usize> {
        match self.kind {
            LaneKind::Connector { junction, .. } => Some(junction),
            LaneKind::Road { .. } => None,
        }
    }
}

/// A zebra crossing.
#[derive(Debug, Clone, PartialEq)]
pub struct Crossing {
    /// Corners (counter-clockwise).
    pub polygon: [DVec2; 4],
    /// Road it crosses.
    pub road: usize,
    /// Reference arc length of its near and far edges.
    pub s_ref: [f64; 2],
    /// `(junction, arm)` for crossings at an intersection arm.
    pub junction_arm: Option<(usize, usize)>,
    /// Pedestrian-network edge that walks across it.
    pub ped_edge: usize,
}

/// Kind of a painted stop line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopLineKind {
    /// At a signalised approach.
    TrafficLight,
    /// At an all-way stop.
    StopSign,
    /// Before a mid-block zebra crossing.
    PedCrossing,
}

/// A painted stop line across the lanes of one direction.
#[derive(Debug, Clone, PartialEq)]
pub struct StopLine {
    /// Corners.
    pub polygon: [DVec2; 4],
    /// Road and direction.
    pub road: usize,
    /// Direction of the lanes it stops.
    pub dir: usize,
    /// Kind.
    pub kind: StopLineKind,
    /// The crossing it protects.
    pub crossing: Option<usize>,
    /// `(junction, arm)` for stop lines at intersections.
    pub junction_arm: Option<(usize, usize)>,
}

/// A node of the pedestrian network.
#[derive(Debug, Clone, PartialEq)]
pub struct PedNode {
    /// Position.
    pub pos: DVec2,
    /// Incident edges.
    pub edges: Vec<usize>,
}

/// What a pedestrian edge runs along.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PedEdgeKind {
    /// Along a road's sidewalk (`side` +1: left of the reference, −1: right).
    Sidewalk {
        /// Road.
        road: usize,
        /// Side.
        side: i8,
    },
    /// Around a junction corner.
    Corner,
    /// Over a zebra crossing.
    Crossing(usize),
}

/// An edge of the pedestrian network.
#[derive(Debug, Clone, PartialEq)]
pub struct PedEdge {
    /// Path from `nodes[0]` to `nodes[1]`.
    pub path: Polyline,
    /// End nodes.
    pub nodes: [usize; 2],
    /// Kind.
    pub kind: PedEdgeKind,
}

/// A building: a box with a facade style.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Building {
    /// Geometry.
    pub obb: Obb,
    /// Facade style index.
    pub style: u8,
}

/// A tree: a trunk and a canopy above head height (scenery: seen and hit, never annotated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tree {
    /// Trunk.
    pub trunk: Obb,
    /// Canopy (its bottom is above every pedestrian and cyclist).
    pub canopy: Obb,
    /// Foliage shade index.
    pub shade: u8,
}

/// A complete town.
#[derive(Debug, Clone)]
pub struct Town {
    /// Location name.
    pub location: String,
    /// Junctions.
    pub junctions: Vec<Junction>,
    /// Roads.
    pub roads: Vec<Road>,
    /// Lanes and connectors.
    pub lanes: Vec<Lane>,
    /// Zebra crossings.
    pub crossings: Vec<Crossing>,
    /// Stop lines.
    pub stop_lines: Vec<StopLine>,
    /// Sidewalk polygons along roads (`(road, side)` with side +1 left of the reference, −1 right).
    pub sidewalks: Vec<((usize, i8), Vec<DVec2>)>,
    /// Pedestrian-network nodes.
    pub ped_nodes: Vec<PedNode>,
    /// Pedestrian-network edges.
    pub ped_edges: Vec<PedEdge>,
    /// Buildings.
    pub buildings: Vec<Building>,
    /// Trees along sidewalks and on the grass.
    pub trees: Vec<Tree>,
    /// Ground materials.
    pub raster: GroundRaster,
    /// Whether centre lines are yellow (Boston) instead of white.
    pub yellow_centre: bool,
}

struct GraphEdge {
    a: usize,
    b: usize,
    bend: [f64; 2],
}

struct RoadPlan {
    lanes_per_dir: usize,
    shoulder: f64,
    speed_limit: f64,
    parking: [bool; 2],
}

fn turn_of(in_heading: f64, out_dir: DVec2) -> Turn {
    let phi = wrap_angle(out_dir.y.patan2(out_dir.x) - in_heading);
    if phi > std::f64::consts::FRAC_PI_4 {
        Turn::Left
    } else if phi < -std::f64::consts::FRAC_PI_4 {
        Turn::Right
    } else {
        Turn::Straight
    }
}

fn rot(v: DVec2, a: f64) -> DVec2 {
    let (s, c) = a.psin_cos();
    DVec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

fn perp(v: DVec2) -> DVec2 {
    DVec2::new(-v.y, v.x)
}

/// A smooth curve from `p` (heading into the corner along `-u`) to `q` (leaving along `v`): a
/// quadratic Bézier whose control point is where the two lines meet, or a straight line when they
/// are nearly parallel.
fn corner_curve(p: DVec2, u: DVec2, q: DVec2, v: DVec2) -> Vec<DVec2> {
    if let Some((t, s)) = line_intersection(p, -u, q, -v)
        && t > 0.0
        && s > 0.0
        && u.perp_dot(v).abs() > 0.25
    {
        return quad_bezier(p, p - u * t, q, 14);
    }
    vec![p, q]
}

fn connected(n: usize, edges: &[GraphEdge], skip: usize) -> bool {
    let mut seen = vec![false; n];
    let mut stack = vec![0usize];
    seen[0] = true;
    while let Some(v) = stack.pop() {
        for (i, e) in edges.iter().enumerate() {
            if i == skip {
                continue;
            }
            let w = if e.a == v {
                e.b
            } else if e.b == v {
                e.a
            } else {
                continue;
            };
            if !seen[w] {
                seen[w] = true;
                stack.push(w);
            }
        }
    }
    seen.into_iter().all(|s| s)
}

fn shuffle<T>(v: &mut [T], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// The road graph: junction centres on a jittered grid, its edges with some removed (T
/// junctions) while the graph stays connected, C- or S-shaped bends on long edges, and each road's
/// plan (lanes, shoulder, speed limit, parking).
fn road_graph(rng: &mut ChaCha8Rng) -> (Vec<DVec2>, Vec<GraphEdge>, Vec<RoadPlan>) {
    let nx: usize = rng.random_range(4..=5);
    let ny: usize = rng.random_range(3..=4);
    let centers = grid_nodes(nx, ny, rng);
    let edges = thin_edges(grid_edges(nx, ny), &centers, rng);
    let edges = bend_edges(edges, &centers, rng);
    let plans: Vec<RoadPlan> = edges.iter().map(|_| road_plan(rng)).collect();
    (centers, edges, plans)
}

/// The `nx × ny` grid of junction centres over a 360 m square, each jittered by up to 8 % of
/// the spacing.
fn grid_nodes(nx: usize, ny: usize, rng: &mut ChaCha8Rng) -> Vec<DVec2> {
    let span = 360.0;
    let (sx, sy) = (span / (nx - 1) as f64, span / (ny - 1) as f64);
    let origin = DVec2::new(70.0, 70.0);
    let mut centers = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let jit = DVec2::new(
                rng.random_range(-0.08..0.08) * sx,
                rng.random_range(-0.08..0.08) * sy,
            );
            centers.push(origin + DVec2::new(i as f64 * sx, j as f64 * sy) + jit);
        }
    }
    centers
}

/// Every edge of the grid (right and up neighbours), straight.
fn grid_edges(nx: usize, ny: usize) -> Vec<GraphEdge> {
    let mut edges = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let v = j * nx + i;
            if i + 1 < nx {
                edges.push(GraphEdge {
                    a: v,
                    b: v + 1,
                    bend: [0.0; 2],
                });
            }
            if j + 1 < ny {
                edges.push(GraphEdge {
                    a: v,
                    b: v + nx,
                    bend: [0.0; 2],
                });
            }
        }
    }
    edges
}

/// Removes edges in random order (each with probability 0.22) where both ends keep at least two
/// edges (no dead end or plain bend is made) and the graph stays connected.
fn thin_edges(edges: Vec<GraphEdge>, centers: &[DVec2], rng: &mut ChaCha8Rng) -> Vec<GraphEdge> {
    let mut order: Vec<usize> = (0..edges.len()).collect();
    shuffle(&mut order, rng);
    let mut removed = vec![false; edges.len()];
    for &e in &order {
        if !rng.random_bool(0.22) {
            continue;
        }
        let deg = |v: usize, removed: &[bool]| {
            edges
                .iter()
                .enumerate()
                .filter(|(i, g)| !removed[*i] && (g.a == v || g.b == v))
                .count()
        };
        if deg(edges[e].a, &removed) < 3 || deg(edges[e].b, &removed) < 3 {
            continue;
        }
        let live: Vec<GraphEdge> = edges
            .iter()
            .enumerate()
            .filter(|(i, _)| !removed[*i] && *i != e)
            .map(|(_, g)| GraphEdge {
                a: g.a,
                b: g.b,
                bend: g.bend,
            })
            .collect();
        if connected(centers.len(), &live, usize::MAX) {
            removed[e] = true;
        }
    }
    edges
        .into_iter()
        .enumerate()
        .filter(|(i, _)| !removed[*i])
        .map(|(_, g)| g)
        .collect()
}

/// Curved roads: a C (symmetric) or S bend on some edges longer than 85 m.
fn bend_edges(
    mut edges: Vec<GraphEdge>,
    centers: &[DVec2],
    rng: &mut ChaCha8Rng,
) -> Vec<GraphEdge> {
    for e in edges.iter_mut() {
        let len = centers[e.a].distance(centers[e.b]);
        if len > 85.0 && rng.random_bool(0.32) {
            let beta = rng.random_range(0.14..0.27) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let s_shape = rng.random_bool(0.4);
            e.bend = [beta, if s_shape { beta } else { -beta }];
        }
    }
    edges
}

/// One road's plan: lanes per direction, shoulder, speed limit and kerbside parking.
fn road_plan(rng: &mut ChaCha8Rng) -> RoadPlan {
    let lanes_per_dir = if rng.random_bool(0.35) { 2 } else { 1 };
    let shoulder = if rng.random_bool(0.55) {
        SHOULDER_WIDTH
    } else {
        0.0
    };
    let r: f64 = rng.random();
    let speed_limit = if r < 0.2 {
        8.33
    } else if r < 0.65 {
        11.11
    } else {
        13.89
    };
    let parking = [
        shoulder > 0.0 && rng.random_bool(0.75),
        shoulder > 0.0 && rng.random_bool(0.75),
    ];
    RoadPlan {
        lanes_per_dir,
        shoulder,
        speed_limit,
        parking,
    }
}

/// The arms of every junction (sorted by angle), its radius and every road's reference line;
/// bends that leave arms too close or a road too short or too curved are straightened and the
/// fit repeated.
///
/// # Errors
/// A message naming the junction or road when no fit is found.
#[allow(clippy::type_complexity)]
fn fit_junctions(
    centers: &[DVec2],
    edges: &mut [GraphEdge],
    plans: &[RoadPlan],
) -> Result<(Vec<Vec<Arm>>, Vec<f64>, Vec<ArcPath>), String> {
    let mut iteration = 0;
    loop {
        iteration += 1;
        if iteration > 12 {
            return Err("road layout did not converge".into());
        }
        let junction_arms = junction_arms(centers, edges);
        if straighten_close_arms(&junction_arms, edges)? {
            continue;
        }
        let radii = junction_radii(&junction_arms, plans)?;
        let (references, bad) = road_references(centers, edges, plans, &junction_arms, &radii)?;
        if bad.is_empty() {
            return Ok((junction_arms, radii, references));
        }
        for ri in bad {
            if edges[ri].bend == [0.0, 0.0] {
                return Err(format!(
                    "road {ri} too short or too curved even when straight"
                ));
            }
            edges[ri].bend = [0.0, 0.0];
        }
    }
}

/// Half the carriageway of road `r`: its lanes and shoulder (m).
fn road_half_width(plans: &[RoadPlan], r: usize) -> f64 {
    plans[r].lanes_per_dir as f64 * LANE_WIDTH + plans[r].shoulder
}

/// The arms of every junction, one per road end (its direction bent by the road's bend), sorted
/// by angle.
fn junction_arms(centers: &[DVec2], edges: &[GraphEdge]) -> Vec<Vec<Arm>> {
    let mut junction_arms = vec![Vec::new(); centers.len()];
    for (ri, e) in edges.iter().enumerate() {
        for (end, (v, w)) in [(e.a, e.b), (e.b, e.a)].into_iter().enumerate() {
            let base = (centers[w] - centers[v]).normalize();
            let dir = rot(base, e.bend[end]);
            junction_arms[v].push(Arm {
                road: ri,
                road_start: end == 0,
                dir,
                angle: dir.y.patan2(dir.x),
                crossing: None,
                stop_line: None,
            });
        }
    }
    for arms in junction_arms.iter_mut() {
        arms.sort_by(|a, b| a.angle.total_cmp(&b.angle));
    }
    junction_arms
}

/// Arms closer than ~60° are not allowed: straightens the bends at such a junction. Returns
/// whether a bend changed (the fit is then repeated).
///
/// # Errors
/// A junction whose close arms are both straight already.
fn straighten_close_arms(
    junction_arms: &[Vec<Arm>],
    edges: &mut [GraphEdge],
) -> Result<bool, String> {
    let mut changed = false;
    for (v, arms) in junction_arms.iter().enumerate() {
        let n = arms.len();
        for i in 0..n {
            let gap = (arms[(i + 1) % n].angle - arms[i].angle).rem_euclid(std::f64::consts::TAU);
            let gap = if n == 1 { std::f64::consts::TAU } else { gap };
            if gap < 1.05 {
                for r in [arms[i].road, arms[(i + 1) % n].road] {
                    if edges[r].bend != [0.0, 0.0] {
                        edges[r].bend = [0.0, 0.0];
                        changed = true;
                    }
                }
                if !changed {
                    return Err(format!("junction {v} has arms {gap:.2} rad apart"));
                }
            }
        }
    }
    Ok(changed)
}

/// Each junction's radius: enough for its widest arm, and for the outer sidewalk edges of
/// neighbouring arms to meet inside it.
///
/// # Errors
/// A junction that would need more than 34 m.
fn junction_radii(junction_arms: &[Vec<Arm>], plans: &[RoadPlan]) -> Result<Vec<f64>, String> {
    let hw = |r: usize| road_half_width(plans, r);
    let mut radii = vec![0.0; junction_arms.len()];
    for (v, arms) in junction_arms.iter().enumerate() {
        let n = arms.len();
        let mut r = arms.iter().map(|a| hw(a.road)).fold(0.0, f64::max) + 4.0;
        for i in 0..n {
            let (a, b) = (&arms[i], &arms[(i + 1) % n]);
            let gap = (b.angle - a.angle).rem_euclid(std::f64::consts::TAU);
            if gap >= std::f64::consts::PI - 0.2 {
                continue;
            }
            // Where the outer sidewalk edges of the two arms meet, measured along each arm.
            let (da, db) = (hw(a.road) + SIDEWALK_WIDTH, hw(b.road) + SIDEWALK_WIDTH);
            if let Some((t, s)) =
                line_intersection(perp(a.dir) * da, a.dir, -perp(b.dir) * db, b.dir)
            {
                r = r.max(t + 4.0).max(s + 4.0);
            }
        }
        if r > 34.0 {
            return Err(format!("junction {v} needs radius {r:.1} m"));
        }
        radii[v] = r;
    }
    Ok(radii)
}

/// Every road's reference line, a biarc between its two junction edges; returns the roads
/// whose biarc is too short or too curved (given a placeholder) for straightening.
///
/// # Errors
/// A road that lost one of its arms.
fn road_references(
    centers: &[DVec2],
    edges: &[GraphEdge],
    plans: &[RoadPlan],
    junction_arms: &[Vec<Arm>],
    radii: &[f64],
) -> Result<(Vec<ArcPath>, Vec<usize>), String> {
    let mut references = Vec::with_capacity(edges.len());
    let mut bad = Vec::new();
    for (ri, e) in edges.iter().enumerate() {
        let arm_a = junction_arms[e.a]
            .iter()
            .find(|a| a.road == ri && a.road_start)
            .map(|a| a.dir);
        let arm_b = junction_arms[e.b]
            .iter()
            .find(|a| a.road == ri && !a.road_start)
            .map(|a| a.dir);
        let (Some(ua), Some(ub)) = (arm_a, arm_b) else {
            return Err(format!("road {ri} lost an arm"));
        };
        let p0 = Pose2::new(centers[e.a] + ua * radii[e.a], ua.y.patan2(ua.x));
        let p1 = Pose2::new(centers[e.b] + ub * radii[e.b], (-ub).y.patan2(-ub.x));
        let reach = road_half_width(plans, ri) + SIDEWALK_WIDTH + 26.0;
        match ArcPath::biarc(p0, p1) {
            Some(p) if p.max_curvature() * reach < 0.8 && p.length() > 30.0 => references.push(p),
            _ => {
                bad.push(ri);
                references.push(ArcPath::straight(p0, 1.0));
            }
        }
    }
    Ok((references, bad))
}

/// The pedestrian graph being built, with the node of every (junction, arm, side) and of every
/// mid-block crossing end (keyed `(usize::MAX − road, k, side)`).
struct PedGraph {
    nodes: Vec<PedNode>,
    edges: Vec<PedEdge>,
    /// Node per (junction, arm, side): side +1 = left of the outward arm direction.
    arm_node: std::collections::BTreeMap<(usize, usize, i8), usize>,
}

impl PedGraph {
    /// Adds an edge along `pts` between nodes `a` and `b`; returns its index.
    fn add_edge(&mut self, a: usize, b: usize, pts: Vec<DVec2>, kind: PedEdgeKind) -> usize {
        let id = self.edges.len();
        self.edges.push(PedEdge {
            path: Polyline::new(pts),
            nodes: [a, b],
            kind,
        });
        self.nodes[a].edges.push(id);
        self.nodes[b].edges.push(id);
        id
    }
}

/// The sidewalks (one band per road side) and the pedestrian network: a node where each sidewalk
/// meets a junction arm or a mid-block crossing, sidewalk edges between them, corner edges round
/// each junction and an edge over every crossing (recorded as the crossing's `ped_edge`).
///
/// # Errors
/// A message when an offset fails or a crossing has no nodes.
#[allow(clippy::type_complexity)]
fn pedestrian_network(
    junctions: &[Junction],
    roads: &[Road],
    mid_crossings: &[(usize, f64)],
    crossings: &mut [Crossing],
) -> Result<(Vec<((usize, i8), Vec<DVec2>)>, Vec<PedNode>, Vec<PedEdge>), String> {
    let mut g = PedGraph {
        nodes: Vec::new(),
        edges: Vec::new(),
        arm_node: std::collections::BTreeMap::new(),
    };
    arm_nodes(&mut g, junctions, roads);
    let sidewalks = sidewalk_edges(&mut g, roads, mid_crossings)?;
    junction_edges(&mut g, junctions, roads, crossings);
    mid_block_edges(&mut g, roads, crossings)?;
    Ok((sidewalks, g.nodes, g.edges))
}

/// A node on each side of every junction arm, just beyond its crossing.
fn arm_nodes(g: &mut PedGraph, junctions: &[Junction], roads: &[Road]) {
    let node_s = CROSSING_OFFSET + CROSSING_DEPTH / 2.0;
    for (ji, j) in junctions.iter().enumerate() {
        for (ai, a) in j.arms.iter().enumerate() {
            let road = &roads[a.road];
            let len = road.reference.length();
            let s = if a.road_start { node_s } else { len - node_s };
            let pose = road.reference.at(s);
            for side in [1i8, -1] {
                // Left of the outward direction is left of the reference only at the road start.
                let ref_side = if a.road_start { side } else { -side };
                let pos = pose
                    .shifted(f64::from(ref_side) * (road.half_width + PED_LINE))
                    .pos();
                g.arm_node.insert((ji, ai, side), g.nodes.len());
                g.nodes.push(PedNode {
                    pos,
                    edges: Vec::new(),
                });
            }
        }
    }
}

/// The sidewalk bands and the sidewalk edges of every road side, cut at its mid-block
/// crossings (each cut a new node).
#[allow(clippy::type_complexity)]
fn sidewalk_edges(
    g: &mut PedGraph,
    roads: &[Road],
    mid_crossings: &[(usize, f64)],
) -> Result<Vec<((usize, i8), Vec<DVec2>)>, String> {
    let node_s = CROSSING_OFFSET + CROSSING_DEPTH / 2.0;
    let mut sidewalks = Vec::new();
    for (ri, road) in roads.iter().enumerate() {
        let len = road.reference.length();
        for side in [1i8, -1] {
            let d = f64::from(side) * road.half_width;
            let band = if side > 0 {
                road.reference
                    .band(d, d + f64::from(side) * SIDEWALK_WIDTH, 2.0)
            } else {
                road.reference
                    .band(d + f64::from(side) * SIDEWALK_WIDTH, d, 2.0)
            };
            sidewalks.push(((ri, side), band.ok_or("sidewalk offset failed")?));
            let line = road
                .reference
                .offset(f64::from(side) * (road.half_width + PED_LINE))
                .ok_or("ped offset failed")?;
            // Start node: arm at the road start, side = ref side. End node: arm at the road end, mirrored side.
            let start = g
                .arm_node
                .get(&(road.junctions[0], road.arms[0], side))
                .copied()
                .ok_or("missing ped node")?;
            let end = g
                .arm_node
                .get(&(road.junctions[1], road.arms[1], -side))
                .copied()
                .ok_or("missing ped node")?;
            let mut cuts: Vec<f64> = mid_crossings
                .iter()
                .filter(|(r, _)| *r == ri)
                .map(|(_, s)| *s)
                .collect();
            cuts.sort_by(f64::total_cmp);
            let mut prev_node = start;
            let mut prev_s = node_s;
            for (k, &sc) in cuts.iter().enumerate() {
                let node = g.nodes.len();
                g.nodes.push(PedNode {
                    pos: road
                        .reference
                        .at(sc)
                        .shifted(f64::from(side) * (road.half_width + PED_LINE))
                        .pos(),
                    edges: Vec::new(),
                });
                g.arm_node.insert((usize::MAX - ri, k, side), node);
                let pts = sample_between(
                    &line,
                    &road.reference,
                    prev_s,
                    sc,
                    f64::from(side) * (road.half_width + PED_LINE),
                );
                g.add_edge(
                    prev_node,
                    node,
                    pts,
                    PedEdgeKind::Sidewalk { road: ri, side },
                );
                prev_node = node;
                prev_s = sc;
            }
            let pts = sample_between(
                &line,
                &road.reference,
                prev_s,
                len - node_s,
                f64::from(side) * (road.half_width + PED_LINE),
            );
            g.add_edge(
                prev_node,
                end,
                pts,
                PedEdgeKind::Sidewalk { road: ri, side },
            );
        }
    }
    Ok(sidewalks)
}

/// The corner edges round every junction and an edge over each arm's crossing.
fn junction_edges(
    g: &mut PedGraph,
    junctions: &[Junction],
    roads: &[Road],
    crossings: &mut [Crossing],
) {
    for (ji, j) in junctions.iter().enumerate() {
        let n = j.arms.len();
        for i in 0..n {
            let (a, b) = (&j.arms[i], &j.arms[(i + 1) % n]);
            let (hwa, hwb) = (
                roads[a.road].half_width + PED_LINE,
                roads[b.road].half_width + PED_LINE,
            );
            let pa = j.center + a.dir * j.radius + perp(a.dir) * hwa;
            let pb = j.center + b.dir * j.radius - perp(b.dir) * hwb;
            let na = g.arm_node[&(ji, i, 1)];
            let nb = g.arm_node[&(ji, (i + 1) % n, -1)];
            let mut pts = vec![g.nodes[na].pos];
            pts.extend(corner_curve(pa, a.dir, pb, b.dir));
            pts.push(g.nodes[nb].pos);
            g.add_edge(na, nb, pts, PedEdgeKind::Corner);
        }
        for (ai, a) in j.arms.iter().enumerate() {
            if let Some(c) = a.crossing {
                let (na, nb) = (g.arm_node[&(ji, ai, -1)], g.arm_node[&(ji, ai, 1)]);
                let pts = vec![g.nodes[na].pos, g.nodes[nb].pos];
                let e = g.add_edge(na, nb, pts, PedEdgeKind::Crossing(c));
                crossings[c].ped_edge = e;
            }
        }
    }
}

/// An edge over every mid-block crossing between the nodes its cut made.
fn mid_block_edges(
    g: &mut PedGraph,
    roads: &[Road],
    crossings: &mut [Crossing],
) -> Result<(), String> {
    for (ri, road) in roads.iter().enumerate() {
        let mut cuts: Vec<(f64, usize)> = road
            .crossings
            .iter()
            .filter(|&&c| crossings[c].junction_arm.is_none())
            .map(|&c| (crossings[c].s_ref[0] + CROSSING_DEPTH / 2.0, c))
            .collect();
        cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (k, (_, c)) in cuts.iter().enumerate() {
            let (Some(&nr), Some(&nl)) = (
                g.arm_node.get(&(usize::MAX - ri, k, -1)),
                g.arm_node.get(&(usize::MAX - ri, k, 1)),
            ) else {
                return Err("mid-block crossing without nodes".into());
            };
            let pts = vec![g.nodes[nr].pos, g.nodes[nl].pos];
            let e = g.add_edge(nr, nl, pts, PedEdgeKind::Crossing(*c));
            crossings[*c].ped_edge = e;
        }
    }
    Ok(())
}

/// The roads of the graph and their lanes (`lanes_per_dir` per direction, offset from each
/// road's travel reference).
fn roads_and_lanes(
    edges: &[GraphEdge],
    plans: &[RoadPlan],
    junction_arms: &[Vec<Arm>],
    references: &[ArcPath],
) -> Result<(Vec<Road>, Vec<Lane>), String> {
    let mut roads = Vec::new();
    let mut lanes: Vec<Lane> = Vec::new();
    for (ri, e) in edges.iter().enumerate() {
        let p = &plans[ri];
        let arm_a = junction_arms[e.a]
            .iter()
            .position(|a| a.road == ri && a.road_start)
            .unwrap_or(0);
        let arm_b = junction_arms[e.b]
            .iter()
            .position(|a| a.road == ri && !a.road_start)
            .unwrap_or(0);
        let mut road = Road {
            junctions: [e.a, e.b],
            arms: [arm_a, arm_b],
            reference: references[ri].clone(),
            lanes_per_dir: p.lanes_per_dir,
            shoulder: p.shoulder,
            half_width: p.lanes_per_dir as f64 * LANE_WIDTH + p.shoulder,
            speed_limit: p.speed_limit,
            lanes: [Vec::new(), Vec::new()],
            parking: p.parking,
            crossings: Vec::new(),
        };
        for dir in 0..2 {
            let travel = road.travel_reference(dir);
            for k in 0..p.lanes_per_dir {
                let center = travel
                    .offset(-(k as f64 + 0.5) * LANE_WIDTH)
                    .ok_or("lane offset failed")?;
                road.lanes[dir].push(lanes.len());
                lanes.push(Lane {
                    kind: LaneKind::Road {
                        road: ri,
                        dir,
                        index: k,
                    },
                    center,
                    speed_limit: p.speed_limit,
                    next: Vec::new(),
                    prev: Vec::new(),
                    stop: None,
                    crossings: Vec::new(),
                    conflicts: Vec::new(),
                    siblings: Vec::new(),
                });
            }
        }
        roads.push(road);
    }
    Ok((roads, lanes))
}

/// The junctions, each with its control: none where fewer than three arms meet, else traffic
/// signals (70 %: opposite arms share a phase; at a T the pair closest to opposite, the stem
/// alone) or an all-way stop.
fn junction_control(
    junction_arms: &[Vec<Arm>],
    centers: &[DVec2],
    radii: &[f64],
    rng: &mut ChaCha8Rng,
) -> Vec<Junction> {
    let mut junctions: Vec<Junction> = Vec::new();
    for (v, arms) in junction_arms.iter().enumerate() {
        let is_intersection = arms.len() >= 3;
        let control = if !is_intersection {
            Control::None
        } else if rng.random_bool(0.7) {
            let n = arms.len();
            let phases = if n == 4 {
                vec![vec![0, 2], vec![1, 3]]
            } else {
                // The pair closest to opposite goes together, the stem alone.
                let mut best = (0, 1, f64::INFINITY);
                for i in 0..n {
                    for j in i + 1..n {
                        let dev = (wrap_angle(arms[i].angle - arms[j].angle).abs()
                            - std::f64::consts::PI)
                            .abs();
                        if dev < best.2 {
                            best = (i, j, dev);
                        }
                    }
                }
                let stem: Vec<usize> = (0..n).filter(|&k| k != best.0 && k != best.1).collect();
                vec![vec![best.0, best.1], stem]
            };
            let green = phases.iter().map(|_| rng.random_range(9.0..15.0)).collect();
            let plan = SignalPlan {
                phases,
                green,
                amber: 3.0,
                all_red: 2.0,
                offset: 0.0,
            };
            let cycle = plan.cycle();
            Control::Signal(SignalPlan {
                offset: rng.random_range(0.0..cycle),
                ..plan
            })
        } else {
            Control::AllWayStop
        };
        junctions.push(Junction {
            center: centers[v],
            radius: radii[v],
            arms: arms.clone(),
            polygon: Vec::new(),
            kerbs: Vec::new(),
            corner_walkways: Vec::new(),
            is_intersection,
            control,
            connectors: Vec::new(),
        });
    }
    junctions
}

/// The quadrilateral of `road` between arc lengths `s0`, `s1` and lateral offsets `d0`, `d1`.
fn band_quad(road: &Road, s0: f64, s1: f64, d0: f64, d1: f64) -> [DVec2; 4] {
    let (a, b) = (road.reference.at(s0), road.reference.at(s1));
    [
        a.shifted(d0).pos(),
        b.shifted(d0).pos(),
        b.shifted(d1).pos(),
        a.shifted(d1).pos(),
    ]
}

/// Zebra crossings (80 % of intersection arms, and some mid-block ones on long roads) and stop
/// lines, with each lane's stop point and crossing intervals; also returns the mid-block
/// crossings as `(road, arc length)` for the pedestrian network.
#[allow(clippy::type_complexity)]
fn crossings_and_stop_lines(
    junctions: &mut [Junction],
    roads: &mut [Road],
    lanes: &mut [Lane],
    rng: &mut ChaCha8Rng,
) -> (Vec<Crossing>, Vec<StopLine>, Vec<(usize, f64)>) {
    let mut crossings: Vec<Crossing> = Vec::new();
    let mut stop_lines: Vec<StopLine> = Vec::new();
    // Indexed: each junction's arms are updated while the roads and lanes are read.
    for ji in 0..junctions.len() {
        if !junctions[ji].is_intersection {
            continue;
        }
        for ai in 0..junctions[ji].arms.len() {
            let has_crossing = rng.random_bool(0.8);
            if has_crossing {
                arm_crossing(junctions, (ji, ai), roads, &mut crossings);
            }
            arm_stop_line(
                junctions,
                (ji, ai),
                roads,
                lanes,
                &mut stop_lines,
                has_crossing,
            );
        }
    }
    let mid_crossings = mid_block_crossings(roads, &mut crossings, &mut stop_lines, rng);
    for (ci, c) in crossings.iter().enumerate() {
        roads[c.road].crossings.push(ci);
    }
    lane_crossings(&crossings, roads, lanes);
    (crossings, stop_lines, mid_crossings)
}

/// The zebra crossing of junction arm `(ji, ai)`, just beyond the junction.
fn arm_crossing(
    junctions: &mut [Junction],
    (ji, ai): (usize, usize),
    roads: &[Road],
    crossings: &mut Vec<Crossing>,
) {
    let arm = &junctions[ji].arms[ai];
    let road = &roads[arm.road];
    let len = road.reference.length();
    // Arc lengths measured from this arm's end into the road.
    let along = |d: f64| if arm.road_start { d } else { len - d };
    let (s0, s1) = (
        along(CROSSING_OFFSET),
        along(CROSSING_OFFSET + CROSSING_DEPTH),
    );
    let (lo, hi) = (s0.min(s1), s0.max(s1));
    let id = crossings.len();
    crossings.push(Crossing {
        polygon: band_quad(road, lo, hi, -road.half_width, road.half_width),
        road: arm.road,
        s_ref: [lo, hi],
        junction_arm: Some((ji, ai)),
        ped_edge: usize::MAX,
    });
    junctions[ji].arms[ai].crossing = Some(id);
}

/// The stop line of junction arm `(ji, ai)` over its incoming lanes (behind its crossing, if
/// any), and each incoming lane's stop point.
fn arm_stop_line(
    junctions: &mut [Junction],
    (ji, ai): (usize, usize),
    roads: &[Road],
    lanes: &mut [Lane],
    stop_lines: &mut Vec<StopLine>,
    has_crossing: bool,
) {
    let arm = junctions[ji].arms[ai].clone();
    let road = &roads[arm.road];
    let len = road.reference.length();
    // Arc lengths measured from this arm's end into the road.
    let along = |d: f64| if arm.road_start { d } else { len - d };
    let g = if has_crossing {
        CROSSING_OFFSET + CROSSING_DEPTH + STOP_LINE_GAP
    } else {
        STOP_LINE_GAP
    };
    let (s0, s1) = (along(g), along(g + STOP_LINE_DEPTH));
    let (lo, hi) = (s0.min(s1), s0.max(s1));
    // Incoming lanes run towards this junction: along the reference if the road ends here.
    let dir_in = if arm.road_start { 1 } else { 0 };
    let width = road.lanes_per_dir as f64 * LANE_WIDTH;
    let (d0, d1) = if dir_in == 0 {
        (-width, 0.0)
    } else {
        (0.0, width)
    };
    let kind = match junctions[ji].control {
        Control::Signal(_) => StopLineKind::TrafficLight,
        _ => StopLineKind::StopSign,
    };
    let id = stop_lines.len();
    stop_lines.push(StopLine {
        polygon: band_quad(road, lo, hi, d0, d1),
        road: arm.road,
        dir: dir_in,
        kind,
        crossing: junctions[ji].arms[ai].crossing,
        junction_arm: Some((ji, ai)),
    });
    junctions[ji].arms[ai].stop_line = Some(id);
    let stop_ref = along(g + STOP_LINE_DEPTH);
    for &l in &roads[arm.road].lanes[dir_in] {
        let LaneKind::Road { index, .. } = lanes[l].kind else {
            continue;
        };
        let travel = roads[arm.road].travel_reference(dir_in);
        let s = travel.offset_length(
            roads[arm.road].travel_s(dir_in, stop_ref),
            -(index as f64 + 0.5) * LANE_WIDTH,
        );
        lanes[l].stop = Some(StopPoint {
            s,
            junction: ji,
            arm: ai,
        });
    }
}

/// Mid-block zebra crossings on some long roads (with a stop line for each direction);
/// returns them as `(road, arc length)`.
fn mid_block_crossings(
    roads: &[Road],
    crossings: &mut Vec<Crossing>,
    stop_lines: &mut Vec<StopLine>,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, f64)> {
    let mut mid_crossings: Vec<(usize, f64)> = Vec::new();
    for (ri, road) in roads.iter().enumerate() {
        let len = road.reference.length();
        if len > 70.0 && rng.random_bool(0.3) {
            let sc = len / 2.0 + rng.random_range(-5.0..5.0);
            let (lo, hi) = (sc - CROSSING_DEPTH / 2.0, sc + CROSSING_DEPTH / 2.0);
            let id = crossings.len();
            crossings.push(Crossing {
                polygon: band_quad(road, lo, hi, -road.half_width, road.half_width),
                road: ri,
                s_ref: [lo, hi],
                junction_arm: None,
                ped_edge: usize::MAX,
            });
            mid_crossings.push((ri, sc));
            let width = road.lanes_per_dir as f64 * LANE_WIDTH;
            stop_lines.push(StopLine {
                polygon: band_quad(road, lo - 2.0 - STOP_LINE_DEPTH, lo - 2.0, -width, 0.0),
                road: ri,
                dir: 0,
                kind: StopLineKind::PedCrossing,
                crossing: Some(id),
                junction_arm: None,
            });
            stop_lines.push(StopLine {
                polygon: band_quad(road, hi + 2.0, hi + 2.0 + STOP_LINE_DEPTH, 0.0, width),
                road: ri,
                dir: 1,
                kind: StopLineKind::PedCrossing,
                crossing: Some(id),
                junction_arm: None,
            });
        }
    }
    mid_crossings
}

/// Every road lane's crossing intervals, in travel order.
fn lane_crossings(crossings: &[Crossing], roads: &[Road], lanes: &mut [Lane]) {
    for (ci, c) in crossings.iter().enumerate() {
        let road = &roads[c.road];
        for dir in 0..2 {
            for &l in &road.lanes[dir] {
                let LaneKind::Road { index, .. } = lanes[l].kind else {
                    continue;
                };
                let travel = road.travel_reference(dir);
                let d = -(index as f64 + 0.5) * LANE_WIDTH;
                let a = travel.offset_length(road.travel_s(dir, c.s_ref[0]), d);
                let b = travel.offset_length(road.travel_s(dir, c.s_ref[1]), d);
                lanes[l].crossings.push(LaneCrossing {
                    crossing: ci,
                    s0: a.min(b),
                    s1: a.max(b),
                });
            }
        }
    }
    for l in lanes.iter_mut() {
        l.crossings.sort_by(|a, b| a.s0.total_cmp(&b.s0));
    }
}

/// The connector lanes through every junction (biarcs from incoming to outgoing lanes, too
/// sharp ones dropped) with their siblings and conflicts.
///
/// # Errors
/// A lane left without a successor or predecessor.
fn connect_junctions(
    junctions: &mut [Junction],
    roads: &[Road],
    lanes: &mut Vec<Lane>,
) -> Result<(), String> {
    // Indexed: each junction is updated while the lanes and roads are read.
    #[allow(clippy::needless_range_loop)]
    for ji in 0..junctions.len() {
        let arms = junctions[ji].arms.clone();
        let incoming = |a: &Arm| roads[a.road].lanes[if a.road_start { 1 } else { 0 }].clone();
        let outgoing = |a: &Arm| roads[a.road].lanes[if a.road_start { 0 } else { 1 }].clone();
        let mut moves: Vec<(usize, usize, Turn)> = Vec::new();
        for (ai, a) in arms.iter().enumerate() {
            let ins = incoming(a);
            let in_heading = (-a.dir).y.patan2(-a.dir.x);
            for (oi, o) in arms.iter().enumerate() {
                if oi == ai {
                    continue;
                }
                let outs = outgoing(o);
                let turn = if junctions[ji].is_intersection {
                    turn_of(in_heading, o.dir)
                } else {
                    Turn::Straight
                };
                let (n_in, n_out) = (ins.len(), outs.len());
                match turn {
                    Turn::Left => moves.push((ins[0], outs[0], turn)),
                    Turn::Right => moves.push((ins[n_in - 1], outs[n_out - 1], turn)),
                    Turn::Straight => {
                        for k in 0..n_in {
                            moves.push((ins[k], outs[k.min(n_out - 1)], turn));
                        }
                        for &o in outs.iter().skip(n_in) {
                            moves.push((ins[n_in - 1], o, turn));
                        }
                    }
                }
            }
        }
        // A straight-through lane that has an unusable movement falls back to every movement.
        let mut made = Vec::new();
        for (from, to, turn) in moves {
            let p = ArcPath::biarc(lanes[from].center.end(), lanes[to].center.start());
            let Some(p) = p.filter(|p| p.max_curvature() < 1.0 / 3.5) else {
                continue;
            };
            let id = lanes.len();
            lanes.push(Lane {
                kind: LaneKind::Connector {
                    junction: ji,
                    from,
                    to,
                    turn,
                },
                center: p,
                speed_limit: lanes[from].speed_limit.min(lanes[to].speed_limit),
                next: vec![to],
                prev: vec![from],
                stop: None,
                crossings: Vec::new(),
                conflicts: Vec::new(),
                siblings: Vec::new(),
            });
            lanes[from].next.push(id);
            lanes[to].prev.push(id);
            made.push(id);
        }
        for &a in &made {
            for &b in &made {
                if a == b {
                    continue;
                }
                let (
                    LaneKind::Connector {
                        from: fa, to: ta, ..
                    },
                    LaneKind::Connector {
                        from: fb, to: tb, ..
                    },
                ) = (lanes[a].kind, lanes[b].kind)
                else {
                    continue;
                };
                if fa == fb {
                    lanes[a].siblings.push(b);
                } else if ta == tb
                    || lanes[a].center.min_distance(&lanes[b].center, 0.5) < CONFLICT_DISTANCE
                {
                    lanes[a].conflicts.push(b);
                }
            }
        }
        junctions[ji].connectors = made;
    }
    if let Some((i, _)) = lanes
        .iter()
        .enumerate()
        .find(|(_, l)| l.next.is_empty() || l.prev.is_empty())
    {
        return Err(format!("lane {i} is a dead end"));
    }
    Ok(())
}

/// Each junction's polygon, kerb curves and corner walkways.
fn shape_junctions(junctions: &mut [Junction], roads: &[Road]) {
    for j in junctions.iter_mut() {
        let n = j.arms.len();
        // The boundary runs along each kerb curve; the arm ends close it between curves. Arm-end
        // points come from the road reference exactly as the road bands compute them, so the
        // polygons share those vertices bit for bit.
        let edge_point = |a: &Arm, left: f64| {
            let r = &roads[a.road].reference;
            if a.road_start {
                r.start().shifted(left).pos()
            } else {
                r.end().shifted(-left).pos()
            }
        };
        let mut poly = Vec::new();
        let mut kerbs = Vec::new();
        let mut walks = Vec::new();
        for i in 0..n {
            let (a, b) = (&j.arms[i], &j.arms[(i + 1) % n]);
            let (u, v) = (a.dir, b.dir);
            let (hw, hw2) = (roads[a.road].half_width, roads[b.road].half_width);
            let kerb = corner_curve(edge_point(a, hw), u, edge_point(b, -hw2), v);
            let outer = corner_curve(
                edge_point(a, hw + SIDEWALK_WIDTH),
                u,
                edge_point(b, -(hw2 + SIDEWALK_WIDTH)),
                v,
            );
            poly.extend(kerb.iter().copied());
            let mut w = kerb.clone();
            w.extend(outer.iter().rev().copied());
            walks.push(w);
            kerbs.push(kerb);
        }
        j.polygon = poly;
        j.kerbs = kerbs;
        j.corner_walkways = walks;
    }
}

/// The far corner of everything walkable (the ground raster adds a margin).
fn walkable_extent(sidewalks: &[((usize, i8), Vec<DVec2>)], junctions: &[Junction]) -> DVec2 {
    let mut max = DVec2::ZERO;
    let mut grow = |pts: &[DVec2]| {
        for p in pts {
            max = max.max(*p);
        }
    };
    for (_, w) in sidewalks {
        grow(w);
    }
    for j in junctions {
        for w in &j.corner_walkways {
            grow(w);
        }
    }
    max
}

impl Town {
    /// Builds the town of `location` for the dataset `seed`. Retries a few layouts when one fails a
    /// geometric check.
    ///
    /// # Errors
    /// [`SynthError::Town`] when no valid layout is found.
    pub fn build(location: &str, seed: u64) -> Result<Self, SynthError> {
        let mut last = String::new();
        for attempt in 0..8u64 {
            let mut rng = stream(seed, &format!("town/{location}"), attempt);
            match Self::try_build(location, &mut rng) {
                Ok(t) => return Ok(t),
                Err(e) => last = e,
            }
        }
        Err(SynthError::Town {
            location: location.to_string(),
            message: last,
        })
    }

    fn try_build(location: &str, rng: &mut ChaCha8Rng) -> Result<Self, String> {
        // --- road graph: a jittered grid with some edges removed (T junctions, bends) ---
        let (centers, mut edges, plans) = road_graph(rng);

        // --- arms, radii and reference lines; bends that do not fit are straightened ---
        let (junction_arms, radii, references) = fit_junctions(&centers, &mut edges, &plans)?;

        // --- roads and their lanes ---
        let (mut roads, mut lanes) = roads_and_lanes(&edges, &plans, &junction_arms, &references)?;

        // --- junction control ---
        let mut junctions = junction_control(&junction_arms, &centers, &radii, rng);

        // --- crossings and stop lines ---
        let (mut crossings, stop_lines, mid_crossings) =
            crossings_and_stop_lines(&mut junctions, &mut roads, &mut lanes, rng);

        // --- connectors ---
        connect_junctions(&mut junctions, &roads, &mut lanes)?;

        // --- junction polygons, kerbs, corner walkways ---
        shape_junctions(&mut junctions, &roads);

        // --- sidewalks and the pedestrian network ---
        let (sidewalks, ped_nodes, ped_edges) =
            pedestrian_network(&junctions, &roads, &mid_crossings, &mut crossings)?;

        // --- ground raster ---
        let max = walkable_extent(&sidewalks, &junctions);
        let extent = max + DVec2::splat(40.0);
        let yellow_centre = location.starts_with("boston");
        let mut town = Town {
            location: location.to_string(),
            junctions,
            roads,
            lanes,
            crossings,
            stop_lines,
            sidewalks,
            ped_nodes,
            ped_edges,
            buildings: Vec::new(),
            trees: Vec::new(),
            raster: GroundRaster::new(extent.x, extent.y),
            yellow_centre,
        };
        town.paint()?;
        town.place_buildings(rng);
        town.place_trees(rng);
        Ok(town)
    }

    /// Paints every surface and marking into the raster.
    fn paint(&mut self) -> Result<(), String> {
        let mut r = std::mem::replace(&mut self.raster, GroundRaster::new(1.0, 1.0));
        for (_, w) in &self.sidewalks {
            r.fill_polygon(w, Material::Sidewalk);
        }
        for j in &self.junctions {
            for w in &j.corner_walkways {
                r.fill_polygon(w, Material::Sidewalk);
            }
        }
        for road in &self.roads {
            let band = road
                .reference
                .band(-road.half_width, road.half_width, 1.0)
                .ok_or("road band failed")?;
            r.fill_polygon(&band, Material::Asphalt);
            if road.shoulder > 0.0 {
                let inner = road.lanes_per_dir as f64 * LANE_WIDTH;
                for (a, b) in [(-road.half_width, -inner), (inner, road.half_width)] {
                    let band = road
                        .reference
                        .band(a, b, 1.0)
                        .ok_or("shoulder band failed")?;
                    r.fill_polygon(&band, Material::Shoulder);
                }
            }
        }
        for j in &self.junctions {
            r.fill_polygon(&j.polygon, Material::Asphalt);
        }
        // Kerbs: a 25 cm band on the sidewalk side of every road edge.
        for road in &self.roads {
            for side in [1.0, -1.0] {
                let line = road
                    .reference
                    .offset(side * (road.half_width + 0.125))
                    .ok_or("kerb offset failed")?;
                r.stroke(&line.sample(1.0), 0.25, Material::Kerb);
            }
        }
        for j in &self.junctions {
            for k in &j.kerbs {
                r.stroke(k, 0.25, Material::Kerb);
            }
        }
        // Markings stop short of the crossings and junctions.
        let centre = if self.yellow_centre {
            Material::PaintYellow
        } else {
            Material::PaintWhite
        };
        for road in &self.roads {
            for (s0, s1) in marking_spans(road, &self.crossings) {
                let piece = sub_path(&road.reference, s0, s1);
                if self.yellow_centre {
                    for d in [-0.12, 0.12] {
                        let l = piece.iter().map(|p| p.shifted(d).pos()).collect::<Vec<_>>();
                        r.stroke(&l, 0.12, centre);
                    }
                } else {
                    let l: Vec<DVec2> = piece.iter().map(|p| p.pos()).collect();
                    r.stroke(&l, 0.15, centre);
                }
                for k in 1..road.lanes_per_dir {
                    for side in [1.0, -1.0] {
                        let l = piece
                            .iter()
                            .map(|p| p.shifted(side * k as f64 * LANE_WIDTH).pos())
                            .collect::<Vec<_>>();
                        r.dashed(&l, 0.15, 3.0, 5.0, Material::PaintWhite);
                    }
                }
            }
        }
        for sl in &self.stop_lines {
            r.fill_polygon(&sl.polygon, Material::PaintWhite);
        }
        for c in &self.crossings {
            let road = &self.roads[c.road];
            let mut d = -road.half_width + 0.5;
            while d + 0.5 <= road.half_width - 0.25 {
                let quad = {
                    let (a, b) = (
                        road.reference.at(c.s_ref[0] + 0.2),
                        road.reference.at(c.s_ref[1] - 0.2),
                    );
                    [
                        a.shifted(d).pos(),
                        b.shifted(d).pos(),
                        b.shifted(d + 0.5).pos(),
                        a.shifted(d + 0.5).pos(),
                    ]
                };
                r.fill_polygon(&quad, Material::PaintWhite);
                d += 1.0;
            }
        }
        self.raster = r;
        Ok(())
    }

    /// Lines buildings up behind the sidewalks wherever the ground is free.
    fn place_buildings(&mut self, rng: &mut ChaCha8Rng) {
        let mut buildings = Vec::new();
        for road in &self.roads {
            let len = road.reference.length();
            for side in [1.0f64, -1.0] {
                let mut s = rng.random_range(2.0..8.0);
                while s < len - 4.0 {
                    let blen = rng.random_range(8.0..22.0);
                    if s + blen > len + 6.0 {
                        break;
                    }
                    let depth = rng.random_range(8.0..16.0);
                    let setback = rng.random_range(1.5..5.0);
                    let height = if rng.random_bool(0.15) {
                        rng.random_range(22.0..34.0)
                    } else {
                        rng.random_range(5.0..18.0)
                    };
                    let mid = road.reference.at(s + blen / 2.0);
                    let lateral = side * (road.half_width + SIDEWALK_WIDTH + setback + depth / 2.0);
                    let center = mid.shifted(lateral).pos();
                    let obb = Obb {
                        center: DVec3::new(center.x, center.y, height / 2.0),
                        half: DVec3::new(blen / 2.0, depth / 2.0, height / 2.0),
                        yaw: mid.yaw,
                    };
                    let grown = Obb {
                        half: obb.half + DVec3::new(1.0, 1.0, 0.0),
                        ..obb
                    };
                    let fp = grown.footprint();
                    let inside = fp.iter().all(|p| {
                        p.x > 2.0
                            && p.y > 2.0
                            && p.x < self.raster.extent_m().x - 2.0
                            && p.y < self.raster.extent_m().y - 2.0
                    });
                    if inside && self.raster.all_in(&fp, |m| m == Material::Grass) {
                        self.raster
                            .fill_polygon(&obb.footprint(), Material::Building);
                        buildings.push(Building {
                            obb,
                            style: rng.random_range(0..6u8),
                        });
                    }
                    s += blen + rng.random_range(1.0..7.0);
                }
            }
        }
        self.buildings = buildings;
    }

    /// Street trees in the strip behind the sidewalks, and trees on open grass.
    fn place_trees(&mut self, rng: &mut ChaCha8Rng) {
        let mut candidates: Vec<(DVec2, f64, bool)> = Vec::new();
        for road in &self.roads {
            let len = road.reference.length();
            for side in [1.0f64, -1.0] {
                if !rng.random_bool(0.6) {
                    continue;
                }
                let mut s = rng.random_range(4.0..10.0);
                while s < len - 4.0 {
                    let p = road
                        .reference
                        .at(s)
                        .shifted(side * (road.half_width + SIDEWALK_WIDTH + 0.9))
                        .pos();
                    candidates.push((p, rng.random_range(1.3..1.9), true));
                    s += rng.random_range(8.0..15.0);
                }
            }
        }
        let extent = self.raster.extent_m();
        for _ in 0..60 {
            let p = DVec2::new(
                rng.random_range(5.0..extent.x - 5.0),
                rng.random_range(5.0..extent.y - 5.0),
            );
            candidates.push((p, rng.random_range(1.5..3.0), false));
        }
        let mut trees = Vec::new();
        for (p, r, street) in candidates {
            let trunk_h = rng.random_range(2.3..3.2);
            let canopy_h = rng.random_range(2.5..4.5);
            let yaw = rng.random_range(-3.1..3.1);
            let shade = rng.random_range(0..4u8);
            let trunk = Obb::standing(p, 0.0, [0.35, 0.35, trunk_h + 0.3], yaw);
            let canopy = Obb {
                center: DVec3::new(p.x, p.y, trunk_h + canopy_h / 2.0),
                half: DVec3::new(r, r, canopy_h / 2.0),
                yaw,
            };
            let base = Obb {
                half: trunk.half + DVec3::new(0.4, 0.4, 0.0),
                ..trunk
            };
            let crown = Obb {
                half: canopy.half
                    + DVec3::new(
                        if street { 0.3 } else { 1.0 },
                        if street { 0.3 } else { 1.0 },
                        0.0,
                    ),
                ..canopy
            };
            let ground_ok = self
                .raster
                .all_in(&base.footprint(), |m| m == Material::Grass);
            let crown_ok = if street {
                self.raster.all_in(&crown.footprint(), |m| {
                    matches!(m, Material::Grass | Material::Sidewalk | Material::Kerb)
                })
            } else {
                self.raster
                    .all_in(&crown.footprint(), |m| m == Material::Grass)
            };
            if ground_ok && crown_ok {
                self.raster
                    .fill_polygon(&base.footprint(), Material::Building);
                trees.push(Tree {
                    trunk,
                    canopy,
                    shade,
                });
            }
        }
        self.trees = trees;
    }

    /// World position and heading of a point on a lane at arc length `s` with lateral offset `d`.
    pub fn lane_pose(&self, lane: usize, s: f64, d: f64) -> Pose2 {
        self.lanes[lane].center.at(s).shifted(d)
    }

    /// Total length of the road lanes (m).
    pub fn road_lane_length(&self) -> f64 {
        self.lanes
            .iter()
            .filter(|l| matches!(l.kind, LaneKind::Road { .. }))
            .map(|l| l.center.length())
            .sum()
    }
}

/// Points of `line` (the reference offset by `d`) between reference arc lengths `s0` and `s1`.
fn sample_between(line: &ArcPath, reference: &ArcPath, s0: f64, s1: f64, d: f64) -> Vec<DVec2> {
    let (a, b) = (
        reference.offset_length(s0, d),
        reference.offset_length(s1, d),
    );
    let n = ((b - a).abs() / 1.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| line.at(a + (b - a) * i as f64 / n as f64).pos())
        .collect()
}

/// Poses along `path` between arc lengths `s0` and `s1`, about 1 m apart.
fn sub_path(path: &ArcPath, s0: f64, s1: f64) -> Vec<Pose2> {
    let n = ((s1 - s0) / 1.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| path.at(s0 + (s1 - s0) * i as f64 / n as f64))
        .collect()
}

/// Reference-line intervals of a road where lane markings are painted (between the stop lines,
/// interrupted by mid-block crossings).
pub fn marking_spans(road: &Road, crossings: &[Crossing]) -> Vec<(f64, f64)> {
    let len = road.reference.length();
    let end_gap = CROSSING_OFFSET + CROSSING_DEPTH + STOP_LINE_GAP + STOP_LINE_DEPTH;
    let mut cuts: Vec<(f64, f64)> = road
        .crossings
        .iter()
        .filter(|&&c| crossings[c].junction_arm.is_none())
        .map(|&c| {
            (
                crossings[c].s_ref[0] - 2.0 - STOP_LINE_DEPTH,
                crossings[c].s_ref[1] + 2.0 + STOP_LINE_DEPTH,
            )
        })
        .collect();
    cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut spans = Vec::new();
    let mut s = end_gap;
    for (a, b) in cuts {
        if a > s {
            spans.push((s, a));
        }
        s = s.max(b);
    }
    if len - end_gap > s {
        spans.push((s, len - end_gap));
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;

    fn town() -> Town {
        Town::build("singapore-onenorth", 3).expect("town")
    }

    #[test]
    fn lane_graph_is_strongly_connected() {
        let t = town();
        let n = t.lanes.len();
        for (i, l) in t.lanes.iter().enumerate() {
            assert!(
                !l.next.is_empty() && !l.prev.is_empty(),
                "lane {i} dead end"
            );
        }
        let reach = |forward: bool| {
            let mut seen = vec![false; n];
            let mut stack = vec![0usize];
            seen[0] = true;
            while let Some(v) = stack.pop() {
                let nb = if forward {
                    &t.lanes[v].next
                } else {
                    &t.lanes[v].prev
                };
                for &w in nb {
                    if !seen[w] {
                        seen[w] = true;
                        stack.push(w);
                    }
                }
            }
            seen.iter().filter(|s| **s).count()
        };
        assert_eq!(reach(true), n, "not every lane reachable from lane 0");
        assert_eq!(reach(false), n, "lane 0 not reachable from every lane");
    }

    #[test]
    fn lanes_join_continuously() {
        let t = town();
        for (i, l) in t.lanes.iter().enumerate() {
            for &nx in &l.next {
                let (a, b) = (l.center.end(), t.lanes[nx].center.start());
                assert!(a.pos().distance(b.pos()) < 1e-6, "gap after lane {i}");
                assert!(
                    wrap_angle(a.yaw - b.yaw).abs() < 1e-6,
                    "kink after lane {i}"
                );
            }
        }
    }

    #[test]
    fn town_has_intersections_bends_and_turns() {
        let t = town();
        let four = t.junctions.iter().filter(|j| j.arms.len() == 4).count();
        let three = t.junctions.iter().filter(|j| j.arms.len() == 3).count();
        assert!(four > 0 && three > 0, "4-way {four}, T {three}");
        assert!(
            t.roads.iter().any(|r| r.reference.max_curvature() > 0.0),
            "no curved road"
        );
        let turns = |w: Turn| {
            t.lanes
                .iter()
                .filter(|l| l.turn() == w && l.junction().is_some())
                .count()
        };
        assert!(turns(Turn::Left) > 0 && turns(Turn::Right) > 0);
        assert!(!t.crossings.is_empty() && !t.stop_lines.is_empty());
        assert!(t.crossings.iter().all(|c| c.ped_edge != usize::MAX));
        assert!(t.buildings.len() > 20, "{} buildings", t.buildings.len());
        // Inside the canvas and small enough for fast 10 px/m masks.
        let e = t.raster.extent_m();
        assert!(e.x <= 560.0 && e.y <= 560.0, "{e}");
        for j in &t.junctions {
            for p in &j.polygon {
                assert!(p.x > 0.0 && p.y > 0.0);
            }
        }
    }

    #[test]
    fn conflicting_connectors_are_symmetric() {
        let t = town();
        for (i, l) in t.lanes.iter().enumerate() {
            for &c in &l.conflicts {
                assert!(t.lanes[c].conflicts.contains(&i));
                assert_eq!(t.lanes[c].junction(), l.junction());
            }
        }
        // Opposite straight movements of a 4-way do not conflict, crossing ones do.
        let crossing_pairs = t.lanes.iter().filter(|l| !l.conflicts.is_empty()).count();
        assert!(crossing_pairs > 0);
    }

    #[test]
    fn ground_raster_has_the_markings() {
        let t = town();
        let count = |m: Material| t.raster.cells().iter().filter(|&&c| c == m as u8).count();
        assert!(count(Material::Asphalt) > 100_000);
        assert!(count(Material::Sidewalk) > 50_000);
        assert!(count(Material::PaintWhite) > 5_000);
        assert!(count(Material::Kerb) > 5_000);
        assert!(count(Material::Building) > 50_000);
        // Every lane centreline lies on drivable ground.
        for l in &t.lanes {
            let p = l.center.at(l.center.length() / 2.0).pos();
            assert!(
                t.raster.at(p).is_drivable(),
                "lane midpoint {p} not drivable: {:?}",
                t.raster.at(p)
            );
        }
    }
}
