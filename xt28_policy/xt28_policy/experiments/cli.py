"""``xt28-experiments``: run the paper's experiments, all of them, or write the report.

    xt28-experiments run NAME [--actor classical|classical:FILE.json|PATH] [--quick] [--workers N] [--seed S]
                              [--out DIR]
    xt28-experiments all [--actor classical|classical:FILE.json|PATH] [--quick] [--workers N] [--seed S] [--out DIR]
    (run and all take --ray [ADDRESS]: the episodes as Ray tasks, embedded or on a cluster, and
    --terrain NAME|DEM|SCAN: a terrain of one's own for rough, route and domain)
    xt28-experiments report [--results DIR] [--out docs/RESULTS.md]
    xt28-experiments list

NAME: bump, slopes, boulders, rough, route, domain.  ``all`` without --actor runs the
classical baseline and, when one is exported in xt28_policy/data/policy, the trained policy.
Exit status: 0 done, 2 bad input (unknown experiment, bad actor file, missing terrain).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from xt28_policy.actor import pack_actor, resolve_spec
from xt28_policy.errors import Xt28PolicyError
from xt28_policy.experiments import report
from xt28_policy.experiments.common import user_terrain
from xt28_policy.experiments.runner import (
    DEFAULT_OUT,
    EXPERIMENTS,
    SCANNED_EXPERIMENTS,
    describe_actor,
    display_path,
    find_policy,
    run_experiment,
)
from xt28_sim.errors import Xt28SimError
from xt28_sim.terrain_spec import SPEC_HELP

PROG = "xt28-experiments"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    for cmd in ("run", "all"):
        s = sub.add_parser(cmd, help="run one experiment" if cmd == "run" else "run every experiment")
        if cmd == "run":
            s.add_argument("name", help=f"one of {', '.join(EXPERIMENTS)}")
        s.add_argument("--actor", default=None,
                       help='"classical", "classical:FILE.json" (the controller configured by a JSON object of '
                            'ClassicalConfig fields) or the path of an exported actor (.pt/.json); default: classical'
                            + (" (+ the exported policy when present)" if cmd == "all" else ""))
        s.add_argument("--quick", action="store_true", help="few episodes and cases, short episodes")
        s.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                       help="processes (default: cores); with --ray and no address: Ray's CPUs")
        s.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                       help="run the episodes as Ray tasks: without ADDRESS Ray starts embedded on this machine; "
                            "'auto', 'ray://HOST:10001' or 'HOST:6379' joins a running cluster (same numbers)")
        s.add_argument("--seed", type=int, default=0, help="run seed (starts, targets, reset seeds)")
        s.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results folder (default docs/results)")
        s.add_argument("--terrain", default=None, metavar="NAME|DEM|SCAN",
                       help=f"terrain replacing rough/route/domain's own: {SPEC_HELP}")
    r = sub.add_parser("report", help="write docs/RESULTS.md from the results")
    r.add_argument("--results", type=Path, default=DEFAULT_OUT)
    r.add_argument("--out", type=Path, default=report.DEFAULT_REPORT)
    sub.add_parser("list", help="list the experiments")
    return p


def _print_summary(s: dict) -> None:
    print(f"== {s['experiment']}: {s['title']} — {s['actor']['name']} ({s['n_episodes']} episodes, "
          f"{s['wall_s']:.0f} s)")
    for m in s["metrics"]:
        print(f"   {m['label']}: {m['value']}   [paper: {m['paper']}]")
    print(f"   figures: {', '.join(s['figures'])}; command: {s['command']}", flush=True)


def _actors(arg: str | None, cmd: str) -> list[str]:
    if arg is not None:
        return [arg]
    policy = find_policy() if cmd == "all" else None
    return ["classical", *([str(policy)] if policy else [])]


def suite_command(a: argparse.Namespace, actor: str) -> str:
    """The command line of an ``all`` run as its suite file records it: every option that changes its numbers."""
    return " ".join([PROG, "all", *(["--actor", actor] if a.actor else []), *(["--quick"] if a.quick else []),
                     "--workers", str(a.workers), "--seed", str(a.seed),
                     *(["--terrain", a.terrain] if a.terrain is not None else []),
                     *(["--ray", *([a.ray] if a.ray else [])] if a.ray is not None else [])])


def _run(a: argparse.Namespace) -> int:
    names = [a.name] if a.cmd == "run" else list(EXPERIMENTS)
    if a.cmd == "run" and a.name not in EXPERIMENTS:
        print(f"{PROG}: error: unknown experiment '{a.name}'; expected one of {', '.join(EXPERIMENTS)}",
              file=sys.stderr)
        return 2
    if a.workers < 1:
        print(f"{PROG}: error: --workers must be >= 1, got {a.workers}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    per_actor = {}
    kept = [name for name in names if name not in SCANNED_EXPERIMENTS]
    if a.terrain is not None and a.cmd == "run" and kept:
        print(f"{PROG}: error: --terrain {a.terrain}: --terrain replaces the terrain of "
              f"{', '.join(SCANNED_EXPERIMENTS)} only; '{a.name}' drives on its own (leave --terrain out)",
              file=sys.stderr)
        return 2
    if a.terrain is not None and kept:
        print(f"{PROG}: --terrain {a.terrain} for {', '.join(n for n in names if n in SCANNED_EXPERIMENTS)}; "
              f"{', '.join(kept)} drive on their own terrains", flush=True)
    # the terrain of one's own read once, here (a bad one fails before any experiment runs): every experiment and
    # actor of this run drives on the same, and the episodes carry it to wherever they run
    own_terrain = user_terrain(a.terrain) if a.terrain is not None else None
    for spec in _actors(a.actor, a.cmd):
        t_actor = time.perf_counter()
        info = describe_actor(spec)  # a bad actor fails here, named as given
        info["spec"] = display_path(spec)
        # its files read once, here: a training run exporting a newer policy meanwhile (or an edit of a controller
        # configuration) cannot change the actor half-way, and the episodes carry them to wherever they run
        packed = pack_actor(resolve_spec(spec))
        for name in names:
            terrain = own_terrain if name in SCANNED_EXPERIMENTS else None
            _print_summary(run_experiment(name, packed, a.quick, a.workers, a.seed, a.out, terrain, info, spec,
                                          ray=a.ray))
        per_actor[info["spec"]] = round(time.perf_counter() - t_actor, 1)
        print(f"{PROG}: {info['spec']}: {len(names)} experiment(s) in {per_actor[info['spec']] / 60:.1f} min",
              flush=True)
    wall = time.perf_counter() - t0
    if a.cmd == "all":
        cmd = suite_command(a, info["spec"])
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / report.SUITE_FILE).write_text(json.dumps({
            "command": cmd, "wall_s": round(wall, 1), "wall_s_per_actor": per_actor, "cpus": os.cpu_count(),
            "workers": a.workers,
            "note": f"load average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end "
                    f"(1-min; above {os.cpu_count()} the machine was shared)",
        }, indent=1) + "\n")
    print(f"{PROG}: {len(names)} experiment(s) done in {wall:.0f} s wall time ({wall / 60:.1f} min) "
          f"on {os.cpu_count()} cores, {a.workers} workers")
    return 0


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        if a.cmd == "list":
            for name, e in EXPERIMENTS.items():
                print(f"{name:10s} {e.title} (paper Sec. {e.section})")
            return 0
        if a.cmd == "report":
            out = report.generate(a.results, a.out)
            print(f"wrote {out}")
            return 0
        return _run(a)
    except (Xt28PolicyError, Xt28SimError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
