"""The demo drive: the Xt28 on the shipped forest-route terrain, driven to a target pose.

    xt28-demo [--actor classical|classical:FILE.json|PATH] [--seed 0] [--out out/demo]

Runs on the terrain shipped with the package (a 0.1 m DEM reconstructed from
an airborne laser scan, bcts_4), so it needs nothing outside the project.  It
prints a line every two simulated seconds and a summary, and writes a figure:
the top view of the trajectory over the terrain, coloured by speed, and a
rendering of the vehicle at the end.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from xt28_msgs_py.layout import TARGET_DISTANCE_DEFAULT_M, Pose2D
from xt28_sim import constants
from xt28_sim.errors import Xt28SimError


def _figure(env, trace: np.ndarray, speeds: np.ndarray, start: Pose2D, target: Pose2D, path: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from xt28_sim.render import render_vehicle

    t = env.terrain
    x0, x1, y0, y1 = t.extent
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(14, 6))
    im = ax0.imshow(t.heights, origin="lower", extent=[x0, x1, y0, y1], cmap="terrain")
    fig.colorbar(im, ax=ax0, label="height [m]")
    sc = ax0.scatter(trace[:, 0], trace[:, 1], c=speeds, cmap="plasma", s=4, vmin=0, vmax=1.0)
    fig.colorbar(sc, ax=ax0, label="speed [m/s]")
    for pose, colour, label in ((start, "white", "start"), (target, "red", "target")):
        ax0.arrow(pose.x, pose.y, 3 * math.cos(pose.heading), 3 * math.sin(pose.heading), width=0.4, color=colour,
                  label=label)
    pad = 12.0
    ax0.set_xlim(min(trace[:, 0].min(), target.x) - pad, max(trace[:, 0].max(), target.x) + pad)
    ax0.set_ylim(min(trace[:, 1].min(), target.y) - pad, max(trace[:, 1].max(), target.y) + pad)
    ax0.set_xlabel("x [m]")
    ax0.set_ylabel("y [m]")
    ax0.set_title(title, fontsize=9)
    ax0.legend(loc="upper left", fontsize=8)
    ax1.imshow(render_vehicle(env))
    ax1.set_axis_off()
    ax1.set_title("the vehicle at the end (PyBullet TinyRenderer)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run(actor_spec: str, seed: int, out: Path) -> dict:
    from xt28_policy.actor import load_actor
    from xt28_sim.env import Xt28Env
    from xt28_sim.scan.shipped import load_shipped

    actor = load_actor(actor_spec)
    terrain = load_shipped("route")
    start = Pose2D(-15.0, 0.0, 0.0)
    r0 = TARGET_DISTANCE_DEFAULT_M
    target = Pose2D(start.x + r0 * math.cos(0.3), start.y + r0 * math.sin(0.3), 0.6)
    env = Xt28Env(lesson=4, terrain=terrain, start=start, target=target, render_mode="rgb_array")
    print(f"xt28-demo: terrain '{terrain.name}' ({terrain.source.splitlines()[0] if terrain.source else ''})")
    print(f"xt28-demo: actor: {actor.name}")
    print(f"xt28-demo: start ({start.x:.1f}, {start.y:.1f}) m, heading {math.degrees(start.heading):.0f} deg -> "
          f"target ({target.x:.1f}, {target.y:.1f}) m, heading {math.degrees(target.heading):.0f} deg")
    wall = time.perf_counter()
    obs, info = env.reset(seed=seed)
    trace, speeds, rolls, slips, work = [], [], [], [], 0.0
    every = int(2 * constants.RATES.control_hz)
    while True:
        obs, _, terminated, truncated, info = env.step(actor(obs))
        snap = env.snapshot
        trace.append(snap.ref_xyz[:2].copy())
        speeds.append(snap.speed)
        rolls.append(abs(snap.roll))
        slips.append(np.abs(snap.slip).mean())
        work += info["work_j"]
        if env.steps % every == 0:
            print(f"  t={env.steps / constants.RATES.control_hz:5.1f} s  distance {info['distance_m']:5.1f} m  "
                  f"speed {snap.speed:4.2f} m/s  roll {math.degrees(snap.roll):5.1f} deg")
        if terminated or truncated:
            break
    wall = time.perf_counter() - wall
    summary = {
        "reason": info["reason"],
        "steps": info["episode_steps"],
        "sim_time_s": info["episode_steps"] / constants.RATES.control_hz,
        "wall_time_s": wall,
        "final_distance_m": info["distance_m"],
        "final_heading_error_deg": math.degrees(info["heading_error_rad"]),
        "normalised_return": info["normalised_return"],
        "top_speed_mps": float(np.max(speeds)),
        "mean_abs_roll_deg": math.degrees(float(np.mean(rolls))),
        "mean_abs_slip": float(np.mean(slips)),
        "energy_kj": work / 1e3,
    }
    out.mkdir(parents=True, exist_ok=True)
    figure = out / "demo.png"
    _figure(env, np.array(trace), np.array(speeds), start, target, figure,
            f"{terrain.name}: {summary['reason']}, normalised return {summary['normalised_return']:.2f}")
    summary["figure"] = str(figure)
    env.close()
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Drive the Xt28 to a target on the shipped forest terrain.")
    parser.add_argument("--actor", default="classical",
                        help="'classical', 'classical:FILE.json' (a configured controller) or an exported actor file")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--out", default="out/demo", type=Path, help="output folder for the figure")
    args = parser.parse_args(argv)
    try:
        s = run(args.actor, args.seed, args.out)
    except (Xt28SimError, OSError, ValueError) as exc:
        print(f"xt28-demo: error: {exc}", file=sys.stderr)
        return 2
    print("xt28-demo: summary")
    print(f"  outcome            {s['reason']} after {s['steps']} steps ({s['sim_time_s']:.1f} s simulated, "
          f"{s['wall_time_s']:.1f} s wall)")
    print(f"  final error        {s['final_distance_m']:.2f} m, {s['final_heading_error_deg']:.1f} deg")
    print(f"  normalised return  {s['normalised_return']:.2f}")
    print(f"  top speed          {s['top_speed_mps']:.2f} m/s (reward limit 0.8 m/s)")
    print(f"  mean |roll|        {s['mean_abs_roll_deg']:.1f} deg;  mean |slip| {s['mean_abs_slip']:.3f}")
    print(f"  energy             {s['energy_kj']:.0f} kJ")
    print(f"  figure             {s['figure']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
