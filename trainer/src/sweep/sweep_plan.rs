//! [`SweepPlan`]: every point of a sweep resolved through the config loader, before anything runs.

use std::path::{Path, PathBuf};

use super::{SweepError, SweepPoint, SweepSpec};
use crate::config;
use crate::run_queue::PlannedRun;

/// A point with its run: named by the point id, in `<root>/<id>`, with the resolved config (base
/// + `[set]` + grid values + extra overrides).
#[derive(Debug, Clone)]
pub struct PlannedPoint {
    /// The grid point.
    pub point: SweepPoint,
    /// Its run.
    pub run: PlannedRun,
}

/// A sweep ready to run: the spec, the root folder and every point resolved.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The sweep file.
    pub spec: SweepSpec,
    /// The sweep's run root (`<root>/<point id>` per point, `summary.md`/`.csv`).
    pub root: PathBuf,
    /// Points in expansion order.
    pub points: Vec<PlannedPoint>,
}

impl SweepPlan {
    /// Resolves every point of `spec` under `root`. `extra_sets` (`key=value`, e.g. from the
    /// command line) are applied to every point after its own overrides.
    ///
    /// # Errors
    /// [`SweepError::Point`] for the first point whose config does not resolve, naming the point
    /// and (through the loader's error) the key and value; nothing has been run or written.
    pub fn resolve(
        spec: &SweepSpec,
        root: &Path,
        extra_sets: &[String],
    ) -> Result<Self, SweepError> {
        let mut points = Vec::with_capacity(spec.len());
        for point in spec.points() {
            let sets: Vec<String> = point.sets.iter().chain(extra_sets).cloned().collect();
            let config = config::load(&spec.base, &sets).map_err(|source| SweepError::Point {
                id: point.id.clone(),
                source,
            })?;
            points.push(PlannedPoint {
                run: PlannedRun {
                    name: point.id.clone(),
                    dir: root.join(&point.id),
                    config,
                },
                point,
            });
        }
        Ok(Self {
            spec: spec.clone(),
            root: root.to_path_buf(),
            points,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_grid_resolves_on_the_tiny_configs() {
        // The shipped sweep's base is checked by its own test; here its grid and [set] keys go
        // through the real loader on the tiny stage-2 config, so every one of the 15 points
        // names real keys with valid values (a stage-1 base would refuse the planner keys).
        let configs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let shipped = SweepSpec::read(&configs.join("sweeps/noise-history.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let spec = SweepSpec {
            base: configs.join("synth-tiny/stage2.toml"),
            ..shipped
        };
        let plan = SweepPlan::resolve(&spec, Path::new("runs/noise-history"), &[])
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(plan.points.len(), 15);
        let p = &plan.points[14];
        assert_eq!(
            p.run.dir,
            Path::new("runs/noise-history/noise_scale=0.3,history_frames=3")
        );
        assert_eq!(p.run.config.config.model.denoise.noise_scale, 0.3);
        assert_eq!(p.run.config.config.planner.history_frames, 3);
    }

    #[test]
    fn the_shipped_seed_studies_resolve_with_three_seeds_per_point() {
        let configs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for (file, groups) in [
            ("study-noise.toml", 5),
            ("study-history.toml", 3),
            ("study-planner.toml", 2),
            ("study-components.toml", 4),
            ("study-denoiser.toml", 2),
        ] {
            let spec = SweepSpec::read(&configs.join("sweeps").join(file))
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            let plan = SweepPlan::resolve(&spec, Path::new("runs/study"), &[])
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(plan.points.len(), 3 * groups, "{file}");
            let seeds: Vec<u64> = plan
                .points
                .iter()
                .map(|p| p.run.config.config.train.seed)
                .collect();
            assert_eq!(seeds[..3], [0, 1, 2], "{file}");
            for p in &plan.points {
                let c = &p.run.config.config;
                assert_eq!((c.train.stage, c.train.steps), (2, 3000), "{file}");
                assert_eq!(
                    c.train.init_from.as_deref(),
                    Some(Path::new("runs/learn/stage1")),
                    "{file}"
                );
            }
        }
    }

    #[test]
    fn resolves_every_point_or_names_the_bad_one() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let configs = tmp.path().join("configs");
        std::fs::create_dir_all(configs.join("sweeps")).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(
            configs.join("base.toml"),
            "[train]\nstage = 1\nsteps = 50\n",
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let sweep = configs.join("sweeps/ns.toml");
        let text = "base = \"../base.toml\"\n[set]\n\"train.steps\" = 8\n[grid]\n\"model.denoise.noise_scale\" = [0.0, 0.2]\n\"train.seed\" = [1, 2]\n";
        let spec = SweepSpec::parse(&sweep, text).unwrap_or_else(|e| panic!("{e}"));
        let root = tmp.path().join("runs/ns");
        let plan = SweepPlan::resolve(&spec, &root, &["train.world_size=1".into()])
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(plan.points.len(), 4);
        let p = &plan.points[3];
        assert_eq!(p.run.dir, root.join("noise_scale=0.2,seed=2"));
        assert_eq!(p.run.config.config.model.denoise.noise_scale, 0.2);
        assert_eq!(p.run.config.config.train.seed, 2);
        assert_eq!(
            p.run.config.config.train.steps, 8,
            "[set] overrides the base"
        );
        assert_eq!(
            p.run.config.config.train.world_size, 1,
            "extra overrides apply to every point"
        );
        assert!(!root.exists(), "resolving writes nothing");

        let bad = "base = \"../base.toml\"\n[grid]\n\"train.seed\" = [1]\n\"model.denoise.noise_scale\" = [0.1, -1.0]\n";
        let spec = SweepSpec::parse(&sweep, bad).unwrap_or_else(|e| panic!("{e}"));
        let e = SweepPlan::resolve(&spec, &root, &[])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.starts_with("sweep point seed=1,noise_scale=-1.0:"), "{e}");
        assert!(e.contains("noise_scale"), "{e}");

        let typo = "base = \"../base.toml\"\n[grid]\n\"train.sed\" = [1]\n";
        let spec = SweepSpec::parse(&sweep, typo).unwrap_or_else(|e| panic!("{e}"));
        let e = SweepPlan::resolve(&spec, &root, &[])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("sweep point sed=1") && e.contains("train.sed"),
            "{e}"
        );
    }
}
