"""Figures of the experiments, drawn with matplotlib (Agg): top views with poses and coloured paths, bars, curves."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from xt28_policy.experiments.common import EpisodeResult  # noqa: E402
from xt28_sim.episode import Pose2D  # noqa: E402

DPI = 80


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (PNG) and close it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def terrain_background(ax, terrain, window: tuple[float, float, float, float] | None = None, step: int = 4) -> None:
    """The terrain's heights (every ``step``-th cell) as a grey shaded image, cropped to ``window`` (x0, x1, y0, y1)."""
    h = terrain.heights[::step, ::step]
    x0, x1, y0, y1 = terrain.extent
    ax.imshow(h, origin="lower", extent=(x0, x1, y0, y1), cmap="gist_earth", alpha=0.55, interpolation="bilinear")
    if window is not None:
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def pose_arrow(ax, pose: Pose2D, color: str, length: float = 2.0, width: float = 0.25) -> None:
    ax.arrow(pose.x, pose.y, length * math.cos(pose.heading), length * math.sin(pose.heading), width=width,
             color=color, length_includes_head=True, zorder=4)


def coloured_path(ax, xy: np.ndarray, c: np.ndarray, cmap: str, vmin: float, vmax: float, lw: float = 2.0):
    """A path whose segments are coloured by ``c`` (one value per point; segment i takes c[i + 1])."""
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(seg, cmap=cmap, norm=plt.Normalize(vmin, vmax), linewidths=lw, zorder=3)
    lc.set_array(np.asarray(c[1:], dtype=float))
    ax.add_collection(lc)
    return lc


def window_of(results: list[EpisodeResult], margin: float = 3.0) -> tuple[float, float, float, float]:
    pts = np.concatenate([r.xy for r in results] + [np.array([[r.target.x, r.target.y]]) for r in results])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def poses_figure(path: Path, panels: list[tuple[str, object, list[EpisodeResult]]]) -> Path:
    """Top views (one per panel: title, terrain, episodes): start (black) and target arrows, paths by outcome."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 5.6), squeeze=False)
    for ax, (title, terrain, results) in zip(axes[0], panels, strict=True):
        terrain_background(ax, terrain, window_of(results))
        for r in results:
            ax.plot(r.xy[:, 0], r.xy[:, 1], color="tab:blue" if r.success else "tab:red", lw=1.0, zorder=3)
            pose_arrow(ax, r.start, "black", 1.5, 0.15)
            pose_arrow(ax, r.target, "tab:green" if r.success else "tab:red", 1.5, 0.15)
        ax.set_title(title, fontsize=10)
    axes[0][0].plot([], [], color="tab:blue", label="reached")
    axes[0][0].plot([], [], color="tab:red", label="missed")
    axes[0][0].legend(loc="upper right", fontsize=8)
    return save(fig, path)


def paths_figure(path: Path, terrain, results: list[EpisodeResult], title: str) -> Path:
    """The paper's obstacle figures: paths coloured by normalised cumulative reward, and by value when known."""
    with_value = all(r.value is not None for r in results) and bool(results)
    n = 2 if with_value else 1
    fig, axes = plt.subplots(1, n, figsize=(6.4 * n, 5.8), squeeze=False)
    window = window_of(results)
    ax = axes[0][0]
    terrain_background(ax, terrain, window)
    for r in results:
        lc = coloured_path(ax, r.xy, np.clip(r.cum_norm, 0.0, 1.0), "viridis", 0.0, 1.0)
        pose_arrow(ax, r.target, "black", 1.2, 0.12)
    fig.colorbar(lc, ax=ax, label="normalised cumulative reward", shrink=0.8)
    ax.set_title(f"{title}: cumulative reward", fontsize=10)
    if with_value:
        ax = axes[0][1]
        terrain_background(ax, terrain, window)
        vmax = max(float(np.max(r.value)) for r in results)
        vmin = min(float(np.min(r.value)) for r in results)
        for r in results:
            lc = coloured_path(ax, r.xy, r.value, "magma", vmin, vmax)
            pose_arrow(ax, r.target, "black", 1.2, 0.12)
        fig.colorbar(lc, ax=ax, label="critic's value estimate", shrink=0.8)
        ax.set_title(f"{title}: value function", fontsize=10)
    return save(fig, path)


def reasons_bars(ax, labels: list[str], counts: list[dict[str, int]], order: tuple[str, ...]) -> None:
    """Stacked bars of episode-end reasons, one bar per label."""
    bottom = np.zeros(len(labels))
    cmap = plt.get_cmap("tab10")
    for k, reason in enumerate(order):
        vals = np.array([c.get(reason, 0) for c in counts], dtype=float)
        if vals.any():
            ax.bar(np.arange(len(labels)), vals, bottom=bottom, color=cmap(k), label=reason)
            bottom += vals
    ax.set_xticks(np.arange(len(labels)), labels, rotation=60, fontsize=7)
    ax.set_ylabel("episodes")
    ax.legend(fontsize=7)
