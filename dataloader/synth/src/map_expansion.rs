//! The nuScenes map expansion v1.3 (`maps/expansion/<location>.json`) of a town: every layer key
//! the devkit requires, geometry through `node`/`line`/`polygon` records, one `arcline_path_3`
//! entry per lane and lane connector (the exact arcs of the town) and the lane connectivity.
//! Also the fixed semantic-prior map hashes and canvas sizes of the four real locations.

use glam::DVec2;
use momad_dataloader::nuscenes::{LineLayer, PolygonLayer};
use momad_dataloader::portable_math::PortableMath;
use serde_json::{Map, Value, json};

use super::arc_path::ArcPath;
use super::token::uuid_token;
use super::town::{Control, LANE_WIDTH, LaneKind, Road, StopLineKind, Town, marking_spans};

/// Semantic-prior PNG names (`maps/<hash>.png`), hard-coded in the devkit's `BitMap`.
pub const MAP_HASHES: [(&str, &str); 4] = [
    ("singapore-onenorth", "53992ee3023e5494b90c316c183be829"),
    (
        "singapore-hollandvillage",
        "37819e65e09e5547b8a3ceaefba56bb2",
    ),
    ("singapore-queenstown", "93406b464a165eaba6d9de76ca09f5da"),
    ("boston-seaport", "36092f0b03a857c6a3403e25b4b7aab3"),
];

/// Map canvas sizes of the real locations (m).
pub const CANVAS_EDGES: [(&str, [f64; 2]); 4] = [
    ("singapore-onenorth", [1585.6, 2025.0]),
    ("singapore-hollandvillage", [2808.3, 2922.9]),
    ("singapore-queenstown", [3228.6, 3687.1]),
    ("boston-seaport", [2979.5, 2118.1]),
];

/// The semantic-prior hash of a location.
pub fn map_hash(location: &str) -> Option<&'static str> {
    MAP_HASHES
        .iter()
        .find(|(l, _)| *l == location)
        .map(|(_, h)| *h)
}

/// The canvas size of a location (m).
pub fn canvas_edge(location: &str) -> Option<[f64; 2]> {
    CANVAS_EDGES
        .iter()
        .find(|(l, _)| *l == location)
        .map(|(_, c)| *c)
}

/// Every layer key of the expansion: the reader's polygon and line layers.
fn layer_names() -> impl Iterator<Item = &'static str> {
    PolygonLayer::ALL
        .iter()
        .map(|l| l.name())
        .chain(LineLayer::ALL.iter().map(|l| l.name()))
}

struct Builder {
    location: String,
    counter: usize,
    nodes: Vec<Value>,
    lines: Vec<Value>,
    polygons: Vec<Value>,
    layers: Map<String, Value>,
}

impl Builder {
    fn token(&mut self, kind: &str) -> String {
        self.counter += 1;
        uuid_token(&format!("{}/{kind}/{}", self.location, self.counter))
    }

    fn node(&mut self, p: DVec2) -> String {
        let t = self.token("node");
        self.nodes.push(json!({"token": t, "x": p.x, "y": p.y}));
        t
    }

    fn nodes(&mut self, pts: &[DVec2]) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        let mut last: Option<DVec2> = None;
        for p in pts {
            if last.is_some_and(|q| q.distance(*p) < 1e-6) {
                continue;
            }
            last = Some(*p);
            out.push(self.node(*p));
        }
        out
    }

    fn line(&mut self, pts: &[DVec2]) -> String {
        self.line_nodes(pts).0
    }

    fn line_nodes(&mut self, pts: &[DVec2]) -> (String, Vec<String>) {
        let nodes = self.nodes(pts);
        let t = self.token("line");
        self.lines.push(json!({"token": t, "node_tokens": nodes}));
        (t, nodes)
    }

    fn polygon(&mut self, pts: &[DVec2]) -> String {
        let mut pts = pts.to_vec();
        if pts.len() > 1 && pts[0].distance(pts[pts.len() - 1]) < 1e-6 {
            pts.pop();
        }
        let nodes = self.nodes(&pts);
        let t = self.token("polygon");
        self.polygons
            .push(json!({"token": t, "exterior_node_tokens": nodes, "holes": []}));
        t
    }

    fn push(&mut self, layer: &str, record: Value) {
        if let Some(Value::Array(v)) = self.layers.get_mut(layer) {
            v.push(record);
        }
    }
}

