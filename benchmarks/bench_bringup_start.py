"""Start-up of the bring-up with one process per node: Fast DDS discovery with the stack's profile and without.

Each run is ``xt28-bringup --processes --policy classical --max-sim-s 1`` on the default forest route
(lockstep), in a ROS domain of its own, and prints the wall seconds from its launch until the policy node
says it drives (the recorder has matched every stream by then: the bring-up starts each node once the
recorder has matched the streams before it) and until the run has ended.  Two arms, alternating:

* ``profile``: the bring-up gives its nodes ``xt28_msgs_py/data/fastdds_discovery.xml`` (announcements
  every 0.3 s), as it does by default;
* ``defaults``: a profile file that changes nothing is named instead (a profile the user names stands), so
  Fast DDS announces every 3 s.

    python benchmarks/bench_bringup_start.py [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from xt28_msgs_py.conventions import FASTDDS_PROFILE_ENVS

EMPTY_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <participant profile_name="defaults" is_default_profile="true"><rtps/></participant>
</profiles></dds>
"""


def _driving_at(policy_log: Path) -> float | None:
    """The wall time (epoch seconds) of the policy node's "driving" line."""
    for line in policy_log.read_text().splitlines():
        found = re.match(r"\[INFO\] \[(\d+\.\d+)\] .*: driving", line)
        if found:
            return float(found.group(1))
    return None


def run_once(folder: Path, domain: int, profile: str | None) -> tuple[float, float]:
    """(seconds to the policy driving, seconds to the end) of one bring-up."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "PYTHONUNBUFFERED": "1"}
    for name in FASTDDS_PROFILE_ENVS:
        env.pop(name, None)
        if profile is not None:
            env[name] = profile
    out = folder / f"run{domain}.mcap"
    t0 = time.time()
    subprocess.run([sys.executable, "-m", "xt28_policy.bringup", "--processes", "--policy", "classical",
                    "--max-sim-s", "1", "--out", str(out)], env=env, check=True, capture_output=True, timeout=300)
    end = time.time()
    driving = _driving_at(out.with_suffix(".policy.log"))
    if driving is None:
        raise SystemExit(f"the policy never said it drives: {out.with_suffix('.policy.log')}")
    return driving - t0, end - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs of each arm (alternating)")
    a = parser.parse_args()
    if a.runs < 1:
        parser.error(f"--runs must be >= 1, got {a.runs}")
    found: dict[str, list[tuple[float, float]]] = {"profile": [], "defaults": []}
    with tempfile.TemporaryDirectory(prefix="xt28_bringup_start") as tmp:
        folder = Path(tmp)
        empty = folder / "defaults.xml"
        empty.write_text(EMPTY_PROFILE)
        domain = 150 + os.getpid() % 50
        for k in range(a.runs):
            for arm, profile in (("profile", None), ("defaults", str(empty))):
                found[arm].append(run_once(folder, domain, profile))
                domain += 1
                print(f"  run {k + 1} {arm}: driving after {found[arm][-1][0]:.2f} s, ended after "
                      f"{found[arm][-1][1]:.2f} s", flush=True)
    print(f"{datetime.now():%Y-%m-%d %H:%M}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("| Fast DDS discovery | runs | to the policy driving [s], median | whole run [s], median |")
    print("|---|---|---|---|")
    for arm, rows in found.items():
        print(f"| {arm} | {len(rows)} | {statistics.median(r[0] for r in rows):.2f} | "
              f"{statistics.median(r[1] for r in rows):.2f} |")


if __name__ == "__main__":
    main()
