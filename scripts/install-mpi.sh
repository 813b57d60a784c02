#!/usr/bin/env bash
# Installs what the `mpi` feature and its test need, from Debian: OpenMPI (`mpirun`, the headers
# and libmpi that the `mpi` crate's build script reads through `mpicc`) and libclang (its bindgen).
# Does nothing when they are already there; needs root (apt-get) otherwise, and says so.
set -euo pipefail
retry=$(dirname "$0")/retry.sh

have() {
    command -v mpirun >/dev/null && command -v mpicc >/dev/null &&
        ldconfig -p 2>/dev/null | grep -q 'libclang'
}

if have; then
    echo "install-mpi: OpenMPI $(mpirun --version 2>/dev/null | head -1 | awk '{print $NF}') and libclang present"
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "install-mpi: OpenMPI or libclang missing; run as root, or install" \
        "openmpi-bin libopenmpi-dev libclang-dev yourself" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
"$retry" "the Debian package lists (apt-get update)" apt-get update -qq
"$retry" "OpenMPI and libclang (apt-get)" apt-get install -y -qq --no-install-recommends openmpi-bin libopenmpi-dev libclang-dev >/dev/null
have || { echo "install-mpi: installed, but mpirun, mpicc or libclang is still not found" >&2; exit 1; }
echo "install-mpi: installed OpenMPI $(mpirun --version 2>/dev/null | head -1 | awk '{print $NF}') and libclang"
