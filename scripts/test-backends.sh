#!/usr/bin/env bash
# Backend parity tests that need an extra backend: LibTorch on the CPU against flex
# (model/tests/backend_parity.rs, `tch` feature). Installs LibTorch 2.9 under target/libtorch
# first (scripts/install-libtorch.sh; cached). Builds only the model crate with `tch`, so the
# workspace's default flex-only build is untouched.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-libtorch.sh
# shellcheck source=/dev/null
source target/libtorch/env.sh
cargo test --release -p momad-model --features tch --test backend_parity -- --nocapture
