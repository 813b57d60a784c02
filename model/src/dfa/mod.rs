//! Deformable feature aggregation (spec §2): key points around instances, their projection into
//! the cameras, and sparse multi-level bilinear sampling with attention weights.

pub mod deformable_aggregation;
pub mod feature_maps;
pub mod key_points;
pub mod sampling_plan;

pub use deformable_aggregation::{
    CameraGeometry, DeformableAggregation, DeformableAggregationConfig, DeformableAggregationInput,
};
pub use feature_maps::FeatureMaps;
pub use key_points::{
    BoxKeyPoints, BoxKeyPointsConfig, PolylineKeyPoints, PolylineKeyPointsConfig, project_points,
};
pub use sampling_plan::{SamplingPlan, aggregate_dense, aggregate_sparse};
