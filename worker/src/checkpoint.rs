//! Checkpoints: weights (safetensors, keyed by module path), optimiser state, the run state
//! (step, sampler position, counters) and every slot's temporal state, written atomically
//! (temporary folder, fsync, rename, fsync of the parent) with the last K kept.
//!
//! Layout of `<run>/checkpoints/step-000050/`: `model.safetensors`, `optimizer-backbone.bin`,
//! `optimizer-rest.bin`, `state.json`, `slots/slot-00003.json` (one per global slot). A folder
//! that exists under its final name is complete; `.tmp-step-NNNNNN-<job>` folders are leftovers of an
//! interrupted write and are ignored (and removed when the next checkpoint begins).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;
use safetensors::tensor::{Dtype, TensorView};

use crate::run_dir::RunDir;

/// Checkpoint errors; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing a file failed (disk full, permissions, …). Nothing already written is
    /// touched: the previous complete checkpoint stays valid.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// A file is not what it should be.
    #[error("checkpoint {path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The checkpoint does not fit the model.
    #[error("checkpoint {path}: parameter `{param}` {reason}")]
    Mismatch {
        /// The weights file.
        path: PathBuf,
        /// Module path of the parameter.
        param: String,
        /// e.g. "has shape [64, 3] in the checkpoint but [128, 3] in the model".
        reason: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Folder name of the checkpoint of `step`.
pub fn step_dir_name(step: u64) -> String {
    format!("step-{step:06}")
}

/// `<run>/checkpoints` ([`RunDir::checkpoints`]).
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    RunDir::new(run).checkpoints()
}

/// The temporary folder job `job` writes the checkpoint of `step` into before it renames it
/// (the job id keeps two writers apart even if the run-directory lock were bypassed).
pub fn tmp_dir(run: &Path, step: u64, job: &str) -> PathBuf {
    checkpoints_dir(run).join(format!(".tmp-{}-{job}", step_dir_name(step)))
}

/// Complete checkpoints of a run, oldest first, as `(step, folder)`.
pub fn list(run: &Path) -> Vec<(u64, PathBuf)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(checkpoints_dir(run)) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(n) = name
                .strip_prefix("step-")
                .and_then(|s| s.parse::<u64>().ok())
                && e.path().join("state.json").is_file()
            {
                out.push((n, e.path()));
            }
        }
    }
    out.sort();
    out
}

/// The newest complete checkpoint of a run.
pub fn latest(run: &Path) -> Option<(u64, PathBuf)> {
    list(run).pop()
}

/// Prepares an empty temporary folder for job `job`'s checkpoint of `step`, after removing every
/// `.tmp-*` leftover of interrupted writes (the run directory is locked by one coordinator, so
/// none of them is being written).
///
/// # Errors
/// When a leftover cannot be removed or the folder cannot be created.
pub fn begin(run: &Path, step: u64, job: &str) -> Result<PathBuf, CheckpointError> {
    let dir = checkpoints_dir(run);
    if let Ok(rd) = std::fs::read_dir(&dir) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(".tmp-") {
                let p = e.path();
                std::fs::remove_dir_all(&p).map_err(io(&p))?;
            }
        }
    }
    let tmp = tmp_dir(run, step, job);
    std::fs::create_dir_all(tmp.join("slots")).map_err(io(&tmp))?;
    Ok(tmp)
}

/// Writes `bytes` to `path` and fsyncs it.
///
/// # Errors
/// Any write error (e.g. a full disk), naming the file.
pub fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

fn sync_dir(dir: &Path) -> Result<(), CheckpointError> {
    File::open(dir).and_then(|f| f.sync_all()).map_err(io(dir))
}

