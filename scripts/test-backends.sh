#!/usr/bin/env bash
# Tests that need an extra cargo feature, run by CI after the workspace suite: LibTorch on the CPU
# against flex — forward outputs, loss terms, gradients and 3 AdamW steps
# of the tiny stage-1 and stage-2 models (worker/tests/backend_parity.rs), and checkpoints and
# seeded initial weights across backends (worker/tests/backend_checkpoint.rs) — and, with the `mpi`
# feature, the hierarchical all-reduce over real MPI (worker/tests/mpi_inter_host.rs: `mpirun` on
# this machine, OpenMPI over TCP on loopback; the inter-host leg alone as 3 hosts x 1 and 2 hosts
# x 2 local ranks, and the whole all-reduce — one shm job per simulated host, MPI between them —
# as 2 x 1, 3 x 1 and 2 x 2, and through one MPI_THREAD_MULTIPLE agent per host whose bridge
# threads serve worker threads, 2 x 1 and 2 x 2; every worker the per-host, host-order sum bit
# for bit).
# The `cuda` backend is not built here: cubecl-cuda 0.11's build script downloads an LLVM bundle
# from GitHub (tracel-llvm-bundler), which this project's machines cannot reach; see the README's
# Backends section.
# Installs LibTorch 2.9 under target/libtorch first (scripts/install-libtorch.sh; cached) and
# OpenMPI + libclang from Debian (scripts/install-mpi.sh; nothing when present). Only the worker
# crate and what it depends on are built with `tch` and `mpi`; the default flex-only build of the
# workspace is untouched.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-libtorch.sh
scripts/install-mpi.sh
# shellcheck source=/dev/null
source target/libtorch/env.sh
# One cargo invocation, one feature resolution: the three test files share one build of the stack
# (a separate `--features mpi` invocation would compile burn a second time).
cargo test --release -p momad-worker --features tch,mpi --test backend_checkpoint --test backend_parity \
    --test mpi_inter_host -- --nocapture
