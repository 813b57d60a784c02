#!/usr/bin/env bash
# Installs the oracles the tests compare against, once (idempotent): the official nuscenes-devkit,
# the mcap reader and jsonschema in a venv under target/, and the official Foxglove JSON schemas
# (npm @foxglove/schemas). Run by .ci/run, and by the tests themselves when an oracle is missing.
set -euo pipefail
cd "$(dirname "$0")/../.."

if ! target/oracle-venv/bin/python -c 'import nuscenes, mcap, jsonschema' 2>/dev/null; then
  python3 -m venv target/oracle-venv
  scripts/retry.sh "nuscenes-devkit, mcap and jsonschema (pip)" \
    target/oracle-venv/bin/pip install --quiet --disable-pip-version-check \
    nuscenes-devkit==1.2.0 mcap==1.6.0 jsonschema
fi

if [ ! -f target/foxglove-schemas/CompressedImage.json ]; then
  mkdir -p target/npm
  scripts/retry.sh "@foxglove/schemas (npm)" \
    bash -c 'cd target/npm && npm pack --silent @foxglove/schemas@2.1.0 >/dev/null'
  (cd target/npm && tar xzf foxglove-schemas-2.1.0.tgz)
  node tests/oracles/export_foxglove_schemas.js target/npm/package/dist/jsonschema/index.js target/foxglove-schemas
fi
