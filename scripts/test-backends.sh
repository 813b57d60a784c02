#!/usr/bin/env bash
# Tests that need an extra backend, run by CI after the workspace suite: LibTorch on the CPU
# against flex — forward outputs, loss terms, gradients and 3 AdamW steps
# of the tiny stage-1 and stage-2 models (worker/tests/backend_parity.rs), and checkpoints and
# seeded initial weights across backends (worker/tests/backend_checkpoint.rs).
# The `cuda` backend is not built here: cubecl-cuda 0.11's build script downloads an LLVM bundle
# from GitHub (tracel-llvm-bundler), which this project's machines cannot reach; see the README's
# Backends section.
# Installs LibTorch 2.9 under target/libtorch first (scripts/install-libtorch.sh; cached). Only the
# worker crate and what it depends on are built with `tch`; the default flex-only build of the
# workspace is untouched.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-libtorch.sh
# shellcheck source=/dev/null
source target/libtorch/env.sh
# One cargo invocation, one feature resolution: both test files share one build of the stack.
cargo test --release -p momad-worker --features tch --test backend_checkpoint --test backend_parity \
    -- --nocapture
