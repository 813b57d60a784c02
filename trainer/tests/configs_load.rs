//! Every file under `configs/` loads: experiment configs resolve (presets, `extends`, validation),
//! pipeline files resolve every run, sweep files resolve every point. A config that drifts from
//! the code (renamed key, bad value) fails here, naming the file and key.

use std::path::{Path, PathBuf};

use momad_trainer::config;
use momad_trainer::pipeline::{PipelinePlan, PipelineSpec};
use momad_trainer::sweep::{SweepPlan, SweepSpec};

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            toml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

#[test]
fn every_config_file_resolves() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut files = Vec::new();
    toml_files(&root, &mut files);
    files.sort();
    assert!(files.len() >= 9, "{files:?}");
    let (mut jobs, mut pipelines, mut sweeps) = (0, 0, 0);
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let table: toml::Table =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        if table.contains_key("grid") {
            let spec = SweepSpec::read(f).unwrap_or_else(|e| panic!("{e}"));
            let plan = SweepPlan::resolve(&spec, Path::new("runs/x"), &[])
                .unwrap_or_else(|e| panic!("{e}"));
            assert!(plan.points.len() >= 2);
            sweeps += 1;
        } else if table.contains_key("stage1") {
            let spec = PipelineSpec::read(f).unwrap_or_else(|e| panic!("{e}"));
            PipelinePlan::resolve(&spec, Path::new("runs/x"), &[])
                .unwrap_or_else(|e| panic!("{e}"));
            pipelines += 1;
        } else {
            let r = config::load(f, &[]).unwrap_or_else(|e| panic!("{e}"));
            let c = &r.config;
            if c.train.stage == 2 {
                assert!(
                    c.train.init_from.is_some(),
                    "{}: stage 2 names its stage-1 run",
                    f.display()
                );
            }
            jobs += 1;
        }
    }
    assert!(
        jobs >= 7 && pipelines >= 1 && sweeps >= 1,
        "{jobs} {pipelines} {sweeps}"
    );
    // the paper presets are the paper's numbers
    let s2 = config::load(&root.join("paper/nuscenes-stage2.toml"), &[])
        .unwrap()
        .config;
    assert_eq!((s2.model.embed_dims, s2.model.det.num_anchors), (256, 900));
    assert_eq!(s2.planner.num_det_context, 50);
    assert_eq!(s2.planner.ego_future_steps, 6);
    let s6 = config::load(&root.join("paper/nuscenes-stage2-6s.toml"), &[])
        .unwrap()
        .config;
    assert_eq!(s6.planner.ego_future_steps, 12);
    // the noise × history sweep spans the paper's grid
    let sweep = SweepSpec::read(&root.join("sweeps/noise-history.toml")).unwrap();
    assert_eq!(sweep.len(), 15);
}
