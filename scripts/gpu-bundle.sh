#!/usr/bin/env bash
# Builds what scripts/gpu-check.sh needs on a GPU machine without a Rust toolchain into
# target/gpu-bundle (must stay under 64 MiB to travel): a stripped release `momad` with the
# `wgpu` feature (MOMAD_GPU_FEATURES=wgpu,cuda adds Burn's CUDA backend where the build machine can
# download cubecl-cuda's LLVM bundle from GitHub; this project's cannot) and the Vulkan loader (Debian's libvulkan1, unpacked into
# gpu-libs/). The configs and the script come from the working tree.
#
#   scripts/gpu-bundle.sh    # then, on the GPU machine: MOMAD_BIN=target/gpu-bundle/momad \
#                            #   scripts/gpu-check.sh   (with target/gpu-bundle carried along)
set -euo pipefail
cd "$(dirname "$0")/.."
out=target/gpu-bundle
mkdir -p "$out"
t0=$SECONDS
CARGO_PROFILE_RELEASE_DEBUG=0 CARGO_PROFILE_RELEASE_STRIP=symbols \
    CARGO_TARGET_DIR=target/gpu-build cargo build --release --features "${MOMAD_GPU_FEATURES:-wgpu}" --bin momad
echo "gpu-bundle: build $((SECONDS - t0)) s"
cp target/gpu-build/release/momad "$out/momad"
if [[ ! -e $out/gpu-libs/libvulkan.so.1 ]]; then
    tmp=$(mktemp -d)
    (cd "$tmp" && apt-get download libvulkan1 >/dev/null)
    dpkg-deb -x "$tmp"/libvulkan1_*.deb "$tmp/x"
    mkdir -p "$out/gpu-libs"
    cp -L "$tmp"/x/usr/lib/x86_64-linux-gnu/libvulkan.so.1 "$out/gpu-libs/"
    rm -rf "$tmp"
fi
size=$(du -sb "$out" | cut -f1)
echo "gpu-bundle: $out is $((size / 1048576)) MiB ($(ls "$out" | tr '\n' ' '))"
if (( size > 64 * 1048576 )); then
    echo "gpu-bundle: over the 64 MiB that can travel to the GPU machine" >&2
    exit 1
fi