/// Renames the temporary folder of `step` to its final name, fsyncs, and deletes all but the newest
/// `keep` checkpoints. Returns the final folder.
///
/// # Errors
/// When a sync or the rename fails (the previous checkpoints are left as they were).
pub fn finish(run: &Path, step: u64, job: &str, keep: usize) -> Result<PathBuf, CheckpointError> {
    let tmp = tmp_dir(run, step, job);
    sync_dir(&tmp.join("slots"))?;
    sync_dir(&tmp)?;
    let dst = checkpoints_dir(run).join(step_dir_name(step));
    if dst.exists() {
        std::fs::remove_dir_all(&dst).map_err(io(&dst))?;
    }
    std::fs::rename(&tmp, &dst).map_err(io(&dst))?;
    sync_dir(&checkpoints_dir(run))?;
    let all = list(run);
    if all.len() > keep {
        for (_, old) in &all[..all.len() - keep] {
            let _ = std::fs::remove_dir_all(old);
        }
    }
    Ok(dst)
}

/// The model weights file of a checkpoint folder.
pub fn weights_file(dir: &Path) -> PathBuf {
    dir.join("model.safetensors")
}

/// Path of global slot `slot`'s temporal-state file inside a checkpoint folder.
pub fn slot_file(dir: &Path, slot: usize) -> PathBuf {
    dir.join("slots").join(format!("slot-{slot:05}.json"))
}

/// Writes a serde value as JSON (fsynced).
///
/// # Errors
/// Serialisation or write errors, naming the file.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    let bytes = serde_json::to_vec(value).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    write_synced(path, &bytes)
}

/// Reads a JSON file written by [`write_json`].
///
/// # Errors
/// Missing, unreadable or malformed files, naming the file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    serde_json::from_slice(&bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

struct Paths(Vec<String>);

impl Paths {
    fn path(&self) -> String {
        self.0
            .iter()
            .filter(|s| !s.is_empty())
            .cloned()
            .collect::<Vec<_>>()
            .join(".")
    }
}

/// Every float parameter (trainable or not) as `path → (shape, values)`.
pub fn named_params<M: Module>(m: &M) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    struct V(Paths, BTreeMap<String, (Vec<usize>, Vec<f32>)>);
    impl ModuleVisitor for V {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.0.0.push(name.into());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.0.0.pop();
        }
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let t = p.val();
            let shape = t.dims().to_vec();
            let v = t
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_default();
            self.1.insert(self.0.path(), (shape, v));
        }
    }
    let mut v = V(Paths(Vec::new()), BTreeMap::new());
    m.visit(&mut v);
    v.1
}

/// Writes the weights of `m` as safetensors (fsynced).
///
/// # Errors
/// Write errors, naming the file.
pub fn save_weights<M: Module>(m: &M, path: &Path) -> Result<(), CheckpointError> {
    let params = named_params(m);
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = params
        .into_iter()
        .map(|(k, (shape, v))| (k, shape, v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(k, shape, b)| {
            TensorView::new(Dtype::F32, shape.clone(), b)
                .map(|v| (k.clone(), v))
                .map_err(|e| CheckpointError::Format {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                })
        })
        .collect::<Result<_, _>>()?;
    let meta = std::collections::HashMap::from([("format".to_string(), "momad".to_string())]);
    let out = safetensors::serialize(views, Some(meta)).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    write_synced(path, &out)
}

/// How [`load_weights`] treats model parameters the file does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissingParams {
    /// Every model parameter must be in the file (resume).
    Error,
    /// Keep the model's initial values (stage 2 from a stage-1 checkpoint).
    KeepInitial,
}

/// What [`load_weights`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Parameters loaded from the file.
    pub loaded: usize,
    /// Model parameters absent from the file (kept at their initial values).
    pub missing: Vec<String>,
    /// File tensors the model has no parameter for.
    pub unused: Vec<String>,
}

