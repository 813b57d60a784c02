#!/usr/bin/env bash
# The GPU check, for a machine with an NVIDIA GPU and no Rust toolchain: runs unattended in
# about 8 minutes and writes JSON results into $OUT (default target/gpu-check).
#
# Prepare it on a build machine with scripts/gpu-bundle.sh (target/gpu-bundle: a stripped release
# binary with the `cuda` and `wgpu` features and the Vulkan loader); the configs and this script
# are in the working tree. On the GPU machine, from a copy of the tree carrying target/gpu-bundle:
#
#   OUT=/some/dir scripts/gpu-check.sh
#
# Steps (each under its own time limit; a failed step is recorded and the next one still runs):
#   1. probe: which of cuda and wgpu compute at all (`momad bench parity` probes first);
#   2. parity: tiny stage-1 / stage-2 forward, loss terms, gradients and 3 AdamW steps of cuda
#      and wgpu against flex (`momad bench parity --device cuda,wgpu --json`);
#   3. speed: the paper preset's training step per sample and its forward time on cuda and wgpu
#      (`momad bench model --preset paper --stage 2 --device cuda,wgpu --json`);
#   4. a 2-worker stage-1 training run sharing the one GPU on a small synthetic world generated
#      here (`momad data synth`), 40 steps, with its metrics.jsonl.
set -uo pipefail
cd "$(dirname "$0")/.."

BIN=${MOMAD_BIN:-target/gpu-bundle/momad}
OUT=${OUT:-target/gpu-check}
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

step parity 150 "$BIN" bench parity --device cuda,wgpu --json
step bench-paper 180 "$BIN" bench model --preset paper --stage 2 --reps 3 --device cuda,wgpu --json
step bench-tiny 60 "$BIN" bench model --preset tiny --stage 2 --reps 5 --device flex,cuda,wgpu --json

data=$OUT/synth
rm -rf "$data"
step synth 60 "$BIN" data synth --out "$data" --scenes 4 --frames-per-scene 20 --image-size 320x180
step train-cuda-ws2 120 "$BIN" train --config configs/synth-tiny/stage1.toml \
    --run-dir "$OUT/train-cuda-ws2" --no-progress \
    --set data.root="$data" --set train.steps=40 --set train.checkpoint_every=0 \
    --set train.device=cuda --set train.world_size=2
cp "$OUT/train-cuda-ws2/metrics.jsonl" "$OUT/train-cuda-ws2-metrics.jsonl" 2>/dev/null
rm -rf "$data" "$OUT/train-cuda-ws2/checkpoints"
echo "gpu-check: done in $((SECONDS - start)) s" | tee -a "$summary"
