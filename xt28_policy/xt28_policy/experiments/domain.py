"""Domain sensitivity [P VI-D]: friction mu x bunk load on a typical scanned site, 40 episodes per case.

Every case runs the same 40 start/target pairs (common random numbers): start
in the [-1, 1] m box about the centre with a uniform heading, target 20 m away
from the env's quadratic arc sampler with phi_max = pi/3 (target heading within
+-pi/6 of the direction to it), on the shipped ``eval_bcts_4_00`` patch.
Figures: return vs mu with one-sigma bars, episode-end reasons per case, and
r_energy, r_slip_par, r_slip_perp per step (mean +- std over the episodes,
truncated at the shortest) for the two cases of lowest return and the training case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from xt28_policy.experiments import figures
from xt28_policy.experiments.base import Context, Metric, Outcome
from xt28_policy.experiments.common import (
    TRACE_TERMS,
    EnvSpec,
    EpisodeResult,
    EpisodeSpec,
    build_terrain,
    case_rng,
    episode_seed,
    fmt_pm,
    fmt_reasons,
    mean_std,
    reasons,
    run_groups,
)
from xt28_sim import constants, episode

NAME = "domain"
TITLE = "Domain sensitivity (friction × load)"
DOMAIN_TERRAIN = "eval_bcts_4_00"
PHI_MAX_RAD = math.pi / 3
TRAINING_CASE = (constants.DEFAULT_FRICTION, 0.0)


@dataclass(frozen=True)
class DomainConfig:
    """Attributes: frictions: mu values; loads_kg: bunk loads [kg]; n_episodes: per case; max_steps: truncation."""

    frictions: tuple[float, ...] = tuple(round(0.2 + 0.1 * k, 1) for k in range(10))
    loads_kg: tuple[float, ...] = (0.0, constants.MAX_BUNK_LOAD_KG)
    n_episodes: int = 40
    max_steps: int = 500


FULL = DomainConfig()
QUICK = DomainConfig(frictions=(0.3, 0.7), n_episodes=2, max_steps=25)
PAPER = {
    "flat": "flat down to μ = 0.4",
    "low": "worse below μ = 0.4 (reached often at 0.3, seldom at 0.2)",
    "loaded_drop": "≈ 10 % lower",
    "loaded_fail": "10-20 % failures",
    "roll_high_mu": "a fair portion of roll failures at μ > 0.8",
}


def case_label(mu: float, load_kg: float) -> str:
    return f"mu{mu:.1f}_load{load_kg:.0f}"


def episodes(seed: int, case: str, n: int) -> list[EpisodeSpec]:
    """The ``n`` start/target pairs every case shares (they depend on ``seed`` only), with the case's reset seeds."""
    rng = case_rng(seed, "domain")
    out = []
    for k in range(n):
        start = episode.sample_start(rng)
        target = episode.sample_target(rng, start, PHI_MAX_RAD)
        out.append(EpisodeSpec(case, k, episode_seed(seed, "domain", k), start, target))
    return out


def run(ctx: Context) -> Outcome:
    cfg = QUICK if ctx.quick else FULL
    key, dem = ctx.scanned_terrain(DOMAIN_TERRAIN)
    build_terrain(key)  # fails early, naming the terrain
    cases = [(mu, load) for load in cfg.loads_kg for mu in cfg.frictions]
    groups = [(EnvSpec(key, friction=mu, load_kg=load, max_steps=cfg.max_steps, dem=dem),
               episodes(ctx.seed, case_label(mu, load), cfg.n_episodes)) for mu, load in cases]
    results = run_groups(ctx.actor_spec, groups, ctx.workers)
    by_case = {c: [r for r in results if r.case == case_label(*c)] for c in cases}

    rows, metrics = [], []
    for (mu, load), rs in by_case.items():
        m, s = mean_std(r.normalised_return for r in rs)
        terms = {k: float(np.mean(np.concatenate([r.terms[:, i] for r in rs]))) for i, k in enumerate(TRACE_TERMS)}
        rows.append({"mu": mu, "load_kg": load, "n": len(rs), "return_mean": f"{m:.4f}", "return_std": f"{s:.4f}",
                     "success": sum(r.success for r in rs), **{k: n for k, n in reasons(rs).items()},
                     **{f"mean_{k}": f"{v:.5f}" for k, v in terms.items()}})
        metrics.append(Metric(f"case_{case_label(mu, load)}", f"μ = {mu:.1f}, load {load:.0f} kg",
                              f"{fmt_pm(r.normalised_return for r in rs)}; {fmt_reasons(rs)}"))
    metrics = _summary(cfg, by_case) + metrics
    figure_files = [_return_figure(ctx, cfg, by_case), _terms_figure(ctx, by_case)]
    return Outcome(metrics, results, {"cases": _fill(rows)}, figure_files,
                   f"terrain `{key}`; {len(cases)} cases × {cfg.n_episodes} episodes (the same start/target pairs "
                   f"in every case); targets 20 m, arc sampler φ_max = π/3; {cfg.max_steps} steps max.")


