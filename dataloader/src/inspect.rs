//! Dataset statistics for `momad data inspect DIR`: scenes and samples per split, the Turning
//! share, the class histogram of the boxes with at least one lidar or radar point, and the
//! driving-command histograms.

use std::collections::BTreeSet;
use std::fmt;

use crate::classes::{Command, DetClass, MapClass};
use crate::nuscenes::{Database, SplitError, Splits};
use crate::sample::Sample;
use crate::turning::TurningSplit;

/// Scenes and samples of one split that are present in the tree.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitStats {
    /// Split name.
    pub name: String,
    /// Scenes of the split present in the tree.
    pub scenes: usize,
    /// Scenes the split lists.
    pub listed_scenes: usize,
    /// Samples in those scenes.
    pub samples: usize,
}

/// Statistics of an assembled tree.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetStats {
    /// Version folder.
    pub version: String,
    /// Scenes in the tree.
    pub scenes: usize,
    /// Samples considered.
    pub samples: usize,
    /// Per usable split (compatible official splits, then custom ones).
    pub splits: Vec<SplitStats>,
    /// The Turning split at the threshold used.
    pub turning: TurningSplit,
    /// Boxes per detection class ([`DetClass`] index order).
    pub class_histogram: [usize; DetClass::COUNT],
    /// Boxes of categories outside the detection taxonomy.
    pub other_boxes: usize,
    /// Samples per 3 s command ([`Command`] index order).
    pub command_histogram: [usize; Command::COUNT],
    /// Samples per 6 s command.
    pub command_6s_histogram: [usize; Command::COUNT],
    /// Map elements per class ([`MapClass`] index order; zero when map vectors were off).
    pub map_histogram: [usize; MapClass::COUNT],
}

impl DatasetStats {
    /// Computes the statistics of `samples` (assembled from `db`) with Turning threshold `threshold_m`.
    pub fn compute(
        db: &Database,
        samples: &[Sample],
        threshold_m: f64,
    ) -> Result<Self, SplitError> {
        let splits = Splits::load(db.root(), db.version())?;
        let present: BTreeSet<&str> = db.scene.rows().iter().map(|s| s.name.as_str()).collect();
        let mut split_stats = Vec::new();
        for name in splits.names() {
            let listed: BTreeSet<String> = splits.scenes(&name)?.into_iter().collect();
            let scenes = listed
                .iter()
                .filter(|n| present.contains(n.as_str()))
                .count();
            let n_samples = samples
                .iter()
                .filter(|s| listed.contains(&s.scene_name))
                .count();
            split_stats.push(SplitStats {
                name,
                scenes,
                listed_scenes: listed.len(),
                samples: n_samples,
            });
        }
        let mut class_histogram = [0; DetClass::COUNT];
        let mut other_boxes = 0;
        let mut command_histogram = [0; Command::COUNT];
        let mut command_6s_histogram = [0; Command::COUNT];
        let mut map_histogram = [0; MapClass::COUNT];
        for s in samples {
            for b in s
                .boxes
                .iter()
                .filter(|b| b.num_lidar_pts + b.num_radar_pts > 0)
            {
                match b.label {
                    Some(c) => class_histogram[c.index()] += 1,
                    None => other_boxes += 1,
                }
            }
            command_histogram[s.command.index()] += 1;
            command_6s_histogram[s.command_6s.index()] += 1;
            for e in &s.map {
                map_histogram[e.class.index()] += 1;
            }
        }
        Ok(Self {
            version: db.version().to_owned(),
            scenes: db.scene.len(),
            samples: samples.len(),
            splits: split_stats,
            turning: TurningSplit::compute(samples, threshold_m),
            class_histogram,
            other_boxes,
            command_histogram,
            command_6s_histogram,
            map_histogram,
        })
    }

    /// Share of the samples that lie in Turning scenes (0 when there are no samples).
    pub fn turning_share(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            self.turning.samples as f64 / self.samples as f64
        }
    }
}

fn pct(n: usize, total: usize) -> f64 {
    if total == 0 {
        0.0
    } else {
        100.0 * n as f64 / total as f64
    }
}

