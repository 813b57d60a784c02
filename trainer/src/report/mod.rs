//! Reports: the Markdown report of a run (`<run>/report.md`, with the metric tables in the MomAD
//! paper's layout for every evaluated split and a loss-curve PNG, `<run>/loss.png`), and
//! side-by-side comparisons of several runs. Everything here returns data or writes files; the
//! CLI prints.
//!
//! | item | what |
//! |---|---|
//! | [`write_report`] | `<run>/report.md` + `<run>/loss.png` from `EvalResults`, the resolved config and `metrics.jsonl` |
//! | [`compare`] | Tables 1–3 with one row per model, per split |
//! | [`LossCurve`], [`write_loss_png`] | the loss history of a run and its chart |
//! | [`paper_layout`] | Table 1 / long-horizon / Table 3 blocks of one split |

pub mod chart_font;
pub mod chart_png;
pub mod comparison;
pub mod loss_curve;
pub mod loss_plot;
pub mod paper_layout;
pub mod report_error;
pub mod run_report;

pub use chart_font::ChartFont;
pub use comparison::compare;
pub use loss_curve::{LossCurve, LossPoint};
pub use loss_plot::{LossPlot, write_loss_png};
pub use report_error::ReportError;
pub use run_report::{load_run_config, write_report};