def _fill(rows: list[dict]) -> list[dict]:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return [{k: r.get(k, 0) for k in keys} for r in rows]


def _mean(rs: list[EpisodeResult]) -> float:
    return mean_std(r.normalised_return for r in rs)[0]


def _summary(cfg: DomainConfig, by_case: dict) -> list[Metric]:
    def cases(load: float, cond) -> list[EpisodeResult]:
        return [r for (mu, ld), rs in by_case.items() if ld == load and cond(mu) for r in rs]

    out = []
    unl = {mu: _mean(rs) for (mu, ld), rs in by_case.items() if ld == 0.0}
    hi = [v for mu, v in unl.items() if mu >= 0.4 - 1e-9]
    lo = {mu: v for mu, v in unl.items() if mu < 0.4 - 1e-9}
    if hi:
        out.append(Metric("flat", "unloaded return over μ ≥ 0.4 (min .. max)", f"{min(hi):.2f} .. {max(hi):.2f}",
                          PAPER["flat"]))
    if lo:
        out.append(Metric("low", "unloaded return below μ = 0.4",
                          ", ".join(f"μ {mu:.1f}: {v:.2f}" for mu, v in sorted(lo.items())), PAPER["low"]))
    loads = [ld for ld in cfg.loads_kg if ld > 0]
    if loads and 0.0 in cfg.loads_kg:
        ld = loads[0]
        unloaded, loaded = cases(0.0, lambda mu: True), cases(ld, lambda mu: True)
        drop = _mean(loaded) / _mean(unloaded) - 1.0 if _mean(unloaded) else math.nan
        out.append(Metric("loaded_drop", f"return with {ld:.0f} kg vs unloaded (all μ)", f"{100 * drop:+.0f} %",
                          PAPER["loaded_drop"]))
        fail = 1.0 - np.mean([r.success for r in loaded])
        fail0 = 1.0 - np.mean([r.success for r in unloaded])
        out.append(Metric("loaded_fail", "target missed, loaded (unloaded)",
                          f"{100 * fail:.0f} % ({100 * fail0:.0f} %)", PAPER["loaded_fail"]))
        high = cases(ld, lambda mu: mu > 0.8 + 1e-9)
        n_roll = sum(r.reason == episode.ROLL_LIMIT for r in high)
        out.append(Metric("roll_high_mu", "roll failures, loaded, μ > 0.8", f"{n_roll} / {len(high)}",
                          PAPER["roll_high_mu"]))
    return out


def _return_figure(ctx: Context, cfg: DomainConfig, by_case: dict) -> str:
    fig, (ax0, ax1) = figures.plt.subplots(1, 2, figsize=(12, 4.2))
    for k, load in enumerate(cfg.loads_kg):
        mus = [mu for mu in cfg.frictions]
        stats = [mean_std(r.normalised_return for r in by_case[(mu, load)]) for mu in mus]
        ax0.errorbar(np.array(mus) + 0.01 * (k - 0.5), [s[0] for s in stats], [s[1] for s in stats], marker="o",
                     capsize=3, label=f"load {load:.0f} kg")
    ax0.set_xlabel("friction μ")
    ax0.set_ylabel("normalised return")
    ax0.legend(fontsize=8)
    ax0.set_title("a) return, mean ± std", fontsize=10)
    labels = [f"{mu:.1f}/{load / 1000:.0f}t" for mu in cfg.frictions for load in cfg.loads_kg]
    counts = [reasons(by_case[(mu, load)]) for mu in cfg.frictions for load in cfg.loads_kg]
    figures.reasons_bars(ax1, labels, counts, episode.END_REASONS)
    ax1.set_title("b) episode ends (μ / load)", fontsize=10)
    figures.save(fig, ctx.out_dir / "domain_return.png")
    return "domain_return.png"


def _terms_figure(ctx: Context, by_case: dict) -> str:
    ranked = sorted(by_case, key=lambda c: _mean(by_case[c]))
    chosen = list(dict.fromkeys([*ranked[:2], *([TRAINING_CASE] if TRAINING_CASE in by_case else [])]))
    fig, axes = figures.plt.subplots(1, len(TRACE_TERMS), figsize=(13, 3.6))
    for mu, load in chosen:
        rs = by_case[(mu, load)]
        n = min(len(r.terms) for r in rs)
        stack = np.stack([r.terms[:n] for r in rs])
        t = np.arange(n)
        for i, ax in enumerate(axes):
            m, s = stack[:, :, i].mean(axis=0), stack[:, :, i].std(axis=0)
            ax.plot(t, m, label=f"μ {mu:.1f}, {load:.0f} kg")
            ax.fill_between(t, m - s, m + s, alpha=0.2)
    for ax, name in zip(axes, TRACE_TERMS, strict=True):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("control step")
    axes[0].legend(fontsize=8)
    figures.save(fig, ctx.out_dir / "domain_reward_terms.png")
    return "domain_reward_terms.png"