/// Loads safetensors weights into `m` by module path, keeping parameter ids.
///
/// # Errors
/// An unreadable file, a shape mismatch (naming the parameter and both shapes), or — with
/// [`MissingParams::Error`] — a parameter the file lacks.
pub fn load_weights<M: Module>(
    m: M,
    path: &Path,
    missing: MissingParams,
) -> Result<(M, LoadReport), CheckpointError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let st =
        safetensors::SafeTensors::deserialize(&bytes).map_err(|e| CheckpointError::Format {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    let mut file: BTreeMap<String, (Vec<usize>, Vec<f32>)> = BTreeMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(CheckpointError::Mismatch {
                path: path.to_path_buf(),
                param: name,
                reason: format!("is stored as {:?}, expected F32", view.dtype()),
            });
        }
        let v: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        file.insert(name, (view.shape().to_vec(), v));
    }
    load_named(m, &file, missing, path)
}

/// Loads named host values (as [`named_params`] returns them) into `m` by module path, keeping
/// parameter ids and each parameter's device: the one path by which weights cross backends.
/// `origin` names the source in errors.
///
/// # Errors
/// A shape mismatch (naming the parameter and both shapes) or, with [`MissingParams::Error`],
/// a parameter `file` lacks.
pub fn load_named<M: Module>(
    m: M,
    file: &BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    missing: MissingParams,
    origin: &Path,
) -> Result<(M, LoadReport), CheckpointError> {
    let path = origin;
    let model_params = named_params(&m);
    for (name, (shape, _)) in &model_params {
        match file.get(name) {
            Some((fshape, _)) if fshape != shape => {
                return Err(CheckpointError::Mismatch {
                    path: path.to_path_buf(),
                    param: name.clone(),
                    reason: format!(
                        "has shape {fshape:?} in the checkpoint but {shape:?} in the model"
                    ),
                });
            }
            None if missing == MissingParams::Error => {
                return Err(CheckpointError::Mismatch {
                    path: path.to_path_buf(),
                    param: name.clone(),
                    reason: "is missing from the checkpoint".into(),
                });
            }
            _ => {}
        }
    }
    let mut report = LoadReport {
        unused: file
            .keys()
            .filter(|k| !model_params.contains_key(*k))
            .cloned()
            .collect(),
        missing: model_params
            .keys()
            .filter(|k| !file.contains_key(*k))
            .cloned()
            .collect(),
        loaded: 0,
    };
    struct Loader<'a> {
        paths: Paths,
        file: &'a BTreeMap<String, (Vec<usize>, Vec<f32>)>,
        loaded: usize,
    }
    impl ModuleMapper for Loader<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.paths.0.push(name.into());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.paths.0.pop();
        }
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let Some((shape, values)) = self.file.get(&self.paths.path()) else {
                return p;
            };
            self.loaded += 1;
            let shape = shape.clone();
            let values = values.clone();
            p.map(move |t| {
                let device = t.device();
                let require_grad = t.is_require_grad();
                let fresh = Tensor::<D>::from_data(TensorData::new(values, shape), &device);
                if require_grad {
                    fresh.require_grad()
                } else {
                    fresh
                }
            })
        }
    }
    let mut loader = Loader {
        paths: Paths(Vec::new()),
        file,
        loaded: 0,
    };
    let m = m.map(&mut loader);
    report.loaded = loader.loaded;
    Ok((m, report))
}

#[cfg(test)]
mod tests {
    use burn::nn::{Linear, LinearConfig};

    use super::*;
    use crate::params::{ParamLayout, assign_deterministic_ids, params_flat};

    #[derive(Module, Debug)]
    struct Toy {
        a: Linear,
        b: Option<Linear>,
    }

