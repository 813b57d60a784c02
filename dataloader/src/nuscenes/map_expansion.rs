//! Reader of the nuScenes map expansion `maps/expansion/<location>.json` (v1.3): global-frame
//! polygons and lines per layer, as `NuScenesMap.extract_polygon` / `extract_line` build them.
//!
//! Like the devkit, the file must have a string `version` ≥ `"1.3"` (compared as strings) and
//! every layer key, even as an empty list, and lanes need their `left/right_lane_divider_segments`.
//! Layer records keep only their token and geometry reference; all other record fields are ignored.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use geo::{BoundingRect, Coord, LineString, Polygon, Rect};
use serde::Deserialize;
use serde::de::IgnoredAny;

/// The polygon layers of the map expansion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PolygonLayer {
    /// `drivable_area` (the only multi-polygon layer; one entry per polygon).
    DrivableArea,
    /// `road_segment`
    RoadSegment,
    /// `road_block`
    RoadBlock,
    /// `lane`
    Lane,
    /// `ped_crossing`
    PedCrossing,
    /// `walkway`
    Walkway,
    /// `stop_line`
    StopLine,
    /// `carpark_area`
    CarparkArea,
    /// `lane_connector`
    LaneConnector,
}

impl PolygonLayer {
    /// All polygon layers.
    pub const ALL: [PolygonLayer; 9] = [
        PolygonLayer::DrivableArea,
        PolygonLayer::RoadSegment,
        PolygonLayer::RoadBlock,
        PolygonLayer::Lane,
        PolygonLayer::PedCrossing,
        PolygonLayer::Walkway,
        PolygonLayer::StopLine,
        PolygonLayer::CarparkArea,
        PolygonLayer::LaneConnector,
    ];

    /// The JSON key.
    pub fn name(self) -> &'static str {
        match self {
            PolygonLayer::DrivableArea => "drivable_area",
            PolygonLayer::RoadSegment => "road_segment",
            PolygonLayer::RoadBlock => "road_block",
            PolygonLayer::Lane => "lane",
            PolygonLayer::PedCrossing => "ped_crossing",
            PolygonLayer::Walkway => "walkway",
            PolygonLayer::StopLine => "stop_line",
            PolygonLayer::CarparkArea => "carpark_area",
            PolygonLayer::LaneConnector => "lane_connector",
        }
    }
}

/// The line layers of the map expansion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum LineLayer {
    /// `road_divider`
    RoadDivider,
    /// `lane_divider`
    LaneDivider,
    /// `traffic_light`
    TrafficLight,
}

impl LineLayer {
    /// All line layers.
    pub const ALL: [LineLayer; 3] = [
        LineLayer::RoadDivider,
        LineLayer::LaneDivider,
        LineLayer::TrafficLight,
    ];

    /// The JSON key.
    pub fn name(self) -> &'static str {
        match self {
            LineLayer::RoadDivider => "road_divider",
            LineLayer::LaneDivider => "lane_divider",
            LineLayer::TrafficLight => "traffic_light",
        }
    }
}

/// One polygon of a layer, in the global frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MapPolygon {
    /// The layer record's token.
    pub token: String,
    /// Exterior and holes (global m), as listed in the file (not re-oriented).
    pub polygon: Polygon<f64>,
    /// Bounding box of the exterior.
    pub bbox: Rect<f64>,
}

/// One line of a layer, in the global frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLine {
    /// The layer record's token.
    pub token: String,
    /// The polyline (global m), in node order.
    pub line: LineString<f64>,
    /// Bounding box.
    pub bbox: Rect<f64>,
}

