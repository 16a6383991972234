#!/usr/bin/env bash
# The test command: set up (idempotent), lint, then run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. "${XT28_VENV:-.venv}/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VIRTUAL_ENV}"
ruff check .
# pytest-xdist: the test files over XT28_TEST_WORKERS processes (default 3 on 2 cores: many tests wait on
# ROS, Ray or subprocesses); a file's tests stay together (its module fixtures are built once), the slowest
# files first (tests/conftest.py: SLOWEST_FIRST, kept in that order by --no-loadscope-reorder)
python -m pytest -q -n "${XT28_TEST_WORKERS:-3}" --dist loadfile --no-loadscope-reorder "$@"
