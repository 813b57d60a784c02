//! Two-stage pipelines (`momad pipeline --config FILE`): stage 1 (perception), then one or more
//! stage-2 runs initialised from it (e.g. the `momad` and `sparsedrive` variants), each evaluated,
//! and a comparison report in the paper's layout.
//!
//! | item | what |
//! |---|---|
//! | [`PipelineSpec`] | the pipeline file (format in [`pipeline_spec`]) |
//! | [`PipelinePlan`] | every run of a pipeline resolved through the config loader, before anything runs |

pub mod pipeline_plan;
pub mod pipeline_spec;

pub use pipeline_plan::{COMPARISON_FILE, PipelinePlan};
pub use pipeline_spec::{PipelineError, PipelineSpec, StageTwoRun};
