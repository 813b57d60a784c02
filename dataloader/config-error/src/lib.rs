//! [`ConfigValueError`]: a config value outside its allowed range, naming its full key.
//!
//! Every config section checks its own values (`DataConfig::validate` in the dataloader,
//! `ModelConfig::validate` and `PlannerConfig::validate` in the model, the worker's `[train]`
//! checks, the synthetic world's settings) and reports the first bad one with this type, so a
//! caller handles one error whichever section it came from. It lives in its own leaf crate
//! because the dataloader and the model are siblings that never depend on each other.

/// A config value outside its allowed range.
///
/// Displays as `"{key} {rule}, got {value}"`, e.g. `model.map.num_points must be ≥ 2, got 1`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key} {rule}, got {value}")]
pub struct ConfigValueError {
    /// Full key (`data.prefetch`, `model.det.num_anchors`, `planner.history_frames`).
    pub key: String,
    /// What is allowed (`must be >= 1`).
    pub rule: String,
    /// The offending value, as text.
    pub value: String,
}

impl ConfigValueError {
    /// A new error for `key`.
    pub fn new(key: impl Into<String>, rule: impl Into<String>, value: impl ToString) -> Self {
        Self {
            key: key.into(),
            rule: rule.into(),
            value: value.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_key_the_rule_and_the_value() {
        let e = ConfigValueError::new("model.map.num_points", "must be ≥ 2", 1);
        assert_eq!(e.to_string(), "model.map.num_points must be ≥ 2, got 1");
        assert_eq!(e.key, "model.map.num_points");
        assert_eq!(e.value, "1");
    }
}
