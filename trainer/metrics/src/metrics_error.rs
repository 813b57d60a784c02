//! Errors of the evaluation metrics: malformed inputs, named by sample token and field.

use thiserror::Error;

/// An input the metrics cannot evaluate. Every variant names the sample token (and, where it
/// applies, the field) so the offending prediction can be found; none of them is transient, so a
/// retry with the same inputs fails the same way.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MetricsError {
    /// A predicted plan does not have the configured number of steps.
    #[error(
        "sample {token}: the predicted plan has {got} steps, the evaluation expects {expected}"
    )]
    PlanLength {
        /// Sample token.
        token: String,
        /// Steps the evaluation is configured for.
        expected: usize,
        /// Steps in the plan.
        got: usize,
    },
    /// The ground-truth ego future is shorter than the evaluated horizon.
    #[error("sample {token}: the GT ego future has {got} steps, the evaluation needs {expected}")]
    GtLength {
        /// Sample token.
        token: String,
        /// Steps the evaluation needs.
        expected: usize,
        /// Steps present.
        got: usize,
    },
    /// A collision GT does not have one box list per evaluated step.
    #[error(
        "sample {token}: the collision GT has {got} future steps, the evaluation needs {expected}"
    )]
    CollisionStepCount {
        /// Sample token.
        token: String,
        /// Steps the evaluation needs.
        expected: usize,
        /// Steps present.
        got: usize,
    },
    /// The numbers of samples and plans differ.
    #[error("{samples} samples but {plans} predicted plans")]
    PlanCount {
        /// Number of samples.
        samples: usize,
        /// Number of plans.
        plans: usize,
    },
    /// The planning horizon is not a positive even number of 0.5 s steps.
    #[error(
        "planning horizon of {steps} steps is not a positive multiple of 2 (whole seconds at 2 Hz)"
    )]
    PlanningSteps {
        /// Configured steps.
        steps: usize,
    },
    /// Two samples share a token.
    #[error("sample token {token} appears twice")]
    DuplicateSample {
        /// The repeated token.
        token: String,
    },
    /// A numeric field is NaN or infinite where the devkit requires a finite value.
    #[error("sample {token}: {field} must be finite, got {value}")]
    NonFinite {
        /// Sample token.
        token: String,
        /// Field name (`translation`, `size`, `rotation`, `detection_score`, `velocity`, …).
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A box size is not strictly positive (the devkit's scale-IoU assertion).
    #[error("sample {token}: box size must be > 0 in every dimension, got {size:?}")]
    NonPositiveSize {
        /// Sample token.
        token: String,
        /// The `[w, l, h]` size.
        size: [f64; 3],
    },
    /// An attribute name outside the 8 nuScenes attributes (and not empty).
    #[error("sample {token}: unknown attribute name {name:?}")]
    UnknownAttribute {
        /// Sample token.
        token: String,
        /// The name.
        name: String,
    },
    /// More predicted boxes in one sample than the devkit accepts.
    #[error("sample {token}: {count} predicted boxes, the devkit accepts at most {max}")]
    TooManyBoxes {
        /// Sample token.
        token: String,
        /// Boxes given.
        count: usize,
        /// The limit (`max_boxes_per_sample`).
        max: usize,
    },
    /// A motion prediction's modes do not all have the same number of steps, or none.
    #[error("sample {token}: motion prediction {index} has malformed modes ({detail})")]
    MotionModes {
        /// Sample token.
        token: String,
        /// Index of the prediction in its sample.
        index: usize,
        /// What is wrong.
        detail: String,
    },
    /// A map polyline has fewer than two points.
    #[error("sample {token}: map {what} {index} has {points} points, at least 2 are needed")]
    MapPolyline {
        /// Sample token.
        token: String,
        /// `prediction` or `ground truth`.
        what: &'static str,
        /// Index in its list.
        index: usize,
        /// Number of points.
        points: usize,
    },
    /// Writing a result file failed.
    #[error("writing {what}: {message}")]
    Write {
        /// What was being written.
        what: &'static str,
        /// The underlying error.
        message: String,
    },
}