impl fmt::Display for DatasetStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "nuScenes {}: {} scenes, {} samples",
            self.version, self.scenes, self.samples
        )?;
        writeln!(f)?;
        writeln!(
            f,
            "{:<16} {:>8} {:>8} {:>8}",
            "split", "scenes", "listed", "samples"
        )?;
        for s in &self.splits {
            writeln!(
                f,
                "{:<16} {:>8} {:>8} {:>8}",
                s.name, s.scenes, s.listed_scenes, s.samples
            )?;
        }
        writeln!(
            f,
            "{:<16} {:>8} {:>8} {:>8}   ({:.1}% of samples; {} turning samples, ε = {} {})",
            "turning",
            self.turning.scenes.len(),
            "",
            self.turning.samples,
            100.0 * self.turning_share(),
            self.turning.turning_samples,
            self.turning.threshold_m,
            self.turning.unit
        )?;
        writeln!(f)?;
        let total_boxes: usize = self.class_histogram.iter().sum::<usize>() + self.other_boxes;
        writeln!(
            f,
            "{:<22} {:>8} {:>7}",
            "boxes (>=1 point)", "count", "share"
        )?;
        for c in DetClass::ALL {
            let n = self.class_histogram[c.index()];
            writeln!(f, "{:<22} {:>8} {:>6.1}%", c.name(), n, pct(n, total_boxes))?;
        }
        writeln!(
            f,
            "{:<22} {:>8} {:>6.1}%",
            "(other categories)",
            self.other_boxes,
            pct(self.other_boxes, total_boxes)
        )?;
        writeln!(f, "{:<22} {:>8}", "total", total_boxes)?;
        writeln!(f)?;
        writeln!(
            f,
            "{:<22} {:>8} {:>7} {:>8} {:>7}",
            "command", "3 s", "share", "6 s", "share"
        )?;
        for c in Command::ALL {
            let (a, b) = (
                self.command_histogram[c.index()],
                self.command_6s_histogram[c.index()],
            );
            writeln!(
                f,
                "{:<22} {:>8} {:>6.1}% {:>8} {:>6.1}%",
                c.name(),
                a,
                pct(a, self.samples),
                b,
                pct(b, self.samples)
            )?;
        }
        if self.map_histogram.iter().any(|n| *n > 0) {
            writeln!(f)?;
            writeln!(
                f,
                "{:<22} {:>8} {:>10}",
                "map elements", "count", "per sample"
            )?;
            for c in MapClass::ALL {
                let n = self.map_histogram[c.index()];
                let per = if self.samples == 0 {
                    0.0
                } else {
                    n as f64 / self.samples as f64
                };
                writeln!(f, "{:<22} {:>8} {:>10.2}", c.name(), n, per)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assemble::{AssembleConfig, SampleAssembler};
    use momad_testkit::fixture::TreeSpec;

    #[test]
    fn counts_splits_classes_commands_and_prints_a_table() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = TreeSpec::two_scenes();
        spec.scenes[1].yaw_rate = 0.35; // make scene-0103 a real turn
        spec.write(dir.path()).unwrap();
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let samples = SampleAssembler::new(&db, AssembleConfig::default())
            .unwrap()
            .assemble_all()
            .unwrap();
        let stats = DatasetStats::compute(&db, &samples, 2.5).unwrap();
        assert_eq!((stats.scenes, stats.samples), (2, 10));
        let split = |n: &str| stats.splits.iter().find(|s| s.name == n).unwrap().clone();
        assert_eq!(
            split("mini_train"),
            SplitStats {
                name: "mini_train".into(),
                scenes: 1,
                listed_scenes: 8,
                samples: 5
            }
        );
        assert_eq!(split("mini_val").samples, 5);
        assert_eq!(split("synth_all").scenes, 2);
        // scene-0061: lead car ×5, parked car ×5, pedestrian ×5, debris ×3 (barrier has no points);
        // scene-0103: truck ×5, oncoming car ×5, bike ×5 (radar only), ped2 ×1
        assert_eq!(stats.class_histogram[DetClass::Car.index()], 15);
        assert_eq!(stats.class_histogram[DetClass::Truck.index()], 5);
        assert_eq!(stats.class_histogram[DetClass::Pedestrian.index()], 6);
        assert_eq!(stats.class_histogram[DetClass::Bicycle.index()], 5);
        assert_eq!(stats.class_histogram[DetClass::Barrier.index()], 0);
        assert_eq!(stats.other_boxes, 3);
        assert_eq!(stats.command_histogram.iter().sum::<usize>(), 10);
        assert_eq!(stats.turning.scenes, vec!["scene-0103"]);
        assert!((stats.turning_share() - 0.5).abs() < 1e-12);
        assert!(stats.command_histogram[Command::Left.index()] >= 1);
        assert_eq!(stats.map_histogram, [10, 20, 20]);
        let text = stats.to_string();
        assert!(
            text.contains("nuScenes v1.0-mini: 2 scenes, 10 samples"),
            "{text}"
        );
        assert!(text.contains("mini_val"), "{text}");
        assert!(
            text.contains("turning") && text.contains("50.0% of samples"),
            "{text}"
        );
        assert!(
            text.lines()
                .any(|l| l.starts_with("car") && l.contains(" 15 ")),
            "{text}"
        );
    }
}
