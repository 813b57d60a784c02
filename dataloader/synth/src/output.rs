//! The output directory of a generation run. A `.momad_synth` marker (JSON) says the directory is
//! ours: it is written first with `"state": "writing"` and rewritten with `"state": "complete"` and
//! the summary only after the last file, so an interrupted run is recognisable. A non-empty
//! directory without our marker is never touched; one with it is cleared and regenerated.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use serde_json::{Value, json};

use super::error::SynthError;

/// Name of the marker file.
pub const MARKER: &str = ".momad_synth";
const GENERATOR: &str = "momad-synth";

/// A dataset directory being written.
#[derive(Debug)]
pub struct Output {
    root: PathBuf,
    files: AtomicUsize,
    bytes: AtomicU64,
}

/// State recorded in a directory's marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerState {
    /// A run is writing (or was interrupted).
    Writing,
    /// The last run finished.
    Complete,
}

/// Reads the marker of `root`: `None` when there is none or it is not ours.
pub fn marker_state(root: &Path) -> Option<MarkerState> {
    let text = fs::read_to_string(root.join(MARKER)).ok()?;
    let v: Value = serde_json::from_str(&text).ok()?;
    if v["generator"] != GENERATOR {
        return None;
    }
    match v["state"].as_str()? {
        "complete" => Some(MarkerState::Complete),
        _ => Some(MarkerState::Writing),
    }
}

impl Output {
    /// Prepares `root`: creates it, or clears it when it holds an earlier run of ours.
    ///
    /// # Errors
    /// [`SynthError::NotEmpty`] for a non-empty directory without our marker; [`SynthError::Io`].
    pub fn prepare(root: &Path) -> Result<Self, SynthError> {
        if root.exists() {
            let mut entries = fs::read_dir(root).map_err(|e| SynthError::io(root, e))?;
            if entries.next().is_some() {
                if marker_state(root).is_none() {
                    return Err(SynthError::NotEmpty {
                        path: root.to_path_buf(),
                    });
                }
                for entry in fs::read_dir(root).map_err(|e| SynthError::io(root, e))? {
                    let entry = entry.map_err(|e| SynthError::io(root, e))?;
                    let p = entry.path();
                    if p.file_name().is_some_and(|n| n == MARKER) {
                        continue;
                    }
                    let kind = entry.file_type().map_err(|e| SynthError::io(&p, e))?;
                    if kind.is_dir() {
                        fs::remove_dir_all(&p)
                    } else {
                        fs::remove_file(&p)
                    }
                    .map_err(|e| SynthError::io(&p, e))?;
                }
            }
        } else {
            fs::create_dir_all(root).map_err(|e| SynthError::io(root, e))?;
        }
        let out = Self {
            root: root.to_path_buf(),
            files: AtomicUsize::new(0),
            bytes: AtomicU64::new(0),
        };
        out.write_marker(&json!({"generator": GENERATOR, "state": "writing"}))?;
        Ok(out)
    }

    fn write_marker(&self, v: &Value) -> Result<(), SynthError> {
        let tmp = self.root.join(format!("{MARKER}.tmp"));
        let bytes = serde_json::to_vec_pretty(v).map_err(|e| SynthError::Json {
            path: tmp.clone(),
            source: e,
        })?;
        fs::write(&tmp, bytes).map_err(|e| SynthError::io(&tmp, e))?;
        let dst = self.root.join(MARKER);
        fs::rename(&tmp, &dst).map_err(|e| SynthError::io(&dst, e))
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes `bytes` to `rel` (a `/`-separated path below the root), creating folders.
    ///
    /// # Errors
    /// [`SynthError::Io`] naming the file.
    pub fn write(&self, rel: &str, bytes: &[u8]) -> Result<(), SynthError> {
        let path = self.root.join(rel);
        if let Some(dir) = path.parent() {
            fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
        }
        fs::write(&path, bytes).map_err(|e| SynthError::io(&path, e))?;
        self.files.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes.len() as u64, Ordering::Relaxed);
        Ok(())
    }

    /// Files and bytes written so far (marker excluded).
    pub fn counts(&self) -> (usize, u64) {
        (
            self.files.load(Ordering::Relaxed),
            self.bytes.load(Ordering::Relaxed),
        )
    }

    /// Marks the run complete, recording `summary`.
    ///
    /// # Errors
    /// [`SynthError::Io`] or [`SynthError::Json`].
    pub fn finish(&self, config: &Value, summary: &Value) -> Result<(), SynthError> {
        self.write_marker(&json!({"generator": GENERATOR, "state": "complete", "config": config, "summary": summary}))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let p =
            std::env::temp_dir().join(format!("momad_synth_output_{name}_{}", std::process::id()));
        let _ = fs::remove_dir_all(&p);
        p
    }

    #[test]
    fn refuses_foreign_directories_and_reuses_its_own() {
        let foreign = tmp("foreign");
        fs::create_dir_all(&foreign).expect("mkdir");
        fs::write(foreign.join("precious.txt"), b"keep me").expect("write");
        assert!(matches!(
            Output::prepare(&foreign),
            Err(SynthError::NotEmpty { .. })
        ));
        assert_eq!(
            fs::read(foreign.join("precious.txt")).expect("still there"),
            b"keep me"
        );

        let ours = tmp("ours");
        let out = Output::prepare(&ours).expect("fresh");
        out.write("a/b.txt", b"123").expect("write");
        assert_eq!(out.counts(), (1, 3));
        assert_eq!(marker_state(&ours), Some(MarkerState::Writing));
        out.finish(&json!({}), &json!({})).expect("finish");
        assert_eq!(marker_state(&ours), Some(MarkerState::Complete));
        let again = Output::prepare(&ours).expect("regenerate over our own output");
        assert!(!ours.join("a/b.txt").exists(), "old output cleared");
        assert_eq!(marker_state(&ours), Some(MarkerState::Writing));
        drop(again);
        let _ = fs::remove_dir_all(&foreign);
        let _ = fs::remove_dir_all(&ours);
    }
}