fn arcline(path: &ArcPath) -> Value {
    let segs: Vec<Value> = path
        .segs()
        .iter()
        .map(|s| {
            let e = s.end();
            let (shape, radius, lengths) = if s.kappa.abs() < 1e-9 {
                ("LSL", 999.0, [0.0, s.len, 0.0])
            } else if s.kappa > 0.0 {
                ("LSL", 1.0 / s.kappa, [s.len, 0.0, 0.0])
            } else {
                ("RSR", -1.0 / s.kappa, [s.len, 0.0, 0.0])
            };
            json!({
                "start_pose": [s.start.x, s.start.y, s.start.yaw],
                "end_pose": [e.x, e.y, e.yaw],
                "shape": shape,
                "radius": radius,
                "segment_length": lengths,
            })
        })
        .collect();
    Value::Array(segs)
}

/// The tokens the road layers hand to the later layers.
struct RoadTokens {
    /// Polygons of the drivable area.
    drivable_polys: Vec<String>,
    /// The road segment of each road.
    road_segment: Vec<String>,
    /// The two road blocks (one per direction) of each road.
    road_blocks: Vec<[String; 2]>,
}

/// The map expansion JSON of `town`: every layer in the order its tokens are drawn (roads,
/// junctions and walkways, lanes, crossings and stop lines), then the file assembled.
pub fn expansion_json(town: &Town) -> Value {
    let mut layers = Map::new();
    for l in layer_names() {
        layers.insert(l.to_string(), Value::Array(Vec::new()));
    }
    let mut b = Builder {
        location: town.location.clone(),
        counter: 0,
        nodes: Vec::new(),
        lines: Vec::new(),
        polygons: Vec::new(),
        layers,
    };
    let drivable = b.token("drivable_area");
    let lane_tokens: Vec<String> = (0..town.lanes.len()).map(|_| b.token("lane")).collect();
    let mut roads = road_layers(&mut b, town, &drivable);
    junction_layers(&mut b, town, &drivable, &mut roads);
    let (arclines, connectivity) = lane_layers(&mut b, town, &lane_tokens);
    crossing_and_stop_layers(&mut b, town, &roads);
    let mut out = Map::new();
    out.insert("version".into(), json!("1.3"));
    out.insert(
        "canvas_edge".into(),
        json!(canvas_edge(&town.location).unwrap_or([2000.0, 2000.0])),
    );
    out.insert("node".into(), Value::Array(std::mem::take(&mut b.nodes)));
    out.insert("line".into(), Value::Array(std::mem::take(&mut b.lines)));
    out.insert(
        "polygon".into(),
        Value::Array(std::mem::take(&mut b.polygons)),
    );
    for (k, v) in std::mem::take(&mut b.layers) {
        out.insert(k, v);
    }
    out.insert("arcline_path_3".into(), Value::Object(arclines));
    out.insert("connectivity".into(), Value::Object(connectivity));
    Value::Object(out)
}

