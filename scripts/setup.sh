#!/usr/bin/env bash
# Set up everything the XT28 stack needs, idempotently: the Debian library that
# open3d needs, a virtual environment in .venv with the pinned requirements and
# the four xt28_* packages installed in editable mode.  Re-running is cheap: a
# stamp keyed on the requirement files skips pip when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="${XT28_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"

say() { echo "[setup] $*" >&2; }

# 1. open3d imports only with libusb-1.0-0 (Debian).
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  say "installing the Debian package libusb-1.0-0 (needed by open3d)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq >/dev/null && $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi

# 2. The virtual environment.
if [ ! -x "$VENV/bin/python" ]; then
  say "creating the virtual environment $VENV"
  "$PY" -m venv "$VENV"
fi
touch "$VENV/COLCON_IGNORE"  # keep colcon out of the venv

stamp_src=$(cat requirements.txt constraints.txt xt28_*/setup.py scripts/setup.sh | sha256sum | cut -c1-16)
STAMP="$VENV/.xt28-setup-$stamp_src"
if [ ! -f "$STAMP" ]; then
  say "installing pinned requirements (first run takes a few minutes)"
  # torch's CPU build, from its own index as the Dockerfile takes it (PyPI's default Linux build brings several GB of
  # CUDA libraries), or from a local wheel folder: pip prefers 2.13.0+cpu where it finds it, else takes PyPI's; one
  # retry, so that a machine without that index (offline, local mirrors) waits seconds, not minutes, and one line
  # instead of pip's warning for each package it looked up there
  pip_err=$(mktemp)
  "$VENV/bin/python" -m pip install -q --retries 1 --extra-index-url https://download.pytorch.org/whl/cpu \
      torch==2.13.0 -c constraints.txt 2> "$pip_err" || { cat "$pip_err" >&2; rm -f "$pip_err"; exit 1; }
  if grep -q '^WARNING: Retrying' "$pip_err"; then
    say "PyTorch's CPU index (download.pytorch.org) not reachable: torch $("$VENV/bin/python" -m pip show torch \
      | sed -n 's/^Version: //p') taken from the other indexes and wheel folders pip knows"
  fi
  grep -v '^WARNING: Retrying' "$pip_err" >&2 || true
  rm -f "$pip_err"
  "$VENV/bin/python" -m pip install -q -r requirements.txt -c constraints.txt
  say "installing the xt28 packages (editable)"
  for pkg in xt28_msgs_py xt28_sim xt28_policy xt28_waypoints; do
    "$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation -e "$pkg"
  done
  rm -f "$VENV"/.xt28-setup-*
  touch "$STAMP"
fi
# Plain path entries for the four packages: run from the repository root, the
# same-named ROS package folders would otherwise be imported as empty namespace
# packages ahead of pip's editable finder.
SITE=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
for pkg in xt28_msgs_py xt28_sim xt28_policy xt28_waypoints; do echo "$ROOT/$pkg"; done > "$SITE/xt28_paths.pth"
# 3. The vehicle's sub-step loop in compiled code (a PyBullet plugin, xt28_sim/native.py), built now rather than
# by the first simulation (cached under the hash of its source; without a C compiler the Python loop runs).
if built=$("$VENV/bin/python" -m xt28_sim.native 2>&1); then
  say "compiled sub-step loop: $(tail -n 1 <<<"$built")"
else
  say "no compiled sub-step loop: the simulator runs its Python loop, about a sixth slower; why:"
  tail -n 5 <<<"$built" >&2
fi
say "ready: $VENV"
