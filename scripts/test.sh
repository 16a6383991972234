#!/usr/bin/env bash
# The test command: set up (idempotent), lint, then run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. "${XT28_VENV:-.venv}/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VIRTUAL_ENV}"
# glibc's malloc on huge pages in every process of the suite (read when a process starts; a lesson's height field
# builds in half the time: xt28_sim.malloc.MALLOC_HUGE_PAGES; the suite's first phase 300 -> 288 s, one A/B pair)
export GLIBC_TUNABLES="$(python -m xt28_sim.malloc)"
ruff check .
# Two phases.  1: pytest-xdist, the test files over XT28_TEST_WORKERS processes (default 3 on 2 cores: many
# tests wait on ROS, Ray or subprocesses); a file's tests stay together (its module fixtures are built once), the
# slowest files first (tests/conftest.py: SLOWEST_FIRST, kept in that order by --no-loadscope-reorder).
# 2: the tests marked wallclock (rates and deadlines of wall-clock time: a 1 kHz flood, the realtime loop, the
# watchdog) alone in one process, so that they do not measure the other processes' load.
# Both phases run; the first failure's exit status is the script's (pytest's 5, "no test selected", counts as
# a pass where arguments pick the tests of one phase only).
parallel=0
python -m pytest -q -n "${XT28_TEST_WORKERS:-3}" --dist loadfile --no-loadscope-reorder -m "not wallclock" "$@" \
    || parallel=$?
alone=0
targets=("$@")
if [ "$#" -eq 0 ]; then
    # only the files that mark such tests (every way of marking one names pytest.mark.wallclock): collecting the
    # whole suite again would import all of it (~4 s) for these six tests
    mapfile -t targets < <(grep -rl --include='test_*.py' --include='*_test.py' 'mark.wallclock' tests | sort)
fi
python tests/wait_until_quiet.py || echo "[test] could not tell whether the CPUs are idle; the wallclock tests run anyway"  # (alone means alone: what the first phase leaves winding down too)
python -m pytest -q -p no:xdist -m wallclock "${targets[@]}" || alone=$?
if [ "$parallel" -eq 5 ] && [ "$alone" -eq 5 ]; then exit 5; fi
for status in "$parallel" "$alone"; do
    if [ "$status" -ne 0 ] && [ "$status" -ne 5 ]; then exit "$status"; fi
done
