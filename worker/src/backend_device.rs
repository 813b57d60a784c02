//! The compute backend of a worker, chosen at run time (`[train] device`).
//!
//! Burn 0.22 carries the backend on the [`Device`]; which backends exist is fixed when momad is
//! built (cargo features `wgpu`, `tch`, `cuda`; the default build has only `flex`). Rank `r` of a
//! job on a GPU kind uses GPU `gpus[r mod gpus.len()]`, or GPU `r mod n` when `gpus` is empty
//! and the machine has `n` of them ([`gpu_count`]). [`DeviceChoice::probe`] runs one small computation so that a
//! backend that is compiled in but absent at run time (no driver, no adapter, a LibTorch without
//! CUDA) fails with a message before any worker starts, not as a panic inside a rank.

use std::fmt;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// `[train] device`: the backend every worker of a job computes on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DeviceChoice {
    /// burn-flex on the CPU (always built; the default).
    #[default]
    #[serde(rename = "flex")]
    Flex,
    /// burn-wgpu (Vulkan, Metal, DX12 or WebGPU through CubeCL); feature `wgpu`.
    #[serde(rename = "wgpu")]
    Wgpu,
    /// LibTorch on the CPU; feature `tch` (LibTorch 2.9 from `scripts/install-libtorch.sh`).
    #[serde(rename = "tch-cpu")]
    TchCpu,
    /// LibTorch on an NVIDIA GPU; feature `tch` built against a CUDA LibTorch.
    #[serde(rename = "tch-cuda")]
    TchCuda,
    /// Burn's CubeCL CUDA backend on an NVIDIA GPU; feature `cuda`.
    #[serde(rename = "cuda")]
    Cuda,
}

/// Why a [`DeviceChoice`] cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// This build of momad does not contain the backend.
    #[error(
        "train.device = \"{device}\" needs momad built with the `{feature}` cargo feature \
         (e.g. `cargo build --release --features {feature}`); this build has: {built}"
    )]
    NotCompiled {
        /// The requested device.
        device: DeviceChoice,
        /// The cargo feature that provides it.
        feature: &'static str,
        /// The devices this build has.
        built: String,
    },
    /// The backend is built in but did not run a probe computation.
    #[error("train.device = \"{device}\" (GPU {index}) is not usable on this machine: {reason}")]
    Unavailable {
        /// The requested device.
        device: DeviceChoice,
        /// The GPU index probed (0 for CPU devices).
        index: usize,
        /// What failed, e.g. the missing library or driver.
        reason: String,
    },
    /// A GPU list entry or index is out of range.
    #[error("train.gpus = {gpus:?}: {reason}")]
    Gpus {
        /// The configured list.
        gpus: Vec<usize>,
        /// What is wrong with it.
        reason: String,
    },
}

/// A `train.device` / `--device` name that is not one of [`DeviceChoice::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown device {name:?} (one of {})", accepted_names())]
pub struct UnknownDevice {
    /// The name given.
    pub name: String,
}

fn accepted_names() -> String {
    let names: Vec<&str> = DeviceChoice::ALL.iter().map(|d| d.name()).collect();
    names.join(", ")
}

impl DeviceChoice {
    /// Every device kind, in the order of the docs.
    pub const ALL: [DeviceChoice; 5] = [
        DeviceChoice::Flex,
        DeviceChoice::Wgpu,
        DeviceChoice::TchCpu,
        DeviceChoice::TchCuda,
        DeviceChoice::Cuda,
    ];

