#!/usr/bin/env bash
# Multi-host training with restarts: runs `mpirun MPIRUN_ARGS… MOMAD train --launcher mpi
# TRAIN_ARGS…` and, when the job fails (a worker or an agent died or hung on any host: the agents
# abort the whole MPI job), starts it again on every host with `--resume RUN_DIR`, from the newest
# checkpoint of the shared run directory, at most RESTARTS times. A usage error (exit 2: a bad
# config, hosts that disagree) and a stop by SIGINT/SIGTERM (130/143) are not restarted.
#
#   scripts/mpi-train.sh [--restarts N] [--momad BIN] MPIRUN_ARGS… -- TRAIN_ARGS…
#   scripts/mpi-train.sh --restarts 2 -np 2 --map-by ppr:1:node -- --config X --run-dir /shared/runs/x
#
# TRAIN_ARGS must name the run directory (--run-dir DIR, or --resume DIR to continue one). Under
# Slurm, run the same inside an allocation (`mpirun` reads it), or requeue the job instead.
# RESTARTS defaults to 0 (`train.max_restarts` is not read: with --launcher mpi a failure ends
# the MPI job, and only a new mpirun can start it again). MOMAD (or --momad) names the binary.
set -uo pipefail

restarts=0
momad=${MOMAD:-momad}
while [[ $# -gt 0 ]]; do
    case $1 in
        --restarts) restarts=$2; shift 2 ;;
        --momad) momad=$2; shift 2 ;;
        *) break ;;
    esac
done
mpirun_args=()
while [[ $# -gt 0 && $1 != "--" ]]; do
    mpirun_args+=("$1")
    shift
done
if [[ $# -eq 0 ]]; then
    echo "mpi-train.sh: missing -- before the momad train arguments" >&2
    exit 2
fi
shift
train_args=("$@")
run_dir=""
for ((i = 0; i < ${#train_args[@]}; i++)); do
    case ${train_args[i]} in
        --run-dir | --resume) run_dir=${train_args[i + 1]:-} ;;
    esac
done
if [[ -z $run_dir ]]; then
    echo "mpi-train.sh: name the run directory (--run-dir DIR or --resume DIR) so a restart can resume it" >&2
    exit 2
fi
# What a restart passes: --resume DIR and the options that are not part of the config.
resume_args=(--resume "$run_dir")
for ((i = 0; i < ${#train_args[@]}; i++)); do
    case ${train_args[i]} in
        --no-progress) resume_args+=(--no-progress) ;;
        --stop-after) resume_args+=(--stop-after "${train_args[i + 1]}") ;;
    esac
done

attempt=0
args=("${train_args[@]}")
while true; do
    mpirun "${mpirun_args[@]}" "$momad" train --launcher mpi "${args[@]}"
    rc=$?
    case $rc in
        0 | 2 | 130 | 143) exit "$rc" ;;
    esac
    if [[ $attempt -ge $restarts ]]; then
        echo "mpi-train.sh: the job failed (exit $rc); no restart left (--restarts $restarts)" >&2
        exit "$rc"
    fi
    if [[ ! -f $run_dir/config.toml ]]; then
        echo "mpi-train.sh: the job failed (exit $rc) before $run_dir was written; not restarting" >&2
        exit "$rc"
    fi
    attempt=$((attempt + 1))
    newest=$(ls -d "$run_dir"/checkpoints/step-* 2>/dev/null | sort | tail -n 1)
    echo "mpi-train.sh: the job failed (exit $rc); restarting every host from ${newest:-scratch} (restart $attempt of $restarts)" >&2
    args=("${resume_args[@]}")
done
