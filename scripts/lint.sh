#!/usr/bin/env bash
# The size bound of the house style: no function over clippy's 100 lines (`clippy::too_many_lines`,
# counting code lines only). Every function meets it now; a function that cannot be split yet may carry
# `#[allow(clippy::too_many_lines)] // long: to be split into named steps` until it is; remove the allow when
# one is split. Other clippy lints are not enforced here. A check build (dev profile, target/debug).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo clippy --workspace --all-targets --quiet -- -A clippy::all -D clippy::too_many_lines