    /// The config spelling (`"tch-cpu"` …).
    pub fn name(self) -> &'static str {
        match self {
            DeviceChoice::Flex => "flex",
            DeviceChoice::Wgpu => "wgpu",
            DeviceChoice::TchCpu => "tch-cpu",
            DeviceChoice::TchCuda => "tch-cuda",
            DeviceChoice::Cuda => "cuda",
        }
    }

    /// Parses the config spelling.
    ///
    /// # Errors
    /// The unknown name and the accepted ones.
    pub fn parse(name: &str) -> Result<Self, UnknownDevice> {
        Self::ALL
            .into_iter()
            .find(|d| d.name() == name.trim())
            .ok_or_else(|| UnknownDevice {
                name: name.to_string(),
            })
    }

    /// The cargo feature that builds this backend in (`None` for flex).
    pub fn feature(self) -> Option<&'static str> {
        match self {
            DeviceChoice::Flex => None,
            DeviceChoice::Wgpu => Some("wgpu"),
            DeviceChoice::TchCpu | DeviceChoice::TchCuda => Some("tch"),
            DeviceChoice::Cuda => Some("cuda"),
        }
    }

    /// Whether this build contains the backend.
    pub fn compiled(self) -> bool {
        match self {
            DeviceChoice::Flex => true,
            DeviceChoice::Wgpu => cfg!(feature = "wgpu"),
            DeviceChoice::TchCpu | DeviceChoice::TchCuda => cfg!(feature = "tch"),
            DeviceChoice::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// Whether the device is a GPU (one per rank, chosen by `train.gpus`).
    pub fn is_gpu(self) -> bool {
        matches!(
            self,
            DeviceChoice::Wgpu | DeviceChoice::TchCuda | DeviceChoice::Cuda
        )
    }

    /// The devices this build contains, comma-separated.
    pub fn built() -> String {
        let names: Vec<&str> = Self::ALL
            .iter()
            .filter(|d| d.compiled())
            .map(|d| d.name())
            .collect();
        names.join(", ")
    }

    /// The GPU index rank `rank` uses: `gpus[rank mod len]`, or `rank mod gpu_count()` when
    /// `gpus` is empty. 0 on CPU devices.
    pub fn gpu_index(self, rank: usize, gpus: &[usize]) -> usize {
        if !self.is_gpu() {
            0
        } else if gpus.is_empty() {
            rank % gpu_count()
        } else {
            gpus[rank % gpus.len()]
        }
    }

    /// The (non-autodiff) Burn device of rank `rank`.
    ///
    /// # Errors
    /// [`DeviceError::NotCompiled`] when this build lacks the backend.
    pub fn device(self, rank: usize, gpus: &[usize]) -> Result<Device, DeviceError> {
        if !self.compiled() {
            return Err(DeviceError::NotCompiled {
                device: self,
                feature: self.feature().unwrap_or("flex"),
                built: Self::built(),
            });
        }
        let index = self.gpu_index(rank, gpus);
        Ok(self.make(index))
    }

    #[allow(unused_variables, unreachable_code, deprecated)]
    fn make(self, index: usize) -> Device {
        match self {
            DeviceChoice::Flex => Device::flex(),
            #[cfg(feature = "wgpu")]
            // One adapter (or a CPU one such as lavapipe, which is not a discrete GPU): the
            // default adapter; several: the discrete GPU of the rank's index.
            DeviceChoice::Wgpu if index == 0 && gpu_count() <= 1 => {
                Device::wgpu(Default::default())
            }
            #[cfg(feature = "wgpu")]
            DeviceChoice::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(index)),
            #[cfg(feature = "tch")]
            DeviceChoice::TchCpu => Device::libtorch(),
            #[cfg(feature = "tch")]
            DeviceChoice::TchCuda => Device::libtorch_cuda(index),
            #[cfg(feature = "cuda")]
            DeviceChoice::Cuda => Device::cuda(index),
            #[allow(unreachable_patterns)]
            _ => unreachable!("{self} is not compiled in; device() checks first"),
        }
    }

    /// Checks that rank `rank`'s device exists and computes: builds it and runs a small matmul
    /// whose result is known, catching the backend's panic if the driver, adapter or library is
    /// missing.
    ///
    /// # Errors
    /// [`DeviceError::NotCompiled`] or [`DeviceError::Unavailable`] with the backend's message.
    pub fn probe(self, rank: usize, gpus: &[usize]) -> Result<(), DeviceError> {
        let device = self.device(rank, gpus)?;
        let index = self.gpu_index(rank, gpus);
        let unavailable = |reason: String| DeviceError::Unavailable {
            device: self,
            index,
            reason,
        };
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let result = std::panic::catch_unwind(move || {
            let a = Tensor::<2>::from_floats([[1.0, 2.0], [3.0, 4.0]], &device);
            let v = a.clone().matmul(a).into_data();
            v.convert::<f32>().try_into_vec::<f32>().unwrap_or_default()
        });
        std::panic::set_hook(previous);
        match result {
            Ok(v) if v == [7.0, 10.0, 15.0, 22.0] => Ok(()),
            Ok(v) => Err(unavailable(format!(
                "a 2×2 matmul returned {v:?} instead of [7, 10, 15, 22]"
            ))),
            Err(panic) => {
                let text = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "the backend panicked".into());
                Err(unavailable(text))
            }
        }
    }
}

/// GPUs visible to this process: the entries of `CUDA_VISIBLE_DEVICES` when it is set, else the
/// NVIDIA driver's `/proc/driver/nvidia/gpus/*`, else 1 (a machine whose GPU the driver does not
/// list, e.g. a Vulkan-only one: use `train.gpus` to spread ranks there).
pub fn gpu_count() -> usize {
    if let Ok(list) = std::env::var("CUDA_VISIBLE_DEVICES") {
        let n = list.split(',').filter(|s| !s.trim().is_empty()).count();
        if n > 0 {
            return n;
        }
    }
    std::fs::read_dir("/proc/driver/nvidia/gpus")
        .map(|d| d.count())
        .ok()
        .filter(|&n| n > 0)
        .unwrap_or(1)
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_and_parse() {
        for d in DeviceChoice::ALL {
            let json = serde_json::to_string(&d).unwrap();
            assert_eq!(json, format!("\"{}\"", d.name()));
            assert_eq!(serde_json::from_str::<DeviceChoice>(&json).unwrap(), d);
            assert_eq!(DeviceChoice::parse(d.name()).unwrap(), d);
        }
        let e = DeviceChoice::parse("gpu").unwrap_err();
        assert_eq!(e.name, "gpu");
        assert!(
            e.to_string()
                .contains("flex, wgpu, tch-cpu, tch-cuda, cuda"),
            "{e}"
        );
    }

    #[test]
    fn ranks_map_onto_the_gpu_list() {
        let d = DeviceChoice::Cuda;
        assert_eq!(d.gpu_index(0, &[]), 0);
        assert_eq!(d.gpu_index(3, &[]), 3 % gpu_count());
        assert_eq!(d.gpu_index(3, &[2, 5]), 5);
        assert_eq!(d.gpu_index(4, &[2, 5]), 2);
        assert_eq!(DeviceChoice::TchCpu.gpu_index(3, &[2, 5]), 0);
    }

    #[test]
    fn flex_probes_and_missing_backends_name_their_feature() {
        DeviceChoice::Flex.probe(0, &[]).unwrap();
        for d in DeviceChoice::ALL {
            if d.compiled() {
                continue;
            }
            let e = d.probe(0, &[]).unwrap_err().to_string();
            let feature = d.feature().unwrap();
            assert!(
                e.contains(&format!("`{feature}` cargo feature")) && e.contains(d.name()),
                "{e}"
            );
            assert!(e.contains("this build has: flex"), "{e}");
        }
    }
}
