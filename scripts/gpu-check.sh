#!/usr/bin/env bash
# The GPU check, for a machine with an NVIDIA GPU and no Rust toolchain: runs unattended in
# about 8 minutes and writes JSON results into $OUT (default target/gpu-check).
#
# Prepare it on a build machine with scripts/gpu-bundle.sh (target/gpu-bundle: a stripped release
# binary with the `wgpu` feature — and `cuda` where the build machine can fetch cubecl-cuda's LLVM
# bundle, MOMAD_GPU_FEATURES=wgpu,cuda — and the Vulkan loader); the configs and this script are in
# the working tree. On the GPU machine, from a copy of the tree carrying target/gpu-bundle:
#
#   OUT=/some/dir scripts/gpu-check.sh       # GPU_DEVICES=wgpu (default) or wgpu,cuda
#
# Steps (each under its own time limit, 450 s in all; a failed step is recorded and the next one
# still runs):
#   1. parity: tiny stage-1 / stage-2 forward, loss terms, gradients and 3 AdamW steps of each GPU
#      device against flex (`momad bench parity --device $GPU_DEVICES --json`; it probes first);
#   2. speed: the paper preset's training step per sample and inference frames/s on each, and the
#      tiny preset's beside flex (`momad bench model --device …`);
#   3. a 2-worker stage-1 training run sharing the one GPU on a small synthetic world generated
#      here (`momad data synth`), 40 steps, with its metrics.jsonl.
set -uo pipefail
cd "$(dirname "$0")/.."

BIN=${MOMAD_BIN:-target/gpu-bundle/momad}
OUT=${OUT:-target/gpu-check}
DEVICES=${GPU_DEVICES:-wgpu}
TRAIN_DEVICE=${DEVICES%%,*}
mkdir -p "$OUT"
# The bundled Vulkan loader (libvulkan.so.1), if any; the NVIDIA driver provides the ICD.
libs=$(cd "$(dirname "$BIN")" && pwd)/gpu-libs
if [[ -d $libs ]]; then
    export LD_LIBRARY_PATH=$libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
start=$SECONDS
summary=$OUT/summary.txt
: > "$summary"

step() {
    local name=$1 limit=$2
    shift 2
    local t0=$SECONDS
    timeout --kill-after=10 "$limit" "$@" > "$OUT/$name.json" 2> "$OUT/$name.log"
    local rc=$?
    echo "gpu-check: $name rc=$rc in $((SECONDS - t0)) s (total $((SECONDS - start)) s)" | tee -a "$summary"
}

{
    echo "host: $(hostname)"
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1
    "$BIN" --version
} > "$OUT/machine.txt" 2>&1

step parity 120 "$BIN" bench parity --device "$DEVICES" --json
step bench-paper 150 "$BIN" bench model --preset paper --stage 2 --reps 3 --device "$DEVICES" --json
step bench-tiny 45 "$BIN" bench model --preset tiny --stage 2 --reps 5 --device "flex,$DEVICES" --json

data=$OUT/synth
rm -rf "$data"
step synth 45 "$BIN" data synth --out "$data" --scenes 4 --frames-per-scene 20 --image-size 320x180
step train-gpu-ws2 90 "$BIN" train --config configs/synth-tiny/stage1.toml \
    --run-dir "$OUT/train-gpu-ws2" --no-progress \
    --set data.root="$data" --set train.steps=40 --set train.checkpoint_every=0 \
    --set train.device="$TRAIN_DEVICE" --set train.world_size=2
cp "$OUT/train-gpu-ws2/metrics.jsonl" "$OUT/train-gpu-ws2-metrics.jsonl" 2>/dev/null
rm -rf "$data" "$OUT/train-gpu-ws2/checkpoints"
echo "gpu-check: done in $((SECONDS - start)) s" | tee -a "$summary"