/// The road segments and road blocks of every road with its markings; returns the drivable
/// polygons, the segment token of each road and its two blocks.
fn road_layers(b: &mut Builder, town: &Town, drivable: &str) -> RoadTokens {
    let mut drivable_polys = Vec::new();
    let mut road_segment = Vec::new();
    let mut road_blocks: Vec<[String; 2]> = Vec::new();
    for road in &town.roads {
        let band = road
            .reference
            .band(-road.half_width, road.half_width, 2.0)
            .unwrap_or_default();
        let poly = b.polygon(&band);
        drivable_polys.push(poly.clone());
        let seg = b.token("road_segment");
        b.push("road_segment", json!({"token": seg, "polygon_token": poly, "is_intersection": false, "drivable_area_token": drivable}));
        road_segment.push(seg.clone());
        let mut blocks = [String::new(), String::new()];
        for (dir, block) in blocks.iter_mut().enumerate() {
            let travel = road.travel_reference(dir);
            let band = travel.band(-road.half_width, 0.0, 2.0).unwrap_or_default();
            let poly = b.polygon(&band);
            let (s, e) = (travel.start(), travel.end());
            let from = b.line(&[s.shifted(0.0).pos(), s.shifted(-road.half_width).pos()]);
            let to = b.line(&[e.shifted(0.0).pos(), e.shifted(-road.half_width).pos()]);
            let t = b.token("road_block");
            b.push("road_block", json!({"token": t, "polygon_token": poly, "from_edge_line_token": from, "to_edge_line_token": to, "road_segment_token": seg}));
            *block = t;
        }
        road_blocks.push(blocks);
        road_markings(b, town, road, &seg);
    }
    RoadTokens {
        drivable_polys,
        road_segment,
        road_blocks,
    }
}

/// The painted centre line and lane dividers of `road` (segment `seg`) outside its crossings.
fn road_markings(b: &mut Builder, town: &Town, road: &Road, seg: &str) {
    for (s0, s1) in marking_spans(road, &town.crossings) {
        let pts = |d: f64| -> Vec<DVec2> {
            let n = ((s1 - s0) / 2.0).ceil().max(1.0) as usize;
            (0..=n)
                .map(|i| {
                    road.reference
                        .at(s0 + (s1 - s0) * i as f64 / n as f64)
                        .shifted(d)
                        .pos()
                })
                .collect()
        };
        let line = b.line(&pts(0.0));
        let t = b.token("road_divider");
        b.push(
            "road_divider",
            json!({"token": t, "line_token": line, "road_segment_token": seg}),
        );
        for k in 1..road.lanes_per_dir {
            for side in [1.0, -1.0] {
                let p = pts(side * k as f64 * LANE_WIDTH);
                let (line, nodes) = b.line_nodes(&p);
                let t = b.token("lane_divider");
                let segs: Vec<Value> = nodes
                    .iter()
                    .map(|n| json!({"node_token": n, "segment_type": "DOUBLE_DASHED_WHITE"}))
                    .collect();
                b.push(
                    "lane_divider",
                    json!({"token": t, "line_token": line, "lane_divider_segments": segs}),
                );
            }
        }
    }
}

/// The junction segments with their corner walkways, the drivable area over every drivable
/// polygon, and the sidewalks.
fn junction_layers(b: &mut Builder, town: &Town, drivable: &str, roads: &mut RoadTokens) {
    let drivable_polys = &mut roads.drivable_polys;
    for j in &town.junctions {
        let poly = b.polygon(&j.polygon);
        drivable_polys.push(poly.clone());
        let seg = b.token("road_segment");
        b.push("road_segment", json!({"token": seg, "polygon_token": poly, "is_intersection": j.is_intersection, "drivable_area_token": drivable}));
        for w in &j.corner_walkways {
            let poly = b.polygon(w);
            let t = b.token("walkway");
            b.push("walkway", json!({"token": t, "polygon_token": poly}));
        }
    }
    b.push(
        "drivable_area",
        json!({"token": drivable, "polygon_tokens": drivable_polys}),
    );
    for (_, w) in &town.sidewalks {
        let poly = b.polygon(w);
        let t = b.token("walkway");
        b.push("walkway", json!({"token": t, "polygon_token": poly}));
    }
}

