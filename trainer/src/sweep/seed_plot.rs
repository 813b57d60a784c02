//! The over-seeds PNG of a sweep split (`summary-<split>.png`): L2, collision rate and TPC
//! (planning Avg, VAD protocol) per grid point, each point's seed mean with its 95 %
//! t-interval as an error bar (a dot alone where one seed is done). The points sit at evenly
//! spaced positions in grid order, labelled with their values (the paper's tables are
//! categorical too).

use std::path::Path;

use plotters::prelude::*;

use super::seed_summary::{SEED_COLUMNS, SeedStat, SeedSummary};
use super::sweep_summary::SUMMARY_COLUMNS;
use crate::report::ReportError;
use crate::report::chart_font::{ChartFont, FONT_FAMILY};
use crate::report::chart_png::{encode_rgb_png, plot_err};

/// Width of the chart (px).
pub const SEED_PNG_WIDTH: u32 = 1200;
/// Height of the chart (px).
pub const SEED_PNG_HEIGHT: u32 = 420;
/// The [`SEED_COLUMNS`] positions drawn: L2, collision, TPC.
const PANELS: [usize; 3] = [2, 3, 4];
const MEAN_COLOR: RGBColor = RGBColor(30, 80, 200);

/// File name of the over-seeds chart of `split` in the sweep root.
pub fn seed_png_file(split: &str) -> String {
    let safe: String = split
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("summary-{safe}.png")
}

/// What was drawn: per panel, per group, the statistic (`None` where nothing was evaluated).
pub type SeedPlotData = Vec<Vec<Option<SeedStat>>>;

/// Draws `split` of `seeds` into `path`; returns what it drew.
///
/// # Errors
/// [`ReportError::Plot`] when drawing or encoding fails, [`ReportError::Io`] when the file
/// cannot be written.
pub fn write_seed_png(
    seeds: &SeedSummary<'_>,
    split: &str,
    path: &Path,
) -> Result<SeedPlotData, ReportError> {
    let text = ChartFont::system().is_some();
    let stats: Vec<Vec<Option<SeedStat>>> =
        seeds.groups.iter().map(|g| seeds.stats(g, split)).collect();
    let data: SeedPlotData = PANELS
        .iter()
        .map(|&p| stats.iter().map(|s| s[p]).collect())
        .collect();
    let labels: Vec<String> = seeds.groups.iter().map(|g| seeds.label(g)).collect();
    let n = seeds.groups.len().max(1);
    let (w, h) = (SEED_PNG_WIDTH, SEED_PNG_HEIGHT);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let panels = root.split_evenly((1, PANELS.len()));
        for ((area, series), &p) in panels.iter().zip(&data).zip(&PANELS) {
            let name = SUMMARY_COLUMNS[SEED_COLUMNS[p]].0;
            let (lo, hi) = series
                .iter()
                .flatten()
                .flat_map(|s| {
                    let (a, b) = s.interval.unwrap_or((s.mean, s.mean));
                    [a, b]
                })
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
            let pad = if hi > lo { 0.1 * (hi - lo) } else { 0.5 };
            let mut builder = ChartBuilder::on(area);
            builder.margin(12);
            if text {
                builder
                    .caption(format!("{name}, split {split}"), (FONT_FAMILY, 18))
                    .x_label_area_size(40)
                    .y_label_area_size(52);
            }
            let mut chart = builder
                .build_cartesian_2d(-0.5..(n as f64 - 0.5), (lo - pad)..(hi + pad))
                .map_err(|e| plot_err(path, e))?;
            let mut mesh = chart.configure_mesh();
            let label_of = |x: &f64| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            };
            if text {
                mesh.x_labels(n)
                    .x_label_formatter(&label_of)
                    .label_style((FONT_FAMILY, 12));
            } else {
                mesh.x_labels(0).y_labels(0).label_style((FONT_FAMILY, 12));
            }
            mesh.disable_x_mesh()
                .draw()
                .map_err(|e| plot_err(path, e))?;
            chart
                .draw_series(series.iter().enumerate().filter_map(|(i, s)| {
                    let s = (*s)?;
                    let (a, b) = s.interval?;
                    Some(ErrorBar::new_vertical(
                        i as f64,
                        a,
                        s.mean,
                        b,
                        MEAN_COLOR.stroke_width(2),
                        12,
                    ))
                }))
                .map_err(|e| plot_err(path, e))?;
            chart
                .draw_series(series.iter().enumerate().filter_map(|(i, s)| {
                    s.map(|s| Circle::new((i as f64, s.mean), 4, MEAN_COLOR.filled()))
                }))
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    let png = encode_rgb_png(buf, w, h, path)?;
    std::fs::write(path, &png).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(data)
}
