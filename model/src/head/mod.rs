//! Detection and map heads (one sparse decoder, two layer kinds) and their layers.

pub mod box_encoder;
pub mod box_refinement;
pub mod center_heatmap_head;
pub mod decoupled_attention;
pub mod dense_depth_head;
pub mod det_head;
pub mod map_head;
pub mod polyline_encoder;
pub mod polyline_refinement;
pub mod positional_attention;
pub mod sparse_head;
pub mod temporal_keys;

pub use box_encoder::{BoxAnchorEncoder, BoxAnchorEncoderConfig};
pub use box_refinement::{BoxPrediction, BoxRefinement, BoxRefinementConfig};
pub use center_heatmap_head::{CenterHeatmapHead, CenterHeatmapHeadConfig};
pub use decoupled_attention::{DecoupledAttention, DecoupledAttentionConfig};
pub use dense_depth_head::{DenseDepthHead, DenseDepthHeadConfig};
pub use det_head::{DetHead, DetHeadConfig, DetHeadInput, DetHeadOutput, DetLayer};
pub use map_head::{MapHead, MapHeadConfig, MapHeadInput, MapHeadOutput, MapLayer};
pub use polyline_encoder::{PolylineAnchorEncoder, PolylineAnchorEncoderConfig};
pub use polyline_refinement::{PolylinePrediction, PolylineRefinement, PolylineRefinementConfig};
pub use positional_attention::{PositionalAttention, PositionalAttentionConfig};
pub use sparse_head::{
    AnchorEncoder, SparseHead, SparseHeadCommon, SparseHeadInput, SparseHeadOutput, SparseLayer,
    SparsePrediction,
};
