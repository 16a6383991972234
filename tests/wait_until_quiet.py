"""Wait until this machine's CPUs are idle (scripts/test.sh, before the wallclock tests: they measure rates and
deadlines of wall-clock time, and what the first phase leaves running as it winds down, or anything else on the
machine, takes their time).  Idle: at least IDLE_SHARE of every core's time idle over a WINDOW_S window, time
spent by niced processes (niceness > 0, e.g. a training at nice 19) counted as idle, since they give way to the
tests; at most LIMIT_S of waiting, then it goes on, saying so.

    python tests/wait_until_quiet.py
"""

from __future__ import annotations

import time

IDLE_SHARE = 0.9
WINDOW_S = 1.0
LIMIT_S = 30.0


def _idle_and_total() -> tuple[int, int]:
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    # nice + idle + iowait, of all but guest time (counted in user)
    return fields[1] + fields[3] + fields[4], sum(fields[:8])


def idle_share(window_s: float = WINDOW_S) -> float:
    idle0, total0 = _idle_and_total()
    time.sleep(window_s)
    idle1, total1 = _idle_and_total()
    return (idle1 - idle0) / max(total1 - total0, 1)


def main() -> None:
    start = time.monotonic()
    share = idle_share()
    while share < IDLE_SHARE:
        if time.monotonic() - start > LIMIT_S:
            print(f"[test] the CPUs are still only {share:.0%} idle (or niced) after {LIMIT_S:g} s; the wallclock "
                  "tests run anyway, and may read the load", flush=True)
            return
        share = idle_share()
    waited = time.monotonic() - start
    if waited > 1.5 * WINDOW_S:
        print(f"[test] waited {waited:.0f} s for idle CPUs before the wallclock tests", flush=True)


if __name__ == "__main__":
    main()