/// The lanes and lane connectors with their arcline paths and connectivity.
fn lane_layers(
    b: &mut Builder,
    town: &Town,
    lane_tokens: &[String],
) -> (Map<String, Value>, Map<String, Value>) {
    let mut arclines = Map::new();
    let mut connectivity = Map::new();
    for (li, lane) in town.lanes.iter().enumerate() {
        let token = lane_tokens[li].clone();
        let half = LANE_WIDTH / 2.0;
        let (band, left_edge, right_edge) = match lane.kind {
            LaneKind::Road { road, dir, index } => {
                let travel = town.roads[road].travel_reference(dir);
                let (dl, dr) = (
                    -(index as f64) * LANE_WIDTH,
                    -(index as f64 + 1.0) * LANE_WIDTH,
                );
                (
                    travel.band(dr, dl, 2.0),
                    travel.parallel_points(dl, 4.0),
                    travel.parallel_points(dr, 4.0),
                )
            }
            LaneKind::Connector { .. } => (
                lane.center.band(-half, half, 1.0),
                lane.center.parallel_points(half, 2.0),
                lane.center.parallel_points(-half, 2.0),
            ),
        };
        let poly = b.polygon(&band.unwrap_or_default());
        let is_connector = lane
            .junction()
            .is_some_and(|j| town.junctions[j].is_intersection);
        if is_connector {
            b.push(
                "lane_connector",
                json!({"token": token, "polygon_token": poly}),
            );
        } else {
            let s = lane.center.start();
            let e = lane.center.end();
            let from = b.line(&[s.shifted(half).pos(), s.shifted(-half).pos()]);
            let to = b.line(&[e.shifted(half).pos(), e.shifted(-half).pos()]);
            let (lt, rt) = match lane.kind {
                LaneKind::Road { road, index, .. } => (
                    if index == 0 {
                        if town.yellow_centre {
                            "DOUBLE_SOLID_YELLOW"
                        } else {
                            "SINGLE_SOLID_WHITE"
                        }
                    } else {
                        "DOUBLE_DASHED_WHITE"
                    },
                    if index + 1 < town.roads[road].lanes_per_dir {
                        "DOUBLE_DASHED_WHITE"
                    } else {
                        "NIL"
                    },
                ),
                LaneKind::Connector { .. } => ("NIL", "NIL"),
            };
            let left = b.nodes(&left_edge.unwrap_or_default());
            let right = b.nodes(&right_edge.unwrap_or_default());
            let left: Vec<Value> = left
                .into_iter()
                .map(|n| json!({"node_token": n, "segment_type": lt}))
                .collect();
            let right: Vec<Value> = right
                .into_iter()
                .map(|n| json!({"node_token": n, "segment_type": rt}))
                .collect();
            b.push(
                "lane",
                json!({
                    "token": token,
                    "polygon_token": poly,
                    "lane_type": "CAR",
                    "from_edge_line_token": from,
                    "to_edge_line_token": to,
                    "left_lane_divider_segments": left,
                    "right_lane_divider_segments": right,
                }),
            );
        }
        arclines.insert(token.clone(), arcline(&lane.center));
        let incoming: Vec<Value> = lane
            .prev
            .iter()
            .map(|&p| Value::String(lane_tokens[p].clone()))
            .collect();
        let outgoing: Vec<Value> = lane
            .next
            .iter()
            .map(|&n| Value::String(lane_tokens[n].clone()))
            .collect();
        connectivity.insert(token, json!({"incoming": incoming, "outgoing": outgoing}));
    }

    (arclines, connectivity)
}

