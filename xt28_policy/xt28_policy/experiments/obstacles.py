"""Obstacle perception [P VI-B]: procedural boulders and the scanned patch with the densest large boulders.

Both use the slopes' start/target set (:func:`xt28_policy.experiments.slopes.ring_set`).

* ``boulders``: level Perlin ground (lesson 1) with 32 semi-ellipsoids fixed in the
  terrain (8 impassable of lesson 3, 12 of lesson 2's sizes, 12 small), see
  :func:`xt28_policy.experiments.common.boulder_terrain`.
* ``rough``: our shipped ``rough_bcts_4`` patch (``load_shipped("rough")``), 70 m x 70 m.

Figures as the paper's: paths coloured by normalised cumulative reward and,
when the actor has a critic (``actor.value``), by its value estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

from xt28_policy.experiments import figures
from xt28_policy.experiments.base import Context, Metric, Outcome
from xt28_policy.experiments.common import (
    EnvSpec,
    EpisodeSpec,
    build_terrain,
    fmt_pm,
    fmt_reasons,
    run_groups,
    success_pct,
)
from xt28_policy.experiments.slopes import ring_set
from xt28_sim.scan.shipped import role_name

BOULDER_TERRAIN_SEED = 3
#: the shipped terrain of the rough-patch experiment, by its role (its name is the manifest's)
ROUGH_ROLE = "rough"


@dataclass(frozen=True)
class ObstacleConfig:
    """Attributes: n_episodes: starts (equally spaced headings); max_steps: truncation [control steps]."""

    n_episodes: int = 40
    max_steps: int = 500


FULL = ObstacleConfig()
QUICK = ObstacleConfig(n_episodes=2, max_steps=30)


def episodes(name: str, terrain_key: str, seed: int = 0, cfg: ObstacleConfig = FULL,
             dem: bytes = b"") -> tuple[EnvSpec, list[EpisodeSpec]]:
    """The env and the episodes of the obstacle experiment ``name`` ("boulders", "rough") on ``terrain_key``
    (``dem``: a ``dem:`` key's DEM, ``EnvSpec.dem``) with run seed ``seed``: the slopes' start/target set around
    the terrain's centre (the reset seeds depend on ``name``).  Raises ExperimentError, naming the terrain, when
    it cannot be built."""
    env_spec = EnvSpec(terrain_key, max_steps=cfg.max_steps, dem=dem)
    terrain = build_terrain(terrain_key)
    return env_spec, ring_set(seed, name, cfg.n_episodes, terrain.centre_xy)


def _run(ctx: Context, name: str, terrain: tuple[str, bytes], paper: dict[str, str], title: str) -> Outcome:
    cfg = QUICK if ctx.quick else FULL
    terrain_key, dem = terrain
    env_spec, eps = episodes(name, terrain_key, ctx.seed, cfg, dem)  # fails early, naming the terrain
    terrain = build_terrain(terrain_key)  # (cached)
    results = run_groups(ctx.actor_spec, [(env_spec, eps)], ctx.workers)
    fig = f"{name}_paths.png"
    figures.paths_figure(ctx.out_dir / fig, terrain, results, title)
    has_value = bool(results) and results[0].value is not None
    metrics = [
        Metric("success", "success", success_pct(results), paper["success"]),
        Metric("return", "normalised return", fmt_pm(r.normalised_return for r in results), paper["return"]),
        Metric("reasons", "episode ends", fmt_reasons(results), paper.get("reasons", "—")),
        Metric("roll", "mean roll", fmt_pm((r.roll_deg_mean for r in results), unit="°")),
    ]
    note = (f"terrain `{terrain_key}`; {cfg.n_episodes} starts as in the slopes experiment; {cfg.max_steps} steps "
            f"max; paths coloured by cumulative reward{' and by the critic' if has_value else ' (no critic)'}.")
    return Outcome(metrics, results, figures=[fig], notes=note)


def run_boulders(ctx: Context) -> Outcome:
    return _run(ctx, "boulders", (f"boulders:{BOULDER_TERRAIN_SEED}", b""),
                {"success": "90 %", "return": "0.62 ± 0.15", "reasons": "4 chassis contacts"}, "procedural boulders")


def run_rough(ctx: Context) -> Outcome:
    return _run(ctx, "rough", ctx.scanned_terrain(role_name(ROUGH_ROLE)),
                {"success": "70 %", "return": "0.48 ± 0.14", "reasons": "mostly chassis contacts"},
                "scanned rough patch")
