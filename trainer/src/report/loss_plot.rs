//! The loss-curve PNG of a run: total loss against step, the main loss-term groups as thinner
//! lines, skipped steps marked with red crosses along the bottom. Drawn with plotters into an RGB
//! buffer and encoded as PNG with `image`, so the file depends only on the curve (and the font).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::ReportError;
use super::chart_font::{ChartFont, FONT_FAMILY};
use super::chart_png::{encode_rgb_png, plot_err};
use super::loss_curve::LossCurve;

/// Width of the chart (px).
pub const LOSS_PNG_WIDTH: u32 = 960;
/// Height of the chart (px).
pub const LOSS_PNG_HEIGHT: u32 = 540;

/// Line colours of the term groups, in [`LossCurve::group_names`] order (cycled).
const GROUP_COLORS: [RGBColor; 6] = [
    RGBColor(230, 140, 20),
    RGBColor(40, 160, 60),
    RGBColor(150, 60, 190),
    RGBColor(20, 170, 190),
    RGBColor(190, 150, 30),
    RGBColor(120, 120, 120),
];
const TOTAL_COLOR: RGBColor = RGBColor(30, 80, 200);
const SKIPPED_COLOR: RGBColor = RGBColor(220, 30, 30);

/// What [`write_loss_png`] drew.
#[derive(Debug, Clone, PartialEq)]
pub struct LossPlot {
    /// The PNG.
    pub path: PathBuf,
    /// Whether the chart has text (caption, axis labels, legend): only with a font.
    pub text: bool,
    /// Steps with a finite total loss that were drawn.
    pub points: usize,
    /// The term groups drawn.
    pub groups: Vec<String>,
    /// Skipped steps marked.
    pub skipped: usize,
}

/// Draws `curve` into `path` (PNG, [`LOSS_PNG_WIDTH`] × [`LOSS_PNG_HEIGHT`]). With `font` the
/// chart has a caption, axis labels and a legend; without, only lines, markers and the grid.
///
/// # Errors
/// [`ReportError::EmptyCurve`] when no step has a finite loss; [`ReportError::Plot`] when drawing
/// or encoding fails; [`ReportError::Io`] when the file cannot be written.
pub fn write_loss_png(
    curve: &LossCurve,
    path: &Path,
    font: Option<&ChartFont>,
) -> Result<LossPlot, ReportError> {
    let png = render_loss_png(curve, path, font.is_some())?;
    std::fs::write(path, &png.0).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(png.1)
}

/// One line per term group.
type Series = Vec<(String, Vec<(f64, f64)>)>;

/// The total loss and the per-group series of `curve` as `(step, value)` points.
fn curve_series(curve: &LossCurve, path: &Path) -> Result<(Vec<(f64, f64)>, Series), ReportError> {
    let total: Vec<(f64, f64)> = curve
        .points
        .iter()
        .filter_map(|p| p.loss.map(|l| (p.step as f64, l)))
        .collect();
    if total.is_empty() {
        return Err(ReportError::EmptyCurve {
            path: path.to_path_buf(),
        });
    }
    let groups = curve.group_names();
    let series: Vec<(String, Vec<(f64, f64)>)> = groups
        .iter()
        .map(|g| {
            let pts = curve
                .points
                .iter()
                .filter_map(|p| p.groups.get(g).map(|&v| (p.step as f64, v)))
                .collect();
            (g.clone(), pts)
        })
        .collect();
    Ok((total, series))
}

/// `(x0, x1, y0, y1, pad)`: the chart's ranges over every point (y from 0 or below, padded by
/// 5 %; one step widened by ±1).
fn axis_ranges(
    curve: &LossCurve,
    total: &[(f64, f64)],
    series: &Series,
) -> (f64, f64, f64, f64, f64) {
    let values = total
        .iter()
        .chain(series.iter().flat_map(|(_, s)| s.iter()))
        .map(|&(_, v)| v);
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 1.0 };
    let (y0, y1) = (lo.min(0.0) - pad, hi + pad);
    let steps = curve.points.iter().map(|p| p.step as f64);
    let (x_lo, x_hi) = steps.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
        (lo.min(s), hi.max(s))
    });
    let (x0, x1) = if x_hi > x_lo {
        (x_lo, x_hi)
    } else {
        (x_lo - 1.0, x_hi + 1.0)
    };
    (x0, x1, y0, y1, pad)
}

