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
# for bit); and `momad train --launcher mpi` end to end (tests/mpi_launcher.rs: 2 hosts x 1 equal
# 1 host x 2 bit for bit, 2 x 2 match 1 x 4; a worker killed or hung, or an agent killed or
# stopped, on one host stops both; resume; scripts/mpi-train.sh's restart; a config mismatch
# refused).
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
# One package set and feature list for every cargo call below, so they share one feature
# resolution and one build of the stack (another set, e.g. `-p momad-worker` alone, resolves burn's
# features differently and compiles burn a second time, ~9 min here).
stack=(-p momad-worker -p momad --features tch,mpi)
cargo test --release "${stack[@]}" --test backend_checkpoint --test backend_parity \
    --test mpi_inter_host -- --nocapture
# `momad train --launcher mpi` as simulated hosts (tests/mpi_launcher.rs).
cargo test --release "${stack[@]}" --test integration -- mpi_launcher --nocapture
