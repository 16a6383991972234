"""``xt28-report FILE.mcap``: the summary of a recorded run and its figure.

Summary (from whatever topics the file has): sim-time and wall-time
duration, messages per topic, waypoints reached/missed (route progress), the
normalised return (a ``normalised_return`` key in any status topic), distance
and speed, roll and pitch, wheel slip, wheel loads, mechanical energy
(positive joint power ``sum(max(effort * velocity, 0))`` integrated over time),
brake requests and the simulator's command counters.

Figure (PNG): the top-view trajectory from odometry, coloured by speed, over
the terrain's height map when ``--terrain`` names a shipped terrain or a DEM
file, with the targets (and ``--route`` waypoints); beside it time series of
roll and pitch, wheel slip and wheel loads.

``xt28-report run.mcap [--terrain forest_route] [--route route.yaml] [-o run.png] [--json run.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from xt28_msgs_py import conventions
from xt28_msgs_py.layout import SIM_STATUS_COUNTERS
from xt28_msgs_py.mcap_record import RecordingError
from xt28_msgs_py.run_log import Run, load_run
from xt28_sim.terrain_spec import SPEC_HELP

RETURN_KEYS = ("normalised_return", "normalized_return")


class ReportError(RecordingError):
    """The report cannot be made (unknown terrain, unreadable route)."""


def _stats(a: np.ndarray) -> dict[str, float]:
    return {"mean": float(np.mean(a)), "p95": float(np.percentile(a, 95)), "max": float(np.max(a))}


def _rpy(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """(t (n,), rpy (n, 3)) from the IMU, else from odometry."""
    s = run.imu if len(run.imu) else run.odom
    return s.time, s.array("rpy").reshape(-1, 3)


def mechanical_energy_j(t: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> float:
    """Positive mechanical work [J]: trapezoidal integral of ``sum_j max(tau_j * qd_j, 0)`` over ``t`` [s]."""
    if t.size < 2:
        return 0.0
    power = np.clip(tau * qd, 0.0, None).sum(axis=1)
    return float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))


def summarise(run: Run) -> dict[str, Any]:
    """The numbers of the report, as a JSON-ready dict (keys absent where their topic is)."""
    out: dict[str, Any] = {"file": str(run.path), "finished": run.finished, "namespace": run.namespace,
                           "messages": dict(sorted(run.counts.items()))}
    if run.read_error:
        out["read_stopped"] = run.read_error
    if run.log_ns:
        out["wall_duration_s"] = (max(run.log_ns) - min(run.log_ns)) * 1e-9
    stamps = run.clock_s or run.odom.t
    if stamps:
        out["sim_duration_s"] = max(stamps) - min(stamps)
    if run.progress:
        last = run.progress[-1][1]
        out["waypoints"] = {k: (int(last[k]) if last.get(k, "").lstrip("-").isdigit() else last.get(k))
                            for k in ("waypoints", "reached", "missed", "index") if k in last}
        out["waypoints"]["complete"] = last.get("complete", "false") == "true"
        out["waypoints"]["events"] = [f"t={t:.2f} s: {v['event']}" for t, v in run.progress if v.get("event")]
    for values in run.status.values():
        for key in RETURN_KEYS:
            if key in values:
                out["normalised_return"] = float(values[key])
    if len(run.odom) >= 2:
        xy = np.column_stack([run.odom.array("x"), run.odom.array("y")])
        out["distance_m"] = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        speed = run.odom.array("speed")
        out["speed_mps"] = {"mean": float(np.mean(speed)), "max": float(np.max(speed))}
    t, rpy = _rpy(run)
    if t.size:
        out["roll_deg"] = _stats(np.degrees(np.abs(rpy[:, 0])))
        out["pitch_deg"] = _stats(np.degrees(np.abs(rpy[:, 1])))
    if len(run.wheels):
        slip = np.abs(run.wheels.array("slip"))
        load = run.wheels.array("load")
        out["slip"] = _stats(slip) | {"per_wheel_mean": dict(zip(run.wheels.names, np.mean(slip, axis=0).tolist(),
                                                                  strict=False))}
        out["wheel_load"] = {"min": float(np.min(load)), "max": float(np.max(load)),
                             "per_wheel_mean": dict(zip(run.wheels.names, np.mean(load, axis=0).tolist(),
                                                        strict=False))}
    if len(run.joints) >= 2:
        t = run.joints.time
        e = mechanical_energy_j(t, run.joints.array("qd"), run.joints.array("tau"))
        span = float(t[-1] - t[0])
        out["energy"] = {"work_kj": e / 1e3, "mean_power_kw": e / 1e3 / span if span > 0 else 0.0}
        if out.get("distance_m", 0.0) > 0.5:
            out["energy"]["kj_per_m"] = e / 1e3 / out["distance_m"]
    if len(run.commands):
        out["commands"] = {"count": len(run.commands), "brake_requests": int(run.commands.array("brake").sum())}
    sim = run.status.get(conventions.resolved(conventions.TOPIC_SIM_STATUS, run.namespace))
    counters = {k: sim[k] for k in SIM_STATUS_COUNTERS if k in (sim or {})}
    if counters:
        out["simulator"] = counters
    return out


def format_summary(s: dict[str, Any]) -> str:
    """The summary as text, one fact per line."""
    lines = [f"{s['file']}{'' if s['finished'] else '  (unfinished: complete chunks only)'}"]
    if "sim_duration_s" in s:
        lines.append(f"  duration          {s['sim_duration_s']:.2f} s sim time, "
                     f"{s.get('wall_duration_s', 0):.2f} s wall")
    if "waypoints" in s:
        w = s["waypoints"]
        lines.append(f"  waypoints         {w.get('reached', 0)} reached, {w.get('missed', 0)} missed of "
                     f"{w.get('waypoints', '?')}{' (route complete)' if w['complete'] else ''}")
    if "normalised_return" in s:
        lines.append(f"  normalised return {s['normalised_return']:.3f}")
    if "distance_m" in s:
        sp = s["speed_mps"]
        lines.append(f"  distance          {s['distance_m']:.2f} m; speed mean {sp['mean']:.2f} m/s, "
                     f"max {sp['max']:.2f} m/s")
    for key, label in (("roll_deg", "|roll|"), ("pitch_deg", "|pitch|")):
        if key in s:
            r = s[key]
            lines.append(f"  {label:<17} mean {r['mean']:.2f} deg, p95 {r['p95']:.2f} deg, max {r['max']:.2f} deg")
    if "slip" in s:
        sl = s["slip"]
        lines.append(f"  |slip|            mean {sl['mean']:.3f}, p95 {sl['p95']:.3f}, max {sl['max']:.3f}")
    if "wheel_load" in s:
        wl = s["wheel_load"]
        lines.append(f"  wheel load        {wl['min']:.3f} .. {wl['max']:.3f} of the weight")
    if "energy" in s:
        en = s["energy"]
        per_m = f", {en['kj_per_m']:.2f} kJ/m" if "kj_per_m" in en else ""
        lines.append(f"  energy            {en['work_kj']:.1f} kJ, mean {en['mean_power_kw']:.2f} kW{per_m}")
    if "commands" in s:
        c = s["commands"]
        lines.append(f"  commands          {c['count']} ({c['brake_requests']} brake requests)")
    if "simulator" in s:
        lines.append("  simulator         " + ", ".join(f"{k} {v}" for k, v in s["simulator"].items()))
    lines.append("  messages          " + ", ".join(f"{t} {n}" for t, n in s["messages"].items()))
    return "\n".join(lines)


def plot_run(run: Run, out: str | Path, terrain: Any = None, route: Any = None) -> Path:
    """Write the figure (see the module docstring) to ``out`` (PNG); the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig = plt.figure(figsize=(14, 8), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1.2, 1))
    ax = fig.add_subplot(grid[:, 0])
    if terrain is not None:
        im = ax.imshow(terrain.heights, origin="lower", extent=terrain.extent, cmap="gist_earth", alpha=0.8)
        fig.colorbar(im, ax=ax, shrink=0.6, label="terrain height [m]")
    if len(run.odom) >= 2:
        xy = np.column_stack([run.odom.array("x"), run.odom.array("y")])
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        lc = LineCollection(segments, cmap="plasma", linewidths=2.5)
        lc.set_array(run.odom.array("speed")[1:])
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, shrink=0.6, label="speed [m/s]")
        ax.plot(*xy[0], "o", color="lime", mec="k", label="start")
        ax.plot(*xy[-1], "s", color="red", mec="k", label="end")
        if terrain is None:  # a square window around the path
            centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
            half = 0.5 * float(np.max(xy.max(axis=0) - xy.min(axis=0))) + 2.0
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
    points = []
    if route is not None:
        points += [(w.x, w.y, w.heading_rad) for w in route.waypoints]
    elif len(run.targets):
        points += list(dict.fromkeys(zip(run.targets.array("x"), run.targets.array("y"), run.targets.array("yaw"),
                                         strict=True)))
    if points:
        p = np.asarray(points)
        ax.quiver(p[:, 0], p[:, 1], np.cos(p[:, 2]), np.sin(p[:, 2]), color="white", edgecolor="k", linewidth=0.5,
                  scale=25, width=0.006, label="waypoints" if route is not None else "targets")
        for i, (x, y, _) in enumerate(points):
            ax.annotate(str(i + 1), (x, y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal")
    ax.set(xlabel="x [m] (map)", ylabel="y [m] (map)", title=f"{run.path.name}: trajectory")
    ax.legend(loc="upper left", fontsize=8)

    t0 = min(run.clock_s or run.odom.t or [0.0])
    t, rpy = _rpy(run)
    ax1 = fig.add_subplot(grid[0, 1])
    if t.size:
        ax1.plot(t - t0, np.degrees(rpy[:, 0]), label="roll")
        ax1.plot(t - t0, np.degrees(rpy[:, 1]), label="pitch", alpha=0.7)
        ax1.legend(fontsize=8)
    ax1.set(ylabel="[deg]", title="roll and pitch")
    ax2 = fig.add_subplot(grid[1, 1], sharex=ax1)
    ax3 = fig.add_subplot(grid[2, 1], sharex=ax1)
    if len(run.wheels):
        tw = run.wheels.time - t0
        for i, n in enumerate(run.wheels.names):
            ax2.plot(tw, run.wheels.array("slip")[:, i], label=n, lw=1)
            ax3.plot(tw, run.wheels.array("load")[:, i], label=n, lw=1)
        ax2.legend(fontsize=7, ncol=3)
    ax2.set(ylabel="slip [-]", title="longitudinal wheel slip")
    ax3.set(ylabel="load / weight [-]", xlabel="sim time [s]", title="wheel normal loads")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """``xt28-report FILE.mcap [--terrain NAME|DEM] [--route FILE] [-o FIG.png] [--json OUT.json]``."""
    parser = argparse.ArgumentParser(prog="xt28-report", description=__doc__.split("\n\n")[0])
    parser.add_argument("mcap", type=Path, help="a recorded run (.mcap; an unfinished one reads up to its last chunk)")
    parser.add_argument("--terrain", default="",
                        help=f"terrain drawn under the trajectory: {SPEC_HELP}")
    parser.add_argument("--route", type=Path, default=None, help="route file whose waypoints are drawn")
    parser.add_argument("--namespace", default=None, help="the vehicle's namespace (default: found from odom)")
    parser.add_argument("-o", "--output", type=Path, default=None, help="figure path (default: FILE with .png)")
    parser.add_argument("--json", type=Path, default=None, help="also write the summary as JSON here")
    args = parser.parse_args(argv)
    try:
        if not args.mcap.is_file():
            raise ReportError(f"no such recording: {args.mcap}")
        # the terrain and the route first: a bad one is refused before a long recording is read
        from xt28_sim.terrain_spec import load_terrain_spec  # (the one parser: names, DEMs, scans)

        terrain = load_terrain_spec(args.terrain) if args.terrain else None
        route = None
        if args.route is not None:
            from xt28_waypoints.route import load_route

            route = load_route(args.route)
    except (RecordingError, OSError, ValueError) as e:  # (terrain and route errors are ValueErrors)
        print(f"xt28-report: {e}", file=sys.stderr)
        return 2
    return report_run(args.mcap, terrain, route, namespace=args.namespace, output=args.output, json_path=args.json)


def report_run(mcap: Path, terrain=None, route=None, *, namespace: str | None = None, output: Path | None = None,
               json_path: Path | None = None) -> int:
    """Print the summary of the recording ``mcap`` and write its figure (``terrain`` and ``route``, drawn under
    it, already loaded: a Terrain and a Route, or None); the exit status of ``xt28-report``."""
    try:
        run = load_run(mcap, namespace)
    except (RecordingError, OSError, ValueError) as e:
        print(f"xt28-report: {e}", file=sys.stderr)
        return 2
    summary = summarise(run)
    print(format_summary(summary))
    fig = plot_run(run, output or Path(mcap).with_suffix(".png"), terrain, route)
    print(f"  figure            {fig}")
    if json_path is not None:
        json_path.write_text(json.dumps(summary, indent=2))
        print(f"  summary           {json_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