/// Failure to read a map expansion file.
#[derive(Debug, thiserror::Error)]
pub enum MapExpansionError {
    /// The file could not be opened.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid JSON or lacks a required key (serde names the key, line and column).
    #[error("{}: {message}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message.
        message: String,
    },
    /// The `version` is older than 1.3.
    #[error("{}: outdated map version {found:?} (need \"1.3\" or later)", path.display())]
    OutdatedVersion {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: String,
    },
    /// A record refers to a node, line or polygon that does not exist, or has too few nodes.
    #[error("{}: {layer} record {token}: {message}", path.display())]
    BadRecord {
        /// The file.
        path: PathBuf,
        /// The layer (`lane`, `polygon`, `line`, …).
        layer: &'static str,
        /// The record token.
        token: String,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
struct RawNode {
    token: String,
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct RawLine {
    token: String,
    node_tokens: Vec<String>,
}

#[derive(Deserialize)]
struct RawHole {
    node_tokens: Vec<String>,
}

#[derive(Deserialize)]
struct RawPolygon {
    token: String,
    exterior_node_tokens: Vec<String>,
    #[serde(default)]
    holes: Vec<RawHole>,
}

#[derive(Deserialize)]
struct PolygonRecord {
    token: String,
    polygon_token: String,
}

#[derive(Deserialize)]
struct LaneRecord {
    token: String,
    polygon_token: String,
    #[allow(dead_code)]
    left_lane_divider_segments: IgnoredAny,
    #[allow(dead_code)]
    right_lane_divider_segments: IgnoredAny,
}

#[derive(Deserialize)]
struct MultiPolygonRecord {
    token: String,
    polygon_tokens: Vec<String>,
}

#[derive(Deserialize)]
struct LineRecord {
    token: String,
    line_token: String,
}

#[derive(Deserialize)]
#[allow(dead_code)]
struct RawMap {
    version: String,
    canvas_edge: [f64; 2],
    node: Vec<RawNode>,
    line: Vec<RawLine>,
    polygon: Vec<RawPolygon>,
    drivable_area: Vec<MultiPolygonRecord>,
    road_segment: Vec<PolygonRecord>,
    road_block: Vec<PolygonRecord>,
    lane: Vec<LaneRecord>,
    ped_crossing: Vec<PolygonRecord>,
    walkway: Vec<PolygonRecord>,
    stop_line: Vec<PolygonRecord>,
    carpark_area: Vec<PolygonRecord>,
    lane_connector: Vec<PolygonRecord>,
    road_divider: Vec<LineRecord>,
    lane_divider: Vec<LineRecord>,
    traffic_light: Vec<LineRecord>,
    arcline_path_3: IgnoredAny,
    connectivity: IgnoredAny,
}

/// One location's map expansion, geometry resolved.
#[derive(Debug, Clone)]
pub struct MapExpansion {
    /// The location (file stem).
    pub location: String,
    /// The file's `version`.
    pub version: String,
    /// `canvas_edge` `[w, h]` (m).
    pub canvas_edge: [f64; 2],
    polygons: [Vec<MapPolygon>; 9],
    lines: [Vec<MapLine>; 3],
}

impl MapExpansion {
    /// Path of `maps/expansion/<location>.json`.
    pub fn path(root: &Path, location: &str) -> PathBuf {
        root.join("maps")
            .join("expansion")
            .join(format!("{location}.json"))
    }

    /// Reads `maps/expansion/<location>.json` under the dataroot.
    pub fn load(root: &Path, location: &str) -> Result<Self, MapExpansionError> {
        Self::read(&Self::path(root, location), location)
    }

    /// Reads a map expansion file.
    pub fn read(path: &Path, location: &str) -> Result<Self, MapExpansionError> {
        let raw = read_raw(path)?;
        let g = Geometry::build(path, &raw)?;
        let mut drivable = Vec::new();
        for r in &raw.drivable_area {
            for pt in &r.polygon_tokens {
                drivable.push(g.polygon_of(PolygonLayer::DrivableArea, &r.token, pt)?);
            }
        }
        let lanes = raw
            .lane
            .iter()
            .map(|r| g.polygon_of(PolygonLayer::Lane, &r.token, &r.polygon_token))
            .collect::<Result<Vec<_>, _>>()?;
        let polygons = [
            drivable,
            g.simple(PolygonLayer::RoadSegment, &raw.road_segment)?,
            g.simple(PolygonLayer::RoadBlock, &raw.road_block)?,
            lanes,
            g.simple(PolygonLayer::PedCrossing, &raw.ped_crossing)?,
            g.simple(PolygonLayer::Walkway, &raw.walkway)?,
            g.simple(PolygonLayer::StopLine, &raw.stop_line)?,
            g.simple(PolygonLayer::CarparkArea, &raw.carpark_area)?,
            g.simple(PolygonLayer::LaneConnector, &raw.lane_connector)?,
        ];
        let lines = [
            g.line_layer(LineLayer::RoadDivider, &raw.road_divider)?,
            g.line_layer(LineLayer::LaneDivider, &raw.lane_divider)?,
            g.line_layer(LineLayer::TrafficLight, &raw.traffic_light)?,
        ];
        Ok(Self {
            location: location.to_owned(),
            version: raw.version,
            canvas_edge: raw.canvas_edge,
            polygons,
            lines,
        })
    }

    /// The polygons of a layer, in file order.
    pub fn polygons(&self, layer: PolygonLayer) -> &[MapPolygon] {
        &self.polygons[layer as usize]
    }

    /// The lines of a layer, in file order.
    pub fn lines(&self, layer: LineLayer) -> &[MapLine] {
        &self.lines[layer as usize]
    }
}

/// The file parsed, version 1.3 or later.
fn read_raw(path: &Path) -> Result<RawMap, MapExpansionError> {
    let file = File::open(path).map_err(|source| MapExpansionError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: RawMap =
        serde_json::from_reader(BufReader::with_capacity(1 << 20, file)).map_err(|e| {
            MapExpansionError::Json {
                path: path.to_path_buf(),
                message: e.to_string(),
            }
        })?;
    if raw.version.as_str() < "1.3" {
        return Err(MapExpansionError::OutdatedVersion {
            path: path.to_path_buf(),
            found: raw.version,
        });
    }
    Ok(raw)
}

/// A file's nodes, lines and polygons by token, from which the layers' records are resolved.
struct Geometry<'a> {
    path: &'a Path,
    lines_by_token: HashMap<&'a str, LineString<f64>>,
    polygons_by_token: HashMap<&'a str, Polygon<f64>>,
}

impl<'a> Geometry<'a> {
    /// Every line (at least 2 nodes) and polygon (at least 3 exterior nodes) of `raw`.
    fn build(path: &'a Path, raw: &'a RawMap) -> Result<Self, MapExpansionError> {
        let nodes: HashMap<&str, Coord<f64>> = raw
            .node
            .iter()
            .map(|n| (n.token.as_str(), Coord { x: n.x, y: n.y }))
            .collect();
        let coords = |layer: &'static str,
                      owner: &str,
                      tokens: &[String]|
         -> Result<Vec<Coord<f64>>, MapExpansionError> {
            tokens
                .iter()
                .map(|t| {
                    nodes
                        .get(t.as_str())
                        .copied()
                        .ok_or_else(|| bad(path, layer, owner, format!("missing node {t:?}")))
                })
                .collect()
        };
        let mut lines_by_token = HashMap::with_capacity(raw.line.len());
        for l in &raw.line {
            let c = coords("line", &l.token, &l.node_tokens)?;
            if c.len() < 2 {
                return Err(bad(
                    path,
                    "line",
                    &l.token,
                    format!("{} node(s), need at least 2", c.len()),
                ));
            }
            lines_by_token.insert(l.token.as_str(), LineString::new(c));
        }
        let mut polygons_by_token = HashMap::with_capacity(raw.polygon.len());
        for p in &raw.polygon {
            let ext = coords("polygon", &p.token, &p.exterior_node_tokens)?;
            if ext.len() < 3 {
                return Err(bad(
                    path,
                    "polygon",
                    &p.token,
                    format!("{} exterior node(s), need at least 3", ext.len()),
                ));
            }
            let holes = p
                .holes
                .iter()
                .map(|h| coords("polygon", &p.token, &h.node_tokens).map(LineString::new))
                .collect::<Result<Vec<_>, _>>()?;
            polygons_by_token.insert(p.token.as_str(), Polygon::new(LineString::new(ext), holes));
        }
        Ok(Self {
            path,
            lines_by_token,
            polygons_by_token,
        })
    }

    /// The record `owner` of `layer` pointing at polygon `pt`.
    fn polygon_of(
        &self,
        layer: PolygonLayer,
        owner: &str,
        pt: &str,
    ) -> Result<MapPolygon, MapExpansionError> {
        let polygon = self.polygons_by_token.get(pt).cloned().ok_or_else(|| {
            bad(
                self.path,
                layer.name(),
                owner,
                format!("missing polygon {pt:?}"),
            )
        })?;
        let bbox = polygon
            .exterior()
            .bounding_rect()
            .ok_or_else(|| bad(self.path, layer.name(), owner, "empty polygon".into()))?;
        Ok(MapPolygon {
            token: owner.to_owned(),
            polygon,
            bbox,
        })
    }

    /// A layer whose records each point at one polygon.
    fn simple(
        &self,
        layer: PolygonLayer,
        recs: &[PolygonRecord],
    ) -> Result<Vec<MapPolygon>, MapExpansionError> {
        recs.iter()
            .map(|r| self.polygon_of(layer, &r.token, &r.polygon_token))
            .collect()
    }

    /// A layer whose records each point at one line.
    fn line_layer(
        &self,
        layer: LineLayer,
        recs: &[LineRecord],
    ) -> Result<Vec<MapLine>, MapExpansionError> {
        recs.iter()
            .map(|r| {
                let line = self
                    .lines_by_token
                    .get(r.line_token.as_str())
                    .cloned()
                    .ok_or_else(|| {
                        bad(
                            self.path,
                            layer.name(),
                            &r.token,
                            format!("missing line {:?}", r.line_token),
                        )
                    })?;
                let bbox = line
                    .bounding_rect()
                    .ok_or_else(|| bad(self.path, layer.name(), &r.token, "empty line".into()))?;
                Ok(MapLine {
                    token: r.token.clone(),
                    line,
                    bbox,
                })
            })
            .collect()
    }
}

fn bad(path: &Path, layer: &'static str, token: &str, message: String) -> MapExpansionError {
    MapExpansionError::BadRecord {
        path: path.to_path_buf(),
        layer,
        token: token.to_owned(),
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal(extra: &str) -> String {
        format!(
            r#"{{"version":"1.3","canvas_edge":[100,100],
            "node":[{{"token":"n1","x":0,"y":0}},{{"token":"n2","x":10,"y":0}},{{"token":"n3","x":10,"y":5}},{{"token":"n4","x":0,"y":5}}],
            "line":[{{"token":"l1","node_tokens":["n1","n2"]}}],
            "polygon":[{{"token":"p1","exterior_node_tokens":["n1","n2","n3","n4"],"holes":[]}}],
            "drivable_area":[{{"token":"d1","polygon_tokens":["p1","p1"]}}],
            "road_segment":[{{"token":"r1","polygon_token":"p1","is_intersection":false}}],
            "road_block":[],"lane":[{{"token":"la","polygon_token":"p1","left_lane_divider_segments":[],"right_lane_divider_segments":[]}}],
            "ped_crossing":[],"walkway":[],"stop_line":[],"carpark_area":[],"lane_connector":[],
            "road_divider":[{{"token":"rd","line_token":"l1"}}],"lane_divider":[],"traffic_light":[],
            "arcline_path_3":{{}},"connectivity":{{}}{extra}}}"#
        )
    }

    #[test]
    fn resolves_geometry_per_layer() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.json");
        std::fs::write(&p, minimal("")).unwrap();
        let m = MapExpansion::read(&p, "m").unwrap();
        assert_eq!(m.polygons(PolygonLayer::DrivableArea).len(), 2);
        let rs = &m.polygons(PolygonLayer::RoadSegment)[0];
        assert_eq!(rs.token, "r1");
        assert_eq!(rs.bbox.max(), Coord { x: 10.0, y: 5.0 });
        assert_eq!(m.polygons(PolygonLayer::Lane)[0].token, "la");
        let rd = &m.lines(LineLayer::RoadDivider)[0];
        assert_eq!(rd.line.0.len(), 2);
        assert!(m.lines(LineLayer::LaneDivider).is_empty());
    }

    #[test]
    fn missing_layer_key_and_old_version_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.json");
        std::fs::write(&p, minimal("").replace(r#""lane_connector":[],"#, "")).unwrap();
        let err = MapExpansion::read(&p, "m").unwrap_err().to_string();
        assert!(
            err.contains("lane_connector") && err.contains("m.json"),
            "{err}"
        );
        std::fs::write(
            &p,
            minimal("").replace(r#""version":"1.3""#, r#""version":"1.2""#),
        )
        .unwrap();
        assert!(matches!(
            MapExpansion::read(&p, "m"),
            Err(MapExpansionError::OutdatedVersion { .. })
        ));
        std::fs::write(
            &p,
            minimal("").replace(r#""n1","n2"]}],"#, r#""n1","nX"]}],"#),
        )
        .unwrap();
        let err = MapExpansion::read(&p, "m").unwrap_err().to_string();
        assert!(err.contains("nX") && err.contains("l1"), "{err}");
    }
}
