//! [`PipelinePlan`]: every run of a pipeline resolved through the config loader, before anything
//! runs, so a bad key in any stage fails at once.

use std::path::{Path, PathBuf};

use super::pipeline_spec::STAGE1_DIR;
use super::{PipelineError, PipelineSpec};
use crate::config;
use crate::run_queue::PlannedRun;

/// File name of the comparison of the stage-2 runs in the pipeline root.
pub const COMPARISON_FILE: &str = "comparison.md";

/// A pipeline ready to run.
#[derive(Debug, Clone)]
pub struct PipelinePlan {
    /// The pipeline file.
    pub spec: PipelineSpec,
    /// Root folder of its runs.
    pub root: PathBuf,
    /// The stage-1 run.
    pub stage1: PlannedRun,
    /// The stage-2 runs, in file order.
    pub stage2: Vec<PlannedRun>,
}

impl PipelinePlan {
    /// Resolves every run of `spec` under `root`; `extra_sets` apply to every run, last (those
    /// of `planner.*` keys to the stage-2 runs only).
    ///
    /// # Errors
    /// [`PipelineError::Config`] for the first run whose config does not resolve;
    /// [`PipelineError::Stage`] when a config is of the wrong stage.
    pub fn resolve(
        spec: &PipelineSpec,
        root: &Path,
        extra_sets: &[String],
    ) -> Result<Self, PipelineError> {
        let stage1_dir = root.join(STAGE1_DIR);
        let run = |name: &str, path: &Path, sets: Vec<String>, stage: u8| {
            let config = config::load(path, &sets).map_err(|source| PipelineError::Config {
                run: name.to_string(),
                source,
            })?;
            if config.config.train.stage != stage {
                return Err(PipelineError::Stage {
                    run: name.to_string(),
                    config: path.to_path_buf(),
                    found: config.config.train.stage,
                    expected: stage,
                });
            }
            Ok(PlannedRun {
                name: name.to_string(),
                dir: root.join(name),
                config,
            })
        };
        let shared = |own: &[String]| -> Vec<String> {
            spec.sets
                .iter()
                .chain(own)
                .chain(extra_sets)
                .cloned()
                .collect()
        };
        // Stage 1 trains no planner (a `planner.*` value there is refused): the shared
        // `planner.*` overrides are for the stage-2 runs.
        let stage1_sets = shared(&[])
            .into_iter()
            .filter(|s| !is_planner_set(s))
            .collect();
        let stage1 = run(STAGE1_DIR, &spec.stage1, stage1_sets, 1)?;
        let init = format!(
            "train.init_from={}",
            toml::Value::from(stage1_dir.display().to_string())
        );
        let stage2 = spec
            .stage2
            .iter()
            .map(|s| {
                let mut own = vec![init.clone()];
                own.extend(s.sets.iter().cloned());
                run(&s.name, &s.config, shared(&own), 2)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            spec: spec.clone(),
            root: root.to_path_buf(),
            stage1,
            stage2,
        })
    }
}

/// Whether `set` (`key=value`) overrides a `[planner]` key.
fn is_planner_set(set: &str) -> bool {
    config::parse_set(set).is_ok_and(|(key, _)| key == "planner" || key.starts_with("planner."))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn configs_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/synth-tiny")
    }

    #[test]
    fn the_quickstart_resolves_with_init_from_and_variants() {
        let spec = PipelineSpec::read(&configs_dir().join("quickstart.toml")).unwrap();
        let sets = ["train.steps=7".into(), "planner.history_frames=3".into()];
        let plan = PipelinePlan::resolve(&spec, Path::new("runs/qs"), &sets).unwrap();
        assert_eq!(plan.stage1.config.config.train.stage, 1);
        assert_eq!(plan.stage1.config.config.train.steps, 7);
        let names: Vec<&str> = plan.stage2.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["momad", "sparsedrive"]);
        for r in &plan.stage2 {
            assert_eq!(
                r.config.config.train.init_from.as_deref(),
                Some(Path::new("runs/qs/stage1"))
            );
            assert_eq!(r.config.config.train.steps, 7);
            assert_eq!(r.config.config.planner.history_frames, 3);
            assert_eq!(r.dir, Path::new("runs/qs").join(&r.name));
        }
        assert_eq!(
            plan.stage2[0].config.config.planner.variant,
            momad_model::PlannerVariant::Momad
        );
        assert_eq!(
            plan.stage2[1].config.config.planner.variant,
            momad_model::PlannerVariant::Sparsedrive
        );
    }

    #[test]
    fn a_bad_override_or_stage_fails_before_anything_runs() {
        let spec = PipelineSpec::read(&configs_dir().join("quickstart.toml")).unwrap();
        let e = PipelinePlan::resolve(
            &spec,
            Path::new("runs/qs"),
            &["planner.varaint=momad".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("planner.varaint"), "{e}");
        let mut swapped = spec.clone();
        swapped.stage1 = spec.stage2[0].config.clone();
        let e = PipelinePlan::resolve(&swapped, Path::new("runs/qs"), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be stage 1"), "{e}");
    }
}