/// Renders the PNG bytes (see [`write_loss_png`]); `path` only names the chart in errors and in
/// the returned [`LossPlot`].
fn render_loss_png(
    curve: &LossCurve,
    path: &Path,
    text: bool,
) -> Result<(Vec<u8>, LossPlot), ReportError> {
    let (total, series) = curve_series(curve, path)?;
    let skipped = curve.skipped_steps();

    let (x0, x1, y0, y1, pad) = axis_ranges(curve, &total, &series);

    let (w, h) = (LOSS_PNG_WIDTH, LOSS_PNG_HEIGHT);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(16);
        if text {
            builder
                .caption("Training loss", (FONT_FAMILY, 22))
                .x_label_area_size(44)
                .y_label_area_size(64);
        }
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(path, e))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("step")
                .y_desc("loss")
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style((FONT_FAMILY, 14));
        } else {
            mesh.x_labels(0).y_labels(0).label_style((FONT_FAMILY, 14));
        }
        mesh.draw().map_err(|e| plot_err(path, e))?;

        for (i, (name, pts)) in series.iter().enumerate() {
            let color = GROUP_COLORS[i % GROUP_COLORS.len()];
            let drawn = chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
                .map_err(|e| plot_err(path, e))?;
            if text {
                drawn.label(format!("{name} terms")).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            }
        }
        let drawn = chart
            .draw_series(LineSeries::new(
                total.iter().copied(),
                TOTAL_COLOR.stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?;
        if text {
            drawn.label("total loss").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], TOTAL_COLOR.stroke_width(3))
            });
        }
        if !skipped.is_empty() {
            let marker_y = y0 + 0.5 * pad;
            let drawn =
                chart
                    .draw_series(skipped.iter().map(|&s| {
                        Cross::new((s as f64, marker_y), 5, SKIPPED_COLOR.stroke_width(2))
                    }))
                    .map_err(|e| plot_err(path, e))?;
            if text {
                drawn
                    .label("skipped step")
                    .legend(|(x, y)| Cross::new((x + 9, y), 5, SKIPPED_COLOR.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .label_font((FONT_FAMILY, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    let png = encode_rgb_png(buf, w, h, path)?;
    let plot = LossPlot {
        path: path.to_path_buf(),
        text,
        points: total.len(),
        groups: series.into_iter().map(|(g, _)| g).collect(),
        skipped: skipped.len(),
    };
    Ok((png, plot))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve() -> LossCurve {
        let mut text = String::new();
        for step in 1..=40u64 {
            let det = 8.0 / step as f64;
            let map = 4.0 / (step as f64).sqrt();
            if step == 17 {
                text.push_str(r#"{"step":17,"loss":null,"skipped":true}"#);
            } else {
                text.push_str(&format!(
                    r#"{{"step":{step},"loss":{},"skipped":false,"det_loss_box_0":{det},"map_loss_line_0":{map}}}"#,
                    det + map
                ));
            }
            text.push('\n');
        }
        LossCurve::parse(&text)
    }

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory_with_format(png, image::ImageFormat::Png)
            .unwrap_or_else(|e| panic!("not a PNG: {e}"))
            .to_rgb8()
    }

    fn count(img: &image::RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    #[test]
    fn draws_lines_and_skipped_markers_without_a_font() {
        // Without a font no text may be drawn at all: the label style names a family that was
        // never registered, so any text would make plotters fail.
        let path = Path::new("loss.png");
        let (png, plot) = render_loss_png(&curve(), path, false).unwrap_or_else(|e| panic!("{e}"));
        assert!(!plot.text);
        assert_eq!(plot.points, 39);
        assert_eq!(plot.groups, vec!["det", "map"]);
        assert_eq!(plot.skipped, 1);
        let img = decode(&png);
        assert_eq!(img.dimensions(), (LOSS_PNG_WIDTH, LOSS_PNG_HEIGHT));
        assert!(count(&img, TOTAL_COLOR) > 200, "total-loss line drawn");
        assert!(count(&img, GROUP_COLORS[0]) > 100, "det line drawn");
        assert!(count(&img, GROUP_COLORS[1]) > 100, "map line drawn");
        assert!(count(&img, SKIPPED_COLOR) > 5, "skipped step marked");
        let (again, _) = render_loss_png(&curve(), path, false).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(png, again, "deterministic bytes");
    }

    #[test]
    fn draws_text_with_the_system_font() {
        let Some(font) = ChartFont::system() else {
            panic!(
                "no system font found (install fonts-dejavu-core or set {})",
                super::super::chart_font::FONT_ENV
            );
        };
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = tmp.path().join("loss.png");
        let plot = write_loss_png(&curve(), &path, Some(font)).unwrap_or_else(|e| panic!("{e}"));
        assert!(plot.text);
        let with_text = decode(&std::fs::read(&path).unwrap_or_else(|e| panic!("{e}")));
        let (plain, _) = render_loss_png(&curve(), &path, false).unwrap_or_else(|e| panic!("{e}"));
        let plain = decode(&plain);
        // Text is black anti-aliased glyphs: many more dark pixels than the text-free chart.
        let dark =
            |img: &image::RgbImage| img.pixels().filter(|p| p.0.iter().all(|&c| c < 80)).count();
        assert!(
            dark(&with_text) > dark(&plain) + 500,
            "{} vs {}",
            dark(&with_text),
            dark(&plain)
        );
    }

    #[test]
    fn an_empty_curve_is_an_error() {
        let c = LossCurve::parse(r#"{"step":1,"loss":null,"skipped":true}"#);
        assert!(matches!(
            render_loss_png(&c, Path::new("x.png"), false),
            Err(ReportError::EmptyCurve { .. })
        ));
    }
}