    fn toy(device: &Device, with_b: bool, width: usize) -> Toy {
        Toy {
            a: LinearConfig::new(3, width).init(device),
            b: with_b.then(|| LinearConfig::new(width, 2).init(device)),
        }
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("momad-ckpt-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn weights_round_trip_bit_identical_and_keep_ids() {
        let device = Device::flex().autodiff();
        device.seed(1);
        let a = assign_deterministic_ids(toy(&device, true, 4));
        let d = tmp("rt");
        save_weights(&a, &d.join("m.safetensors")).unwrap();
        device.seed(2);
        let b = assign_deterministic_ids(toy(&device, true, 4));
        assert_ne!(params_flat(&a), params_flat(&b));
        let (b, rep) = load_weights(b, &d.join("m.safetensors"), MissingParams::Error).unwrap();
        assert_eq!(params_flat(&a), params_flat(&b));
        assert_eq!(rep.loaded, 4);
        let ids = |m: &Toy| {
            ParamLayout::of(m)
                .entries()
                .iter()
                .map(|e| e.id)
                .collect::<Vec<_>>()
        };
        assert_eq!(ids(&a), ids(&b));
        assert!(
            ParamLayout::of(&b).total() > 0,
            "loaded parameters are still trainable"
        );
    }

    #[test]
    fn mismatches_name_the_parameter() {
        let device = Device::flex().autodiff();
        let d = tmp("mm");
        save_weights(&toy(&device, false, 4), &d.join("m.safetensors")).unwrap();
        let e = load_weights(
            toy(&device, false, 5),
            &d.join("m.safetensors"),
            MissingParams::Error,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains(
                "parameter `a.bias` has shape [4] in the checkpoint but [5] in the model"
            ),
            "{e}"
        );
        let e = load_weights(
            toy(&device, true, 4),
            &d.join("m.safetensors"),
            MissingParams::Error,
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("`b.bias` is missing from the checkpoint"),
            "{e}"
        );
        let (_, rep) = load_weights(
            toy(&device, true, 4),
            &d.join("m.safetensors"),
            MissingParams::KeepInitial,
        )
        .unwrap();
        assert_eq!(
            rep.missing,
            vec!["b.bias".to_string(), "b.weight".to_string()]
        );
        std::fs::write(d.join("bad.safetensors"), b"garbage").unwrap();
        let e = load_weights(
            toy(&device, false, 4),
            &d.join("bad.safetensors"),
            MissingParams::Error,
        )
        .unwrap_err();
        assert!(e.to_string().contains("bad.safetensors"), "{e}");
    }

    #[test]
    fn atomic_finish_and_keep_last_k() {
        let run = tmp("keep");
        for step in [10, 20, 30] {
            let t = begin(&run, step, "j1").unwrap();
            write_json(&t.join("state.json"), &step).unwrap();
            write_json(&slot_file(&t, 0), &"slot").unwrap();
            finish(&run, step, "j1", 2).unwrap();
        }
        let steps: Vec<u64> = list(&run).into_iter().map(|(s, _)| s).collect();
        assert_eq!(steps, vec![20, 30]);
        // An interrupted write (tmp folder only) is not a checkpoint.
        let t = begin(&run, 40, "j1").unwrap();
        write_json(&t.join("state.json"), &40u64).unwrap();
        assert_eq!(latest(&run).map(|(s, _)| s), Some(30));
        let (_, dir) = latest(&run).unwrap();
        let v: u64 = read_json(&dir.join("state.json")).unwrap();
        assert_eq!(v, 30);
    }

    #[test]
    fn temp_folders_carry_the_job_and_leftovers_are_swept_when_a_checkpoint_begins() {
        let run = tmp("sweep");
        let stale = begin(&run, 40, "jold").unwrap();
        write_json(&stale.join("state.json"), &40u64).unwrap();
        assert!(
            stale.ends_with(".tmp-step-000040-jold"),
            "{}",
            stale.display()
        );
        let other_step = tmp_dir(&run, 10, "jolder");
        std::fs::create_dir_all(&other_step).unwrap();
        let t = begin(&run, 40, "jnew").unwrap();
        assert_ne!(t, stale);
        assert!(t.ends_with(".tmp-step-000040-jnew"));
        assert!(
            !stale.exists() && !other_step.exists(),
            "leftovers were not swept"
        );
        assert!(t.join("slots").is_dir());
        write_json(&t.join("state.json"), &40u64).unwrap();
        finish(&run, 40, "jnew", 3).unwrap();
        assert_eq!(latest(&run).map(|(s, _)| s), Some(40));
    }
}
