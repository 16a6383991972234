"""Pictures: the vehicle on its terrain (PyBullet's TinyRenderer, headless) with its local height map.

    xt28-render [--lesson 3] [--seed 0] [--steps 24] [--out docs/xt28_render.png]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pybullet as p

from xt28_sim import sensors


def render_vehicle(env, width: int = 800, height: int = 600, distance_m: float = 16.0) -> np.ndarray:
    """(height, width, 3) uint8 image of ``env``'s vehicle seen from behind and above."""
    snap = env.snapshot
    pos, yaw = snap.ref_xyz, snap.yaw
    target = [pos[0] - 2.5 * math.cos(yaw), pos[1] - 2.5 * math.sin(yaw), pos[2]]
    view = p.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=target, distance=distance_m, yaw=math.degrees(yaw) - 130.0, pitch=-28.0, roll=0.0,
        upAxisIndex=2, physicsClientId=env.cid,
    )
    proj = p.computeProjectionMatrixFOV(fov=55.0, aspect=width / height, nearVal=0.5, farVal=200.0)
    _, _, rgba, _, _ = p.getCameraImage(
        width, height, view, proj, renderer=p.ER_TINY_RENDERER, lightDirection=[0.4, -0.3, 1.0],
        shadow=1, physicsClientId=env.cid,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]


def figure(env, path: str | Path, title: str = "") -> Path:
    """Write a PNG: camera view on the left, the local height map (as the policy sees it) on the right."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image = render_vehicle(env)
    hm = env.snapshot.heightmap_m
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [1.6, 1]})
    ax0.imshow(image)
    ax0.set_axis_off()
    ax0.set_title(title or "Xt28 on its terrain (PyBullet TinyRenderer)")
    # rows = x forward (front row first), columns = y left (left first): show x up, y to the left
    half_x = sensors.HEIGHTMAP_SHAPE[0] * sensors.HEIGHTMAP_CELL_M / 2
    half_y = sensors.HEIGHTMAP_SHAPE[1] * sensors.HEIGHTMAP_CELL_M / 2
    im = ax1.imshow(hm, cmap="terrain", extent=[half_y, -half_y, -half_x, half_x], vmin=-2.5, vmax=2.5)
    ax1.plot([0], [0], "r^", ms=10, label="reference frame")
    ax1.set_xlabel("y, left [m]")
    ax1.set_ylabel("x, forward [m]")
    ax1.set_title("local height map 30 x 20 (0.5 m), relative to the ground under the vehicle")
    ax1.title.set_fontsize(9)
    ax1.legend(loc="lower right", fontsize=8)
    fig.colorbar(im, ax=ax1, label="height [m]")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    from xt28_sim.env import Xt28Env
    from xt28_sim.errors import Xt28SimError

    parser = argparse.ArgumentParser(description="Render the Xt28 on a lesson terrain with its local height map.")
    parser.add_argument("--lesson", type=int, default=3, help="curriculum lesson 1-4 (default 3: hills and boulders)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--steps", type=int, default=24, help="control steps driven before the picture")
    parser.add_argument("--out", default="docs/xt28_render.png", help="output PNG")
    args = parser.parse_args(argv)
    try:
        env = Xt28Env(lesson=args.lesson, render_mode="rgb_array", terrain_seed=args.seed)
    except Xt28SimError as exc:
        print(f"xt28-render: {exc}", file=sys.stderr)
        return 2
    env.reset(seed=args.seed)
    action = np.zeros(14, dtype=np.float32)
    action[8:] = 0.25  # gentle equal torque forward
    for _ in range(args.steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    out = figure(env, args.out, f"lesson {args.lesson}, seed {args.seed}, after {args.steps} steps")
    env.close()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
