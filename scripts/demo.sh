#!/usr/bin/env bash
# The main job: set up (idempotent), then drive the forest route through the ROS 2 stack
# (simulator, waypoint, policy and recorder nodes, lockstep), recording it to MCAP.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. "${XT28_VENV:-.venv}/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VIRTUAL_ENV}"
# glibc's malloc on huge pages (read when a process starts: xt28_sim.malloc.MALLOC_HUGE_PAGES)
export GLIBC_TUNABLES="$(python -m xt28_sim.malloc)"
xt28-bringup "$@"
