"""Wait until this machine's CPUs are idle (scripts/test.sh, before the wallclock tests: they measure rates and
deadlines of wall-clock time, and what the first phase leaves running as it winds down, or anything else on the
machine, takes their time).  Idle: at least IDLE_SHARE of every core's time idle over a WINDOW_S window, time
spent by processes that give way to the tests counted as idle (``xt28_policy.priority.others``: a training at nice
19 in this session, or one whose session's autogroup is niced; not one niced in another session whose autogroup
is not, since its niceness counts only within its session); at most LIMIT_S of waiting, then it goes on,
saying so.

    python tests/wait_until_quiet.py
"""

from __future__ import annotations

import time

from xt28_policy import priority

IDLE_SHARE = 0.9
WINDOW_S = 1.0
LIMIT_S = 30.0


def _idle_and_total() -> tuple[int, int]:
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    # nice + idle + iowait, of all but guest time (counted in user)
    return fields[1] + fields[3] + fields[4], sum(fields[:8])


def _ticks(pids) -> dict[int, tuple[int, int]]:
    found = {pid: priority.cpu_ticks(pid) for pid in pids}
    return {pid: t for pid, t in found.items() if t is not None}


def idle_share(window_s: float = WINDOW_S) -> float:
    """The share of all cores' time idle, or spent by processes that give way to this one, over ``window_s``."""
    others = priority.others()
    idle0, total0 = _idle_and_total()
    ticks0 = _ticks(others)
    time.sleep(window_s)
    idle1, total1 = _idle_and_total()
    ticks1 = _ticks(others)
    idle = idle1 - idle0
    for pid in ticks1.keys() & ticks0.keys():
        user, system = (b - a for a, b in zip(ticks0[pid], ticks1[pid], strict=True))
        niced, gives_way = others[pid]
        # /proc/stat has counted a niced process's user time as idle ("nice"), the rest of all time as busy
        if gives_way:
            idle += system + (0 if niced else user)
        elif niced:
            idle -= user
    # (a process's times are its exact run time, /proc/stat's are sampled per tick: the sum may overshoot a little)
    return min(max(idle / max(total1 - total0, 1), 0.0), 1.0)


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
