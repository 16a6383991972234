"""Gaussian bump [P VI]: the vehicle drives over a 1 m tall bump; longitudinal slip per wheel, roll, snapshots.

Setup (ours where the paper is silent): flat ground with one Gaussian bump
(sigma 2 m) at the origin; the vehicle starts 10 m before it on the line
y = -track/2, heading +x, so that its left wheels run over the top; the target
is 20 m ahead with the same heading.  Slip is |longitudinal slip| over the
control steps faster than 0.2 m/s (near standstill the slip's denominator is guarded and
it saturates at 100 %).  Snapshots: PyBullet TinyRenderer frames taken
when the reference frame passes the configured x positions, composed into one PNG.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xt28_msgs_py.layout import TARGET_DISTANCE_DEFAULT_M, Pose2D
from xt28_policy.experiments import figures
from xt28_policy.experiments.base import Context, Metric, Outcome
from xt28_policy.experiments.common import EnvSpec, EpisodeSpec, actor_in_process, episode_seed, make_env, rollout
from xt28_sim import constants

NAME = "bump"
TITLE = "Gaussian bump (1 m)"


@dataclass(frozen=True)
class BumpConfig:
    """Attributes:
    height_m: bump height [m]; start_x_m: start before the bump [m]; distance_m: to the target [m].
    max_steps: truncation [control steps]; frame_x_m: reference-frame x of each snapshot [m].
    frame_size: (width, height) of a snapshot [px].
    """

    height_m: float = 1.0
    start_x_m: float = -10.0
    distance_m: float = TARGET_DISTANCE_DEFAULT_M
    max_steps: int = 500
    frame_x_m: tuple[float, ...] = (-6.0, -3.5, -1.0, 1.5, 4.0, 6.5)
    frame_size: tuple[int, int] = (480, 360)


FULL = BumpConfig()
QUICK = BumpConfig(start_x_m=-5.0, max_steps=60, frame_x_m=(-4.5, -3.5), frame_size=(160, 120))
PAPER = {"slip_max": "1.5 %", "slip_mean": "0.15 %"}
WHEELS = constants.WHEEL_POSITIONS


def run(ctx: Context) -> Outcome:
    cfg = QUICK if ctx.quick else FULL
    env = make_env(EnvSpec(f"bump:{cfg.height_m:g}", max_steps=cfg.max_steps, render=True))
    y = -0.5 * constants.TRACK_WIDTH_M
    spec = EpisodeSpec("bump", 0, episode_seed(ctx.seed, "bump", 0), Pose2D(cfg.start_x_m, y, 0.0),
                       Pose2D(cfg.start_x_m + cfg.distance_m, y, 0.0))
    frames: list[tuple[float, np.ndarray]] = []
    pending = list(cfg.frame_x_m)

    def on_step(e, info) -> None:
        if pending and e.snapshot.ref_xyz[0] >= pending[0]:
            pending.pop(0)
            frames.append((float(e.snapshot.ref_xyz[0]), _frame(e, cfg.frame_size)))

    try:
        result = rollout(env, actor_in_process(ctx.actor_spec), spec, on_step)
        if len(frames) < len(cfg.frame_x_m):  # the episode ended before a snapshot position: show where it ended
            frames.append((float(env.snapshot.ref_xyz[0]), _frame(env, cfg.frame_size)))
    finally:
        env.close()
    figure_files = [_snapshots(ctx, frames, result.reason), _slip_bars(ctx, result)]
    per_wheel = [{"wheel": w, "slip_max_pct": f"{100 * result.slip_max[i]:.3f}",
                  "slip_mean_pct": f"{100 * result.slip_mean[i]:.3f}"} for i, w in enumerate(WHEELS)]
    metrics = [
        Metric("slip_max", "maximum longitudinal slip (any wheel)", f"{100 * float(result.slip_max.max()):.2f} %",
               PAPER["slip_max"]),
        Metric("slip_mean", "mean longitudinal slip per wheel (mean over wheels)",
               f"{100 * float(result.slip_mean.mean()):.2f} %", PAPER["slip_mean"]),
        Metric("slip_per_wheel", "max / mean slip per wheel [%] (" + ", ".join(WHEELS) + ")",
               " / ".join(f"{100 * m:.1f}|{100 * a:.2f}" for m, a in zip(result.slip_max, result.slip_mean,
                                                                         strict=True))),
        Metric("roll", "mean |roll| (max)", f"{result.roll_deg_mean:.2f}° ({result.roll_deg_max:.1f}°)"),
        Metric("outcome", "episode end, normalised return", f"{result.reason}, {result.normalised_return:.2f}"),
    ]
    return Outcome(metrics, [result], {"slip_per_wheel": per_wheel}, figure_files,
                   f"bump {cfg.height_m:g} m (sigma 2 m) at the origin; start ({cfg.start_x_m:g}, {y:.2f}) m heading "
                   f"+x, target {cfg.distance_m:g} m ahead; left wheels over the top; {cfg.max_steps} steps max.")


def _frame(env, size: tuple[int, int]) -> np.ndarray:
    from xt28_sim.render import render_vehicle

    return render_vehicle(env, width=size[0], height=size[1], distance_m=12.0)


def _snapshots(ctx: Context, frames: list[tuple[float, np.ndarray]], reason: str) -> str:
    n = len(frames)
    fig, axes = figures.plt.subplots(1, n, figsize=(3.2 * n, 2.8), squeeze=False)
    for ax, (x, img) in zip(axes[0], frames, strict=True):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"x = {x:.1f} m", fontsize=9)
    fig.suptitle(f"Xt28 over a 1 m Gaussian bump ({reason})", fontsize=10)
    figures.save(fig, ctx.out_dir / "bump_snapshots.png")
    return "bump_snapshots.png"


def _slip_bars(ctx: Context, r) -> str:
    fig, (ax0, ax1) = figures.plt.subplots(1, 2, figsize=(9, 3.2))
    idx = np.arange(len(WHEELS))
    ax0.bar(idx - 0.2, 100 * r.slip_max, 0.4, label="max")
    ax0.bar(idx + 0.2, 100 * r.slip_mean, 0.4, label="mean")
    ax0.set_xticks(idx, [w.replace("_", "\n") for w in WHEELS], fontsize=7)
    ax0.set_ylabel("|longitudinal slip| [%]")
    ax0.legend(fontsize=8)
    ax1.plot(r.xy[:, 0], r.cum_norm, label="normalised cumulative reward")
    ax1.set_xlabel("x [m]")
    ax1.legend(fontsize=8)
    figures.save(fig, ctx.out_dir / "bump_slip.png")
    return "bump_slip.png"
