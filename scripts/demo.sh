#!/usr/bin/env bash
# The main job: set up (idempotent), then run the demo drive.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. "${XT28_VENV:-.venv}/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VIRTUAL_ENV}"
xt28-demo "$@"