/// The crossings, the stop lines and their traffic lights.
fn crossing_and_stop_layers(b: &mut Builder, town: &Town, roads: &RoadTokens) {
    let (road_segment, road_blocks) = (&roads.road_segment, &roads.road_blocks);
    let mut crossing_tokens = Vec::new();
    for c in &town.crossings {
        let poly = b.polygon(&c.polygon);
        let t = b.token("ped_crossing");
        b.push(
            "ped_crossing",
            json!({"token": t, "polygon_token": poly, "road_segment_token": road_segment[c.road]}),
        );
        crossing_tokens.push(t);
    }
    for sl in &town.stop_lines {
        let poly = b.polygon(&sl.polygon);
        let block = road_blocks[sl.road][sl.dir].clone();
        let mut lights = Vec::new();
        if sl.kind == StopLineKind::TrafficLight
            && let Some((j, _)) = sl.junction_arm
            && let Control::Signal(_) = town.junctions[j].control
        {
            let a = sl.polygon[0];
            let c = sl.polygon[3];
            let line = b.line(&[a, c]);
            let t = b.token("traffic_light");
            let mid = (a + c) / 2.0;
            let yaw = (c - a).y.patan2((c - a).x);
            let item = |color: &str, z: f64| json!({"color": color, "shape": "CIRCLE", "rel_pos": {"tx": 0.0, "ty": 0.0, "tz": z, "rx": 0.0, "ry": 0.0, "rz": 0.0}, "to_road_block_tokens": []});
            b.push(
                "traffic_light",
                json!({
                    "token": t,
                    "line_token": line,
                    "traffic_light_type": "VERTICAL",
                    "from_road_block_token": block,
                    "items": [item("RED", 0.6), item("YELLOW", 0.3), item("GREEN", 0.0)],
                    "pose": {"tx": mid.x, "ty": mid.y, "tz": 2.8, "rx": 0.0, "ry": 0.0, "rz": yaw},
                }),
            );
            lights.push(t);
        }
        let kind = match sl.kind {
            StopLineKind::TrafficLight => "TRAFFIC_LIGHT",
            StopLineKind::StopSign => "STOP_SIGN",
            StopLineKind::PedCrossing => "PED_CROSSING",
        };
        let peds: Vec<String> = sl
            .crossing
            .filter(|_| sl.kind == StopLineKind::PedCrossing)
            .map(|c| crossing_tokens[c].clone())
            .into_iter()
            .collect();
        let t = b.token("stop_line");
        b.push("stop_line", json!({"token": t, "polygon_token": poly, "stop_line_type": kind, "ped_crossing_tokens": peds, "traffic_light_tokens": lights, "road_block_token": block}));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layer_and_every_lane_is_there() {
        let town = Town::build("singapore-hollandvillage", 2).expect("town");
        let m = expansion_json(&town);
        for key in ["node", "line", "polygon", "arcline_path_3", "connectivity"]
            .into_iter()
            .chain(layer_names())
        {
            assert!(m.get(key).is_some(), "{key} missing");
        }
        assert_eq!(m["version"], "1.3");
        let lanes = m["lane"].as_array().map_or(0, |v| v.len());
        let connectors = m["lane_connector"].as_array().map_or(0, |v| v.len());
        assert_eq!(lanes + connectors, town.lanes.len());
        assert!(connectors > 0);
        assert_eq!(
            m["arcline_path_3"].as_object().map_or(0, |v| v.len()),
            town.lanes.len()
        );
        assert!(
            m["road_segment"]
                .as_array()
                .is_some_and(|v| v.iter().any(|r| r["is_intersection"] == true))
        );
        for lane in m["lane"].as_array().into_iter().flatten() {
            assert!(
                lane["left_lane_divider_segments"]
                    .as_array()
                    .is_some_and(|v| v.len() >= 2)
            );
            assert!(
                lane["right_lane_divider_segments"]
                    .as_array()
                    .is_some_and(|v| v.len() >= 2)
            );
        }
        // Every referenced node exists.
        let nodes: std::collections::BTreeSet<&str> = m["node"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|n| n["token"].as_str())
            .collect();
        for p in m["polygon"].as_array().into_iter().flatten() {
            let ext = p["exterior_node_tokens"].as_array().map_or(0, |v| v.len());
            assert!(ext >= 3);
            for n in p["exterior_node_tokens"].as_array().into_iter().flatten() {
                assert!(nodes.contains(n.as_str().unwrap_or("")));
            }
        }
        // Arcline end poses chain exactly like the lane geometry.
        for lane in town.lanes.iter().take(20) {
            let segs = arcline(&lane.center);
            let last = segs
                .as_array()
                .and_then(|v| v.last().cloned())
                .unwrap_or(Value::Null);
            let e = lane.center.end();
            assert!((last["end_pose"][0].as_f64().unwrap_or(f64::NAN) - e.x).abs() < 1e-9);
        }
        assert_eq!(
            map_hash("boston-seaport"),
            Some("36092f0b03a857c6a3403e25b4b7aab3")
        );
    }
}
