//! [`LossCurve`]: the training loss of a run read back from its `metrics.jsonl`.

use std::collections::BTreeMap;
use std::path::Path;

use super::ReportError;

/// Keys of a `metrics.jsonl` line that are not loss terms.
const NON_TERM_KEYS: [&str; 7] = [
    "step",
    "loss",
    "lr",
    "grad_norm",
    "skipped",
    "samples",
    "samples_per_s",
];

/// One logged step.
#[derive(Debug, Clone, PartialEq)]
pub struct LossPoint {
    /// Optimiser step (1-based, as logged).
    pub step: u64,
    /// Total loss (`None` when it was not finite).
    pub loss: Option<f64>,
    /// Whether the step was skipped (non-finite loss or gradients).
    pub skipped: bool,
    /// Sum of the loss terms of each group (`det`, `map`, `motion`, …) that were finite.
    pub groups: BTreeMap<String, f64>,
}

/// The loss history of a run, one point per step (the last record wins when a step was logged
/// twice, e.g. re-run after a restart from a checkpoint).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LossCurve {
    /// Points by ascending step.
    pub points: Vec<LossPoint>,
    /// Lines that were not JSON objects with a numeric `step` (e.g. a line cut by a crash).
    pub malformed_lines: usize,
}

/// The group of a loss-term key: the text before `_loss` (`det_loss_box_0` → `det`), or before
/// the first `_` for keys without `_loss`.
pub fn term_group(key: &str) -> &str {
    match key.find("_loss") {
        Some(i) if i > 0 => &key[..i],
        _ => key.split('_').next().unwrap_or(key),
    }
}

fn is_term_key(key: &str) -> bool {
    !NON_TERM_KEYS.contains(&key) && !key.ends_with("_ms") && key != "time_s"
}

impl LossCurve {
    /// Parses `metrics.jsonl` text.
    pub fn parse(text: &str) -> Self {
        let mut by_step: BTreeMap<u64, LossPoint> = BTreeMap::new();
        let mut malformed_lines = 0;
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let Ok(serde_json::Value::Object(obj)) =
                serde_json::from_str::<serde_json::Value>(line)
            else {
                malformed_lines += 1;
                continue;
            };
            let Some(step) = obj.get("step").and_then(serde_json::Value::as_u64) else {
                malformed_lines += 1;
                continue;
            };
            let loss = obj
                .get("loss")
                .and_then(serde_json::Value::as_f64)
                .filter(|v| v.is_finite());
            let skipped = obj
                .get("skipped")
                .and_then(serde_json::Value::as_bool)
                .unwrap_or(false);
            let mut groups: BTreeMap<String, f64> = BTreeMap::new();
            for (key, value) in &obj {
                if !is_term_key(key) {
                    continue;
                }
                if let Some(v) = value.as_f64().filter(|v| v.is_finite()) {
                    *groups.entry(term_group(key).to_string()).or_insert(0.0) += v;
                }
            }
            by_step.insert(
                step,
                LossPoint {
                    step,
                    loss,
                    skipped,
                    groups,
                },
            );
        }
        Self {
            points: by_step.into_values().collect(),
            malformed_lines,
        }
    }

    /// Reads `path`; a missing file is an empty curve.
    ///
    /// # Errors
    /// [`ReportError::Io`] when the file exists but cannot be read.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        match std::fs::read_to_string(path) {
            Ok(text) => Ok(Self::parse(&text)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(ReportError::Io {
                path: path.to_path_buf(),
                source,
            }),
        }
    }

    /// Term groups present in any point, sorted.
    pub fn group_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self
            .points
            .iter()
            .flat_map(|p| p.groups.keys().cloned())
            .collect();
        names.sort();
        names.dedup();
        names
    }

    /// Steps that were skipped.
    pub fn skipped_steps(&self) -> Vec<u64> {
        self.points
            .iter()
            .filter(|p| p.skipped)
            .map(|p| p.step)
            .collect()
    }

    /// Mean of the finite losses of the last `n` logged steps (`None` without any).
    pub fn tail_mean(&self, n: usize) -> Option<f64> {
        let tail: Vec<f64> = self
            .points
            .iter()
            .rev()
            .take(n)
            .filter_map(|p| p.loss)
            .collect();
        (!tail.is_empty()).then(|| tail.iter().sum::<f64>() / tail.len() as f64)
    }

    /// Whether any point has a finite loss.
    pub fn has_loss(&self) -> bool {
        self.points.iter().any(|p| p.loss.is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_terms_and_keeps_the_last_record_per_step() {
        let text = r#"{"step":1,"loss":10.0,"lr":0.1,"grad_norm":3.0,"skipped":false,"samples":2,"samples_per_s":4.0,"det_loss_box_0":2.0,"det_loss_cls_0":1.5,"map_loss_line_0":4.0,"plan_loss_reg":0.5,"step_ms":10.0,"forward_ms":3.0,"time_s":17.0}
{"step":2,"loss":null,"lr":0.1,"grad_norm":null,"skipped":true,"det_loss_box_0":null,"map_loss_line_0":3.0}
{"step":3,"loss":8.0
{"step":1,"loss":9.0,"skipped":false,"det_loss_box_0":1.0}
"#;
        let c = LossCurve::parse(text);
        assert_eq!(c.malformed_lines, 1);
        assert_eq!(c.points.len(), 2);
        assert_eq!(c.points[0].loss, Some(9.0), "the re-logged step 1 wins");
        assert_eq!(
            c.points[0].groups,
            BTreeMap::from([("det".to_string(), 1.0)])
        );
        assert_eq!(c.points[1].loss, None);
        assert!(c.points[1].skipped);
        assert_eq!(
            c.points[1].groups,
            BTreeMap::from([("map".to_string(), 3.0)])
        );
        assert_eq!(c.skipped_steps(), vec![2]);
        assert_eq!(c.tail_mean(5), Some(9.0));

        let first = LossCurve::parse(text.lines().next().unwrap_or_default());
        let g = &first.points[0].groups;
        assert_eq!(g.get("det"), Some(&3.5));
        assert_eq!(g.get("map"), Some(&4.0));
        assert_eq!(g.get("plan"), Some(&0.5));
        assert_eq!(
            g.len(),
            3,
            "timings, lr and counters are not loss terms: {g:?}"
        );
        assert_eq!(first.group_names(), vec!["det", "map", "plan"]);
    }

    #[test]
    fn term_groups() {
        assert_eq!(term_group("det_loss_box_0"), "det");
        assert_eq!(term_group("motion_loss_cls"), "motion");
        assert_eq!(term_group("denoise_mse"), "denoise");
        assert_eq!(term_group("loss_x"), "loss");
    }

    #[test]
    fn missing_file_is_an_empty_curve() {
        let c = LossCurve::read(Path::new("/nonexistent/metrics.jsonl"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(c.points.is_empty());
        assert!(!c.has_loss());
        assert_eq!(c.tail_mean(10), None);
    }
}
