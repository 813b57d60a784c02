//! The nuScenes detection result JSON (`{"meta": …, "results": {token: [box, …]}}`), so that
//! momad's predictions can be fed to the official devkit (`nuscenes.eval.detection.evaluate`).
//!
//! Samples are written in the order given (the devkit flattens predictions in the JSON's order
//! for a predefined split, which decides score ties). Floats are written with the shortest
//! round-trip representation, so Python reads back the exact `f64` values.

use std::io::Write;

use serde::ser::{SerializeMap, SerializeStruct};
use serde::{Deserialize, Serialize, Serializer};

use super::detection::{DetectionPrediction, DetectionSample};
use super::metrics_error::MetricsError;

/// The result file's `meta` block (which sensors the method used).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DetectionResultsMeta {
    /// Cameras used.
    pub use_camera: bool,
    /// Lidar used.
    pub use_lidar: bool,
    /// Radar used.
    pub use_radar: bool,
    /// HD map used.
    pub use_map: bool,
    /// External data used.
    pub use_external: bool,
}

impl Default for DetectionResultsMeta {
    /// A camera-only method (momad).
    fn default() -> Self {
        Self {
            use_camera: true,
            use_lidar: false,
            use_radar: false,
            use_map: false,
            use_external: false,
        }
    }
}

struct ResultBox<'a> {
    token: &'a str,
    pred: &'a DetectionPrediction,
}

impl Serialize for ResultBox<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let p = self.pred;
        let mut st = s.serialize_struct("DetectionBox", 8)?;
        st.serialize_field("sample_token", self.token)?;
        st.serialize_field("translation", &p.translation)?;
        st.serialize_field("size", &p.size_wlh)?;
        st.serialize_field("rotation", &p.rotation_wxyz)?;
        st.serialize_field("velocity", &p.velocity_xy)?;
        st.serialize_field("detection_name", p.class.name())?;
        st.serialize_field("detection_score", &p.score)?;
        st.serialize_field("attribute_name", &p.attribute)?;
        st.end()
    }
}

struct ResultMap<'a>(&'a [DetectionSample]);

impl Serialize for ResultMap<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for sample in self.0 {
            let boxes: Vec<ResultBox<'_>> = sample
                .predictions
                .iter()
                .map(|pred| ResultBox {
                    token: &sample.token,
                    pred,
                })
                .collect();
            map.serialize_entry(&sample.token, &boxes)?;
        }
        map.end()
    }
}

struct ResultFile<'a> {
    meta: DetectionResultsMeta,
    samples: ResultMap<'a>,
}

impl Serialize for ResultFile<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("Results", 2)?;
        st.serialize_field("meta", &self.meta)?;
        st.serialize_field("results", &self.samples)?;
        st.end()
    }
}

/// Writes the devkit result JSON for `samples` (their predictions; GT is ignored).
///
/// # Errors
/// [`MetricsError::NonFinite`] for any non-finite number (JSON cannot carry NaN, and the devkit
/// rejects NaN translations, sizes, rotations and scores), [`MetricsError::DuplicateSample`],
/// [`MetricsError::Write`] when the writer fails.
pub fn write_detection_results<W: Write>(
    writer: W,
    meta: DetectionResultsMeta,
    samples: &[DetectionSample],
) -> Result<(), MetricsError> {
    let mut seen = std::collections::BTreeSet::new();
    for s in samples {
        if !seen.insert(s.token.as_str()) {
            return Err(MetricsError::DuplicateSample {
                token: s.token.clone(),
            });
        }
        for p in &s.predictions {
            let fields: [(&'static str, &[f64]); 5] = [
                ("translation", &p.translation),
                ("size", &p.size_wlh),
                ("rotation", &p.rotation_wxyz),
                ("velocity", &p.velocity_xy),
                ("detection_score", std::slice::from_ref(&p.score)),
            ];
            for (field, vals) in fields {
                if let Some(&value) = vals.iter().find(|v| !v.is_finite()) {
                    return Err(MetricsError::NonFinite {
                        token: s.token.clone(),
                        field,
                        value,
                    });
                }
            }
        }
    }
    serde_json::to_writer(
        writer,
        &ResultFile {
            meta,
            samples: ResultMap(samples),
        },
    )
    .map_err(|e| MetricsError::Write {
        what: "detection results",
        message: e.to_string(),
    })
}

/// [`write_detection_results`] into a string.
///
/// # Errors
/// As [`write_detection_results`].
pub fn detection_results_json(
    meta: DetectionResultsMeta,
    samples: &[DetectionSample],
) -> Result<String, MetricsError> {
    let mut buf = Vec::new();
    write_detection_results(&mut buf, meta, samples)?;
    String::from_utf8(buf).map_err(|e| MetricsError::Write {
        what: "detection results",
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use momad_dataloader::classes::DetClass;

    use super::*;

    fn sample(token: &str, score: f64) -> DetectionSample {
        DetectionSample {
            token: token.to_string(),
            ego_translation: [0.0; 3],
            gt: vec![],
            bicycle_racks: vec![],
            predictions: vec![DetectionPrediction {
                class: DetClass::TrafficCone,
                translation: [1.5, -2.0, 0.25],
                size_wlh: [0.4, 0.4, 1.0],
                rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
                velocity_xy: [0.0, 0.0],
                score,
                attribute: String::new(),
            }],
        }
    }

    #[test]
    fn writes_devkit_fields_in_sample_order() {
        let json = detection_results_json(
            DetectionResultsMeta::default(),
            &[sample("zz", 0.1 + 0.2), sample("aa", 0.5)],
        )
        .expect("finite input");
        // Sample order is kept (not sorted).
        assert!(json.find("\"zz\"").unwrap_or(usize::MAX) < json.find("\"aa\"").unwrap_or(0));
        let v: serde_json::Value = serde_json::from_str(&json).expect("valid JSON");
        let b = &v["results"]["zz"][0];
        assert_eq!(b["detection_name"], "traffic_cone");
        assert_eq!(b["sample_token"], "zz");
        assert_eq!(b["size"][2], 1.0);
        assert_eq!(b["attribute_name"], "");
        // Round-trip exactness of the score.
        assert_eq!(b["detection_score"].as_f64(), Some(0.1 + 0.2));
        assert_eq!(v["meta"]["use_camera"], true);
    }

    #[test]
    fn rejects_nan_velocity() {
        let mut s = sample("a", 0.5);
        s.predictions[0].velocity_xy[1] = f64::NAN;
        assert!(matches!(
            detection_results_json(DetectionResultsMeta::default(), &[s]),
            Err(MetricsError::NonFinite {
                field: "velocity",
                ..
            })
        ));
    }
}
