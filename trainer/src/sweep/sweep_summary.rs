//! [`SweepSummary`]: the results of every point side by side, in the layout of the paper's
//! noise-level × history-frames ablations (rows = points; det mAP, NDS, map mAP, AP_ped, minADE
//! and planning Avg L2 / Col. / TPC, per split), as Markdown (`summary.md`) and CSV
//! (`summary.csv`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::claim::{Claim, PaperRow, judge};
use super::point_record::PointRecord;
use super::seed_plot::{seed_png_file, write_seed_png};
use super::seed_summary::SeedSummary;
use super::sweep_spec::{GridAxis, SEED_KEY, value_label};
use super::{SweepError, SweepSpec};
use crate::eval::SplitResults;
use crate::metrics::motion::MotionClass;
use crate::metrics::{Protocol, TpcVariant};
use crate::report::paper_layout::{CONSTANT_VELOCITY_LABEL, INPUT_BLIND_LABEL};
use crate::run_queue::{RunAction, RunOutcome};
use momad_dataloader::classes::MapClass;

/// File name of the Markdown summary in the sweep root.
pub const SUMMARY_MD_FILE: &str = "summary.md";
/// File name of the CSV summary in the sweep root.
pub const SUMMARY_CSV_FILE: &str = "summary.csv";
/// File name of the over-seeds CSV in the sweep root (sweeps with a seed axis).
pub const SUMMARY_SEEDS_CSV_FILE: &str = "summary-seeds.csv";

/// The metric columns: (Markdown header, CSV header, decimals in Markdown).
pub const SUMMARY_COLUMNS: [(&str, &str, usize); 10] = [
    ("det mAP", "det_map", 3),
    ("det mAP present", "det_map_present", 3),
    ("NDS", "nds", 3),
    ("map mAP", "map_map_pct", 1),
    ("AP_ped", "ap_ped_pct", 1),
    ("minADE", "min_ade", 2),
    ("L2 Avg", "l2_avg", 2),
    ("Col. Avg (%)", "col_avg_pct", 2),
    ("TPC Avg (paper)", "tpc_avg_paper", 2),
    ("TPC Avg (released)", "tpc_avg_released", 2),
];

/// The [`SUMMARY_COLUMNS`] values of one split: map AP and collision rates in %, minADE of cars,
/// planning under the VAD protocol (running mean).
pub fn summary_values(s: &SplitResults) -> [Option<f64>; 10] {
    let p = s.planning.as_ref();
    [
        s.detection.as_ref().map(|d| d.mean_ap),
        s.detection.as_ref().and_then(|d| d.mean_ap_over_present()),
        s.detection.as_ref().map(|d| d.nd_score),
        s.map.as_ref().map(|m| 100.0 * m.mean_ap),
        s.map
            .as_ref()
            .and_then(|m| m.class_ap(MapClass::PedCrossing))
            .map(|v| 100.0 * v),
        s.motion
            .as_ref()
            .and_then(|m| m.class(MotionClass::Car))
            // no true positive: the devkit-style 1.0 fill is not a distance
            .filter(|c| c.num_tp > 0)
            .map(|c| c.min_ade),
        p.and_then(|p| p.l2.avg(Protocol::RunningMean)),
        p.and_then(|p| p.collision.avg(Protocol::RunningMean))
            .map(|v| 100.0 * v),
        p.and_then(|p| p.tpc_series(TpcVariant::Paper).avg(Protocol::RunningMean)),
        p.and_then(|p| {
            p.tpc_series(TpcVariant::Released)
                .avg(Protocol::RunningMean)
        }),
    ]
}

/// A sweep's outcome, point by point.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSummary {
    /// Sweep name.
    pub name: String,
    /// Base config.
    pub base: PathBuf,
    /// Sweep root.
    pub root: PathBuf,
    /// Grid axes (column order).
    pub axes: Vec<GridAxis>,
    /// One record per point, in expansion order.
    pub records: Vec<PointRecord>,
    /// The claims to judge.
    pub claims: Vec<Claim>,
    /// The paper's numbers.
    pub paper: Vec<PaperRow>,
}

