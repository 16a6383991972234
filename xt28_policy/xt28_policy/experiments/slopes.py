"""Even slopes 18 and 27 deg [P VI-A]: 40 equally spaced start headings near the centre.

The start/target set (shared with the obstacle experiments, "the same 40
start/target set"): start ``k`` at x0, y0 uniform in [-1, 1] m about the
terrain centre with heading ``2 pi k / 40``; its target 20 m away drawn with the
env's own quadratic arc sampler (phi_max = pi/9, the lessons 2-3 arc; heading
within +-phi_max/2 of the direction to it), all from the run seed.  The planes
rise towards +x, so heading 0 drives straight uphill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from xt28_policy.experiments import figures
from xt28_policy.experiments.base import Context, Metric, Outcome
from xt28_policy.experiments.common import (
    EnvSpec,
    EpisodeSpec,
    build_terrain,
    case_rng,
    episode_seed,
    fmt_pm,
    fmt_reasons,
    run_groups,
    success_pct,
)
from xt28_sim import episode

NAME = "slopes"
TITLE = "Even slopes 18° and 27°"
RING_PHI_MAX_RAD = math.pi / 9
PAPER = {
    18: {"success": "92.5 %", "return": "0.64 ± 0.09", "roll": "1.93 ± 0.94°"},
    27: {"success": "65 %", "return": "0.40 ± 0.13", "roll": "3.83 ± 2.59°"},
}


@dataclass(frozen=True)
class SlopesConfig:
    """Attributes: inclines_deg: the planes [deg]; n_headings: starts per plane; max_steps: truncation."""

    inclines_deg: tuple[float, ...] = (18.0, 27.0)
    n_headings: int = 40
    max_steps: int = 500


FULL = SlopesConfig()
QUICK = SlopesConfig(n_headings=2, max_steps=30)


def ring_set(seed: int, case: str, n: int, centre_xy: tuple[float, float] = (0.0, 0.0),
             phi_max: float = RING_PHI_MAX_RAD) -> list[EpisodeSpec]:
    """``n`` episodes with equally spaced start headings near ``centre_xy`` and arc-sampled 20 m targets.

    The poses depend on ``seed`` and ``n`` only (not on ``case``), so every terrain gets the same set.
    """
    rng = case_rng(seed, f"ring{n}")
    out = []
    for k in range(n):
        x, y = rng.uniform(-episode.START_BOX_M, episode.START_BOX_M, size=2)
        start = episode.Pose2D(centre_xy[0] + float(x), centre_xy[1] + float(y), 2.0 * math.pi * k / n)
        out.append(EpisodeSpec(case, k, episode_seed(seed, case, k), start, episode.sample_target(rng, start, phi_max)))
    return out


def run(ctx: Context) -> Outcome:
    cfg = QUICK if ctx.quick else FULL
    groups = [(EnvSpec(f"plane:{a:g}", max_steps=cfg.max_steps), ring_set(ctx.seed, f"{a:g}deg", cfg.n_headings))
              for a in cfg.inclines_deg]
    results = run_groups(ctx.actor_spec, groups, ctx.workers)
    metrics, panels = [], []
    for a in cfg.inclines_deg:
        rs = [r for r in results if r.case == f"{a:g}deg"]
        paper = PAPER.get(int(a), {})
        metrics += [
            Metric(f"{a:g}_success", f"{a:g}°: success", success_pct(rs), paper.get("success", "—")),
            Metric(f"{a:g}_return", f"{a:g}°: normalised return", fmt_pm(r.normalised_return for r in rs),
                   paper.get("return", "—")),
            Metric(f"{a:g}_roll", f"{a:g}°: mean roll", fmt_pm((r.roll_deg_mean for r in rs), unit="°"),
                   paper.get("roll", "—")),
            Metric(f"{a:g}_reasons", f"{a:g}°: episode ends", fmt_reasons(rs)),
        ]
        panels.append((f"{a:g}° plane (uphill +x): {success_pct(rs)}", build_terrain(f"plane:{a:g}"), rs))
    figures.poses_figure(ctx.out_dir / "slopes_topview.png", panels)
    return Outcome(metrics, results, figures=["slopes_topview.png"],
                   notes=f"{cfg.n_headings} start headings 2πk/{cfg.n_headings}, start box ±1 m; targets 20 m, "
                         f"arc sampler φ_max = π/9; planes rise towards +x; {cfg.max_steps} steps max.")
