//! Evaluation workers build the model from the run's `worker.json`, the reports label it from
//! its `config.toml`: [`check_worker_agreement`] refuses a run whose two disagree on what
//! defines the network and its decoding (`[model]`, and `[planner]` in stage 2), so that no
//! table names one model while the workers evaluated another.

use std::path::Path;

use serde_json::Value;

use crate::config::ResolvedConfig;

/// The first key under `prefix` where `a` and `b` differ, with both values.
fn first_difference(prefix: &str, a: &Value, b: &Value) -> Option<(String, Value, Value)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let (va, vb) = (
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                );
                first_difference(&format!("{prefix}.{k}"), va, vb)
            })
        }
        _ if a == b => None,
        _ => Some((prefix.to_string(), a.clone(), b.clone())),
    }
}

/// Checks that `<run>/worker.json` holds the `[model]` (and in stage 2 the `[planner]`) of
/// `resolved`, the run's `config.toml`.
///
/// # Errors
/// An unreadable `worker.json`, or the first key on which the two differ, with both values.
pub fn check_worker_agreement(run_dir: &Path, resolved: &ResolvedConfig) -> anyhow::Result<()> {
    let run = momad_worker::run_dir::RunDir::new(run_dir);
    let path = run.worker_config();
    // Through the type, so that fields added since the run was written take their defaults on
    // both sides.
    let worker: momad_worker::config::WorkerConfig = momad_worker::checkpoint::read_json(&path)?;
    let cfg = &resolved.config;
    let mut sections = vec![(
        "model",
        serde_json::to_value(&cfg.model)?,
        serde_json::to_value(&worker.model)?,
    )];
    if cfg.train.stage == 2 {
        sections.push((
            "planner",
            serde_json::to_value(&cfg.planner)?,
            serde_json::to_value(&worker.planner)?,
        ));
    }
    for (name, from_config, from_worker) in sections {
        if let Some((key, c, w)) = first_difference(name, &from_config, &from_worker) {
            anyhow::bail!(
                "{} and {} disagree on {key} ({c} in config.toml, {w} in worker.json); the \
                 evaluation workers build the model from worker.json: edit both or neither",
                run.config().display(),
                path.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_whose_worker_json_differs_from_its_config_is_refused() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let base = tmp.path().join("run.toml");
        std::fs::write(&base, "[train]\nstage = 2\ninit_from = \"s1\"\n")
            .unwrap_or_else(|e| panic!("{e}"));
        let resolved = crate::config::load(&base, &[]).unwrap_or_else(|e| panic!("{e}"));
        let cfg = &resolved.config;
        let worker = momad_worker::config::WorkerConfig {
            data: cfg.data.clone(),
            model: cfg.model.clone(),
            train: cfg.train.clone(),
            comm: cfg.comm.clone(),
            planner: cfg.planner.clone(),
        };
        let path = tmp.path().join("worker.json");
        let write = |w: &momad_worker::config::WorkerConfig| {
            std::fs::write(&path, serde_json::to_vec(w).unwrap_or_default())
                .unwrap_or_else(|e| panic!("{e}"));
        };
        write(&worker);
        check_worker_agreement(tmp.path(), &resolved).unwrap_or_else(|e| panic!("{e}"));
        let mut other = worker.clone();
        other.planner.history_frames = cfg.planner.history_frames + 1;
        write(&other);
        let err = check_worker_agreement(tmp.path(), &resolved)
            .map(|()| String::new())
            .unwrap_or_else(|e| e.to_string());
        assert!(err.contains("disagree on planner.history_frames"), "{err}");
        // the training settings may differ (evaluation sets its own world size)
        let mut train = worker.clone();
        train.train.world_size += 1;
        write(&train);
        check_worker_agreement(tmp.path(), &resolved).unwrap_or_else(|e| panic!("{e}"));
    }

    #[test]
    fn the_first_differing_key_is_named_with_both_values() {
        let a = serde_json::json!({"variant": "momad", "det": {"layers": 3, "points": 4}});
        let b = serde_json::json!({"variant": "momad", "det": {"layers": 3, "points": 6}});
        assert_eq!(
            first_difference("model", &a, &b),
            Some((
                "model.det.points".into(),
                serde_json::json!(4),
                serde_json::json!(6)
            ))
        );
        assert_eq!(first_difference("model", &a, &a), None);
        let missing = serde_json::json!({"variant": "momad"});
        assert!(first_difference("model", &a, &missing).is_some_and(|(k, _, _)| k == "model.det"));
    }
}