/// Quotes a CSV field when it holds a comma, quote, line break or edge whitespace (RFC 4180:
/// the field is wrapped in quotes and inner quotes are doubled).
pub fn csv_field(s: &str) -> String {
    let needs = s.contains([',', '"', '\n', '\r']) || s.starts_with(' ') || s.ends_with(' ');
    if needs {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One CSV record: the fields quoted as needed, comma-separated, with its line break.
pub fn csv_line(cells: &[String]) -> String {
    cells
        .iter()
        .map(|c| csv_field(c))
        .collect::<Vec<_>>()
        .join(",")
        + "\n"
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace(['\n', '\r'], " ")
}

impl SweepSummary {
    /// A summary of `records` for `spec` under `root`.
    pub fn new(spec: &SweepSpec, root: &Path, records: Vec<PointRecord>) -> Self {
        Self {
            name: spec.name.clone(),
            base: spec.base.clone(),
            root: root.to_path_buf(),
            axes: spec.grid.clone(),
            records,
            claims: spec.claims.clone(),
            paper: spec.paper.clone(),
        }
    }

    /// The records grouped over the `train.seed` axis, if the grid has one.
    pub fn seeds(&self) -> Option<SeedSummary<'_>> {
        let axis = self.axes.iter().position(|a| a.key == SEED_KEY)?;
        Some(SeedSummary::new(&self.axes, axis, &self.records))
    }

    /// Split names over all evaluated points, in first-seen order.
    pub fn splits(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for r in &self.records {
            if let RunOutcome::Done(res) = &r.outcome {
                for s in &res.splits {
                    if !out.contains(&s.split) {
                        out.push(s.split.clone());
                    }
                }
            }
        }
        out
    }

    fn status(r: &PointRecord) -> String {
        match &r.outcome {
            RunOutcome::Done(_) => match &r.action {
                RunAction::AlreadyFinished => "done earlier".into(),
                RunAction::Evaluated => "evaluated".into(),
                RunAction::Resumed { from_step } => format!("resumed from step {from_step}"),
                RunAction::Started | RunAction::NotRun => "trained".into(),
            },
            RunOutcome::Failed { phase, .. } => format!("**failed** ({})", phase.name()),
            RunOutcome::Incomplete { step, steps } => {
                format!(
                    "incomplete (step {} of {steps})",
                    step.map(|s| s.to_string()).unwrap_or_else(|| "0".into())
                )
            }
            RunOutcome::Trained => "trained, not evaluated".into(),
            RunOutcome::NotRun => "not run".into(),
        }
    }

    /// The Markdown summary: a header with counts, one table per split, the failures.
    pub fn markdown(&self) -> String {
        let count =
            |f: &dyn Fn(&RunOutcome) -> bool| self.records.iter().filter(|r| f(&r.outcome)).count();
        let mut out = String::new();
        let _ = writeln!(out, "# Sweep `{}`\n", self.name);
        let _ = writeln!(
            out,
            "Base config `{}`; {} points: {} done, {} failed, {} incomplete, {} not run. Runs in `{}`.\n",
            self.base.display(),
            self.records.len(),
            count(&|o| matches!(o, RunOutcome::Done(_))),
            count(&|o| matches!(o, RunOutcome::Failed { .. })),
            count(&|o| matches!(o, RunOutcome::Incomplete { .. })),
            count(&|o| matches!(o, RunOutcome::NotRun)),
            self.root.display()
        );
        let _ = writeln!(
            out,
            "Planning columns are the Avg of 1, 2 and 3 s under the VAD protocol (running mean), TPC as the paper \
             defines it and as the released code computes it; map mAP and AP_ped in %; minADE of cars (m). \
             det mAP is the devkit's (all 10 classes, absent ones 0), det mAP present the mean over the classes \
             with GT boxes.\n"
        );
        let mut header = vec!["#".to_string()];
        header.extend(self.axes.iter().map(|a| a.name.clone()));
        header.push("status".into());
        header.extend(SUMMARY_COLUMNS.iter().map(|c| c.0.to_string()));
        let splits = self.splits();
        let tables: Vec<Option<&str>> = if splits.is_empty() {
            vec![None]
        } else {
            splits.iter().map(|s| Some(s.as_str())).collect()
        };
        for split in tables {
            self.write_split(&mut out, split, &header);
        }
        if let Some(claims) = self.claims_markdown() {
            out.push_str(&claims);
        }
        self.write_problems(&mut out);
        out
    }

    /// One split's table (`None`: the table of a sweep with no evaluated point), its reference
    /// planners and, with a seed axis, the seed aggregate.
    fn write_split(&self, out: &mut String, split: Option<&str>, header: &[String]) {
        match split {
            Some(s) => {
                let _ = writeln!(out, "## Split `{s}`\n");
            }
            None => {
                let _ = writeln!(out, "## No point was evaluated\n");
            }
        }
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}|", vec!["---"; header.len()].join("|"));
        for r in &self.records {
            let mut cells = vec![(r.index + 1).to_string()];
            cells.extend(r.values.iter().map(|(_, v)| md_cell(&value_label(v))));
            cells.push(Self::status(r));
            let values = split.and_then(|s| self.split_of(r, s)).map(summary_values);
            for (i, (_, _, digits)) in SUMMARY_COLUMNS.iter().enumerate() {
                let v = values.and_then(|v| v[i]);
                cells.push(
                    v.map(|x| format!("{x:.digits$}"))
                        .unwrap_or_else(|| "–".into()),
                );
            }
            let _ = writeln!(out, "| {} |", cells.join(" | "));
        }
        let _ = writeln!(out);
        // the reference planners on the same samples (identical for every point)
        let evaluated: Vec<&SplitResults> = split
            .map(|s| {
                self.records
                    .iter()
                    .filter_map(|r| self.split_of(r, s))
                    .collect()
            })
            .unwrap_or_default();
        for (label, reference) in [
            (
                INPUT_BLIND_LABEL,
                evaluated.iter().find_map(|s| s.input_blind.as_ref()),
            ),
            (
                CONSTANT_VELOCITY_LABEL,
                evaluated.iter().find_map(|s| s.constant_velocity.as_ref()),
            ),
        ] {
            if let Some(m) = reference {
                let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.2}"));
                let _ = writeln!(
                    out,
                    "Reference, {label}: L2 Avg {}, Col. Avg (%) {}, TPC Avg (paper) {}.\n",
                    f(m.l2.avg(Protocol::RunningMean)),
                    f(m.collision.avg(Protocol::RunningMean).map(|v| 100.0 * v)),
                    f(m.tpc_series(TpcVariant::Paper).avg(Protocol::RunningMean)),
                );
            }
        }
        if let (Some(seeds), Some(s)) = (self.seeds(), split) {
            out.push_str(&seeds.markdown(s, &self.paper));
            let _ = writeln!(out, "![over seeds, split {s}]({})\n", seed_png_file(s));
        }
    }

    /// The failed points and the warnings.
    fn write_problems(&self, out: &mut String) {
        let problems: Vec<&PointRecord> = self
            .records
            .iter()
            .filter(|r| matches!(r.outcome, RunOutcome::Failed { .. }) || !r.warnings.is_empty())
            .collect();
        if !problems.is_empty() {
            let _ = writeln!(out, "## Problems\n");
            for r in problems {
                if let RunOutcome::Failed { phase, message } = &r.outcome {
                    let _ = writeln!(
                        out,
                        "- point {} `{}` failed ({}): {}",
                        r.index + 1,
                        r.id,
                        phase.name(),
                        md_cell(message)
                    );
                }
                for w in &r.warnings {
                    let _ = writeln!(out, "- point {} `{}`: {}", r.index + 1, r.id, md_cell(w));
                }
            }
        }
    }

    /// The claims section: each claim, its verdict and the intervals it rests on; `None`
    /// without claims.
    pub fn claims_markdown(&self) -> Option<String> {
        if self.claims.is_empty() {
            return None;
        }
        let mut out = String::from(
            "## The paper's claims on this data\n\nEach claim is judged by the paired scene bootstrap of the seed-pooled frames \
             (other − claimed, 95 %): supported when every interval is above 0, contradicted when one is below, \
             otherwise this sweep cannot tell.\n\n",
        );
        let seeds = self.seeds();
        for c in &self.claims {
            let j = seeds.as_ref().map(|s| judge(c, s));
            let verdict = j
                .as_ref()
                .map_or("no seed axis".to_string(), |j| j.verdict.to_string());
            let _ = write!(
                out,
                "- **{}** ({}, split `{}`): **{verdict}**",
                md_cell(&c.text),
                c.metric.name(),
                c.split
            );
            if let Some(j) = j.filter(|j| !j.differences.is_empty()) {
                let diffs: Vec<String> = j
                    .differences
                    .iter()
                    .map(|(label, d)| format!("{label}: {}", d.text(1.0, 2)))
                    .collect();
                let _ = write!(out, "; other − claimed: {}", diffs.join("; "));
            }
            out.push('\n');
        }
        out.push('\n');
        Some(out)
    }

    fn split_of<'a>(&self, r: &'a PointRecord, split: &str) -> Option<&'a SplitResults> {
        match &r.outcome {
            RunOutcome::Done(res) => res.split(split),
            _ => None,
        }
    }

    /// The CSV summary: one row per point and split (one row per point when nothing was
    /// evaluated), numbers at full precision, empty where undefined.
    pub fn csv(&self) -> String {
        let mut header: Vec<String> = vec!["index".into(), "point".into()];
        header.extend(self.axes.iter().map(|a| a.key.clone()));
        header.extend(["split", "status", "action"].map(String::from));
        header.extend(SUMMARY_COLUMNS.iter().map(|c| c.1.to_string()));
        header.push("message".into());
        let mut out = String::new();
        let line = |cells: Vec<String>| csv_line(&cells);
        out.push_str(&line(header));
        let splits = self.splits();
        let splits: Vec<Option<&str>> = if splits.is_empty() {
            vec![None]
        } else {
            splits.iter().map(|s| Some(s.as_str())).collect()
        };
        for r in &self.records {
            for &split in &splits {
                let mut cells = vec![(r.index + 1).to_string(), r.id.clone()];
                cells.extend(r.values.iter().map(|(_, v)| value_label(v)));
                cells.push(split.unwrap_or_default().to_string());
                let (status, message) = match &r.outcome {
                    RunOutcome::Done(_) => ("ok", r.warnings.join("; ")),
                    RunOutcome::Failed { phase, message } => {
                        ("failed", format!("{}: {message}", phase.name()))
                    }
                    RunOutcome::Incomplete { .. } | RunOutcome::Trained => {
                        ("incomplete", Self::status(r))
                    }
                    RunOutcome::NotRun => ("not_run", String::new()),
                };
                cells.push(status.into());
                cells.push(match &r.action {
                    RunAction::AlreadyFinished => "skipped".into(),
                    RunAction::Evaluated => "evaluated".into(),
                    RunAction::Resumed { from_step } => format!("resumed:{from_step}"),
                    RunAction::Started => "started".into(),
                    RunAction::NotRun => "none".into(),
                });
                let values = split.and_then(|s| self.split_of(r, s)).map(summary_values);
                for i in 0..SUMMARY_COLUMNS.len() {
                    cells.push(
                        values
                            .and_then(|v| v[i])
                            .map(|x| x.to_string())
                            .unwrap_or_default(),
                    );
                }
                cells.push(message);
                out.push_str(&line(cells));
            }
        }
        out
    }

    /// Writes `<root>/summary.md` and `<root>/summary.csv` (creating the root), and with a seed
    /// axis `<root>/summary-seeds.csv` and a chart per split (`summary-<split>.png`).
    ///
    /// # Errors
    /// [`SweepError::Write`] naming the file.
    pub fn write(&self) -> Result<(PathBuf, PathBuf), SweepError> {
        let err = |path: &Path, source| SweepError::Write {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(&self.root).map_err(|e| err(&self.root, e))?;
        let md = self.root.join(SUMMARY_MD_FILE);
        std::fs::write(&md, self.markdown()).map_err(|e| err(&md, e))?;
        let csv = self.root.join(SUMMARY_CSV_FILE);
        std::fs::write(&csv, self.csv()).map_err(|e| err(&csv, e))?;
        if let Some(seeds) = self.seeds() {
            let path = self.root.join(SUMMARY_SEEDS_CSV_FILE);
            std::fs::write(&path, seeds.csv(&self.splits())).map_err(|e| err(&path, e))?;
            for split in self.splits() {
                let png = self.root.join(seed_png_file(&split));
                write_seed_png(&seeds, &split, &png)
                    .map_err(|e| err(&png, std::io::Error::other(e.to_string())))?;
            }
        }
        Ok((md, csv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::run_report::tests::results;
    use crate::run_queue::Phase;

    /// A started record of every point of `spec`, its outcome from `outcome(index)`.
    fn records(spec: &SweepSpec, outcome: impl Fn(usize) -> RunOutcome) -> Vec<PointRecord> {
        spec.points()
            .into_iter()
            .map(|p| PointRecord {
                index: p.index,
                dir: PathBuf::from("runs").join(&p.id),
                outcome: outcome(p.index),
                id: p.id,
                values: p.values,
                action: RunAction::Started,
                warnings: vec![],
            })
            .collect()
    }

    fn summary() -> SweepSummary {
        let text = "base = \"b.toml\"\n[grid]\n\"model.denoise.noise_scale\" = [0.0, 0.1]\n\"planner.variant\" = [\"momad\", \"a,\\\"b\\\"\"]\n";
        let spec = SweepSpec::parse(Path::new("s/ns.toml"), text).unwrap_or_else(|e| panic!("{e}"));
        let mut records = records(&spec, |i| {
            RunOutcome::Done(Box::new(results("momad", 6, 1.0 + i as f64 / 10.0)))
        });
        records[1].outcome = RunOutcome::Failed {
            phase: Phase::Train,
            message: "worker 1 died | at step 3\nsee logs".into(),
        };
        records[2].action = RunAction::Resumed { from_step: 20 };
        records[3].action = RunAction::AlreadyFinished;
        if let RunOutcome::Done(r) = &mut records[3].outcome {
            r.splits.retain(|s| s.split == "val");
        }
        SweepSummary::new(&spec, Path::new("runs/ns"), records)
    }

    #[test]
    fn markdown_has_a_row_per_point_per_split() {
        let md = summary().markdown();
        assert!(
            md.contains("4 points: 3 done, 1 failed, 0 incomplete, 0 not run"),
            "{md}"
        );
        assert_eq!(
            md.matches(
                "| # | noise_scale | variant | status | det mAP | det mAP present | NDS | map mAP | AP_ped | minADE |"
            )
            .count(),
            2
        );
        let val = &md[md.find("## Split `val`").unwrap_or(0)
            ..md.find("## Split `turning`").unwrap_or(md.len())];
        assert_eq!(
            val.lines()
                .filter(|l| l.starts_with("| ") && !l.starts_with("| #"))
                .count(),
            4,
            "{val}"
        );
        assert!(
            val.contains(
                "| 1 | 0.0 | momad | trained | 0.400 | 0.800 | 0.500 | 55.0 | 50.0 | 0.61 |"
            ),
            "{val}"
        );
        assert!(
            val.contains("| 2 | 0.0 | a,\"b\" | **failed** (train) | – |"),
            "{val}"
        );
        assert!(
            val.contains("| 3 | 0.1 | momad | resumed from step 20 | 0.480 |"),
            "{val}"
        );
        assert!(
            val.contains("| 4 | 0.1 | a,\"b\" | done earlier |"),
            "{val}"
        );
        let turning = &md[md.find("## Split `turning`").unwrap_or(0)..];
        assert!(
            turning.contains("| 4 | 0.1 | a,\"b\" | done earlier | – | – |"),
            "no turning results: {turning}"
        );
        assert!(
            md.contains(
                "- point 2 `noise_scale=0.0,variant=a__b_` failed (train): worker 1 died \\| at step 3 see logs"
            ),
            "{md}"
        );
        // Both references under every split's table, input-blind first.
        let blind = md
            .find("Reference, input-blind (per-command mean of train GT): L2 Avg 0.50,")
            .unwrap_or(usize::MAX);
        let cv = md
            .find("Reference, constant velocity (privileged: reads GT ego status): L2 Avg 0.")
            .unwrap_or(0);
        assert!(blind < cv, "{md}");
        assert_eq!(md.matches("Reference, input-blind").count(), 2);
    }

    #[test]
    fn csv_is_quoted_and_complete() {
        let csv = summary().csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "index,point,model.denoise.noise_scale,planner.variant,split,status,action,det_map,det_map_present,nds,map_map_pct,ap_ped_pct,min_ade,l2_avg,col_avg_pct,tpc_avg_paper,tpc_avg_released,message"
        );
        // 4 points × 2 splits (+ header); the failure message spans two physical lines.
        let rows = parse_csv(&csv);
        assert_eq!(rows.len(), 1 + 8);
        assert!(rows.iter().all(|r| r.len() == rows[0].len()), "{rows:?}");
        assert_eq!(rows[1][1], "noise_scale=0.0,variant=momad");
        assert_eq!(rows[1][4], "val");
        assert_eq!(rows[1][7].parse::<f64>().ok(), Some(0.4));
        assert_eq!(rows[3][3], "a,\"b\"");
        assert_eq!(rows[3][5], "failed");
        assert_eq!(rows[3][17], "train: worker 1 died | at step 3\nsee logs");
        assert_eq!(rows[1][8].parse::<f64>().ok(), Some(0.8));
        assert_eq!(rows[3][7], "");
        assert_eq!(rows[5][6], "resumed:20");
        assert_eq!(rows[8][4], "turning");
        assert_eq!(rows[8][7], "", "point 4 has no turning results");
    }

    /// A small RFC 4180 reader to check the writer.
    fn parse_csv(text: &str) -> Vec<Vec<String>> {
        let mut rows = vec![];
        let mut row = vec![];
        let mut field = String::new();
        let mut quoted = false;
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            match (quoted, c) {
                (true, '"') if chars.peek() == Some(&'"') => {
                    field.push('"');
                    chars.next();
                }
                (true, '"') => quoted = false,
                (true, c) => field.push(c),
                (false, '"') => quoted = true,
                (false, ',') => row.push(std::mem::take(&mut field)),
                (false, '\n') => {
                    row.push(std::mem::take(&mut field));
                    rows.push(std::mem::take(&mut row));
                }
                (false, c) => field.push(c),
            }
        }
        rows
    }

    /// Two noise levels × `repeat = 3`; the third seed of the second level failed.
    fn seeded() -> SweepSummary {
        let text = "base = \"b.toml\"\nrepeat = 3\n[grid]\n\"model.denoise.noise_scale\" = [0.0, 0.1]\n\
            [[claim]]\ntext = \"no noise is best\"\nmetric = \"l2\"\nsplit = \"val\"\nbest = { \"model.denoise.noise_scale\" = 0.0 }\n\
            [[claim]]\ntext = \"noise lowers L2\"\nmetric = \"l2\"\nsplit = \"val\"\nlower = { \"model.denoise.noise_scale\" = 0.1 }\nthan = { \"model.denoise.noise_scale\" = 0.0 }\n\
            [[claim]]\ntext = \"noise lowers L2 on a split nobody ran\"\nmetric = \"l2\"\nsplit = \"night\"\nbest = { \"model.denoise.noise_scale\" = 0.1 }\n\
            [[paper]]\nsource = \"Table 7\"\nvalues = { \"model.denoise.noise_scale\" = 0.1 }\nl2 = 0.60\ncollision = 0.09\n";
        let spec = SweepSpec::parse(Path::new("s/ns.toml"), text).unwrap_or_else(|e| panic!("{e}"));
        // group 1: scales 1.0, 1.1, 1.2; group 2: 1.5, 1.6 (and a failure)
        let records = records(&spec, |i| {
            if i == 5 {
                RunOutcome::Failed {
                    phase: Phase::Train,
                    message: "died".into(),
                }
            } else {
                let scale = 1.0 + 0.5 * (i / 3) as f64 + 0.1 * (i % 3) as f64;
                RunOutcome::Done(Box::new(results("momad", 6, scale)))
            }
        });
        SweepSummary::new(&spec, Path::new("runs/ns"), records)
    }

    #[test]
    fn seeds_are_aggregated_per_grid_point_and_compared_with_the_first() {
        let s = seeded();
        let seeds = s.seeds().unwrap_or_else(|| panic!("no seed axis"));
        assert_eq!(seeds.groups.len(), 2);
        assert_eq!(seeds.groups[1].members, vec![3, 4, 5]);
        // L2 Avg per point, read back through the per-point summary
        let l2 = |i: usize| {
            s.split_of(&s.records[i], "val")
                .map(summary_values)
                .and_then(|v| v[6])
                .unwrap_or(f64::NAN)
        };
        let stats = seeds.stats(&seeds.groups[0], "val");
        let l2_stat = stats[2].unwrap_or_else(|| panic!("no L2"));
        let want = (l2(0) + l2(1) + l2(2)) / 3.0;
        assert_eq!(l2_stat.n, 3);
        assert!((l2_stat.mean - want).abs() < 1e-12, "{l2_stat:?} vs {want}");
        assert!(l2_stat.std > 0.0 && l2_stat.interval.is_some());
        assert_eq!(
            seeds.stats(&seeds.groups[1], "val")[2].map(|s| s.n),
            Some(2)
        );
        // the reference has no difference; the other group is worse on every scene
        assert!(seeds.versus_reference(0, "val").is_none());
        let d = seeds
            .versus_reference(1, "val")
            .and_then(|p| p.l2_avg)
            .unwrap_or_else(|| panic!("no paired difference"));
        assert!(
            d.estimate > 0.0 && d.low <= d.estimate && d.estimate <= d.high,
            "{d:?}"
        );
        let md = s.markdown();
        assert_eq!(md.matches("### Over seeds, split `").count(), 2, "{md}");
        assert!(
            md.contains("| # | noise_scale | seeds done | det mAP | map mAP | L2 Avg | Col. Avg (%) | TPC Avg (paper) | ΔL2 vs #1 |"),
            "{md}"
        );
        let val = &md[md.find("### Over seeds, split `val`").unwrap_or(0)..];
        assert!(val.contains("| 1 | 0.0 | 3 / 3 | "), "{val}");
        assert!(val.contains("| 2 | 0.1 | 2 / 3 | "), "{val}");
        assert!(val.contains(" | ref. | ref. | ref. |"), "{val}");
        let csv = seeds.csv(&s.splits());
        let rows = parse_csv(&csv);
        assert_eq!(rows.len(), 1 + 4, "{csv}");
        assert!(rows.iter().all(|r| r.len() == rows[0].len()));
        assert_eq!(
            rows[0][..5],
            [
                "group",
                "model.denoise.noise_scale",
                "split",
                "seeds_done",
                "seeds"
            ]
        );
        assert_eq!(rows[3][..5], ["2", "0.1", "val", "2", "3"]);
        // the paper's numbers beside the group they name
        assert!(
            md.contains("| paper L2 / Col. (%) / TPC (nuScenes; direction only) |"),
            "{md}"
        );
        assert!(val.contains("| 0.60 / 0.09 / – (Table 7) |"), "{val}");
        // claims: the first group is lower on every scene, so "best" holds and the reverse is
        // contradicted; a split without results cannot be judged
        let claims = &md[md.find("## The paper's claims on this data").unwrap_or(0)..];
        for needle in [
            "- **no noise is best** (L2 Avg, split `val`): **supported**; other − claimed: noise_scale=0.1: ",
            "- **noise lowers L2** (L2 Avg, split `val`): **contradicted**; other − claimed: noise_scale=0.0: -",
            "- **noise lowers L2 on a split nobody ran** (L2 Avg, split `night`): **not evaluated**",
        ] {
            assert!(claims.contains(needle), "{needle}\n{claims}");
        }
        // the files: CSV over seeds and a chart per split, each point's mean and interval drawn
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let mut w = seeded();
        w.root = tmp.path().join("sweep");
        w.write().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            std::fs::read_to_string(w.root.join(SUMMARY_SEEDS_CSV_FILE)).unwrap_or_default(),
            csv
        );
        for split in ["val", "turning"] {
            let png = std::fs::read(w.root.join(seed_png_file(split))).unwrap_or_default();
            assert_eq!(png.get(1..4), Some(&b"PNG"[..]), "{split}");
            assert!(md.contains(&format!("]({})", seed_png_file(split))), "{md}");
        }
        let drawn = write_seed_png(&seeds, "val", &tmp.path().join("x.png"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(drawn.len(), 3, "L2, collision, TPC");
        assert_eq!(drawn[0][0].map(|s| s.mean), Some(l2_stat.mean));
        // no seed axis, no seed table
        assert!(summary().seeds().is_none());
        assert!(!summary().markdown().contains("Over seeds"));
    }

    #[test]
    fn csv_fields() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
        assert_eq!(csv_field(" pad"), "\" pad\"");
    }

    #[test]
    fn writes_both_files() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let mut s = summary();
        s.root = tmp.path().join("sweep");
        let (md, csv) = s.write().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            std::fs::read_to_string(md).unwrap_or_default(),
            s.markdown()
        );
        assert_eq!(std::fs::read_to_string(csv).unwrap_or_default(), s.csv());
    }
}
