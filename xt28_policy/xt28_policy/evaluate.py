"""Deterministic evaluation of an actor per lesson: success rate, normalised return, episode-end reasons.

    xt28-evaluate classical --lessons 1 2 --episodes 20 --workers 2 --out runs/eval_classical
    xt28-evaluate xt28_policy/xt28_policy/data/policy/policy.pt --lessons 1
    xt28-evaluate shipped --lessons 4 --terrain my_site.laz     # a terrain of your own: DEM, scan or name
    xt28-evaluate shipped --lessons 1 4 --ray auto              # the episodes as tasks on a Ray cluster

Episodes use the lesson's evaluation terrain (``terrain_seed = 10 000 + lesson``, kept
apart from training) and the fixed episode seeds ``0 .. n-1``.  With ``--terrain`` they run
on that terrain instead (a shipped name, a DEM file or a laser scan: ``xt28_sim.terrain_spec``)
under the lesson's episode rules (target angles, time limit), without lesson boulders.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from xt28_policy.actor import PackedActor, pack_actor, resolve_spec
from xt28_policy.envs import eval_terrain_seed, make_env
from xt28_policy.parallel import Workers
from xt28_sim.terrain_spec import SPEC_HELP, PackedTerrain, load_packed_terrain, pack_terrain


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: its seed, end reason, normalised return and length [control steps], and where it
    came closest to the target (after the step at which the reference point was nearest the target position):
    the distance [m], the signed offset from the target line (the line through the target along its heading;
    + left of it) [m], the heading error (target heading minus ours; + the target turned left) [deg] and the
    forward speed [m/s] there.  A target is reached within 0.3 m and 9 deg, so a miss says by how much and how."""

    seed: int
    reason: str
    normalised_return: float
    steps: int
    success: bool
    closest_m: float = math.nan
    closest_line_offset_m: float = math.nan
    closest_heading_error_deg: float = math.nan
    closest_speed_mps: float = math.nan


@dataclass(frozen=True)
class LessonResult:
    """Evaluation of one lesson."""

    lesson: int
    terrain_seed: int
    episodes: tuple[Episode, ...] = field(repr=False)
    terrain: str = ""  # the --terrain it ran on ("": the lesson's evaluation terrain)

    @property
    def success_rate(self) -> float:
        return float(np.mean([e.success for e in self.episodes]))

    @property
    def return_mean(self) -> float:
        return float(np.mean([e.normalised_return for e in self.episodes]))

    @property
    def return_std(self) -> float:
        return float(np.std([e.normalised_return for e in self.episodes]))

    @property
    def reasons(self) -> dict[str, int]:
        return dict(Counter(e.reason for e in self.episodes).most_common())

    @property
    def misses(self) -> dict[str, float]:
        """The episodes that did not reach their target, at their closest: the medians of the distance, of
        |line offset| and of |heading error|, and of the speed there (only ``n``, 0, without misses)."""
        missed = [e for e in self.episodes if not e.success and math.isfinite(e.closest_m)]
        if not missed:
            return dict(n=0)
        return dict(n=len(missed), distance_m=float(np.median([e.closest_m for e in missed])),
                    line_offset_m=float(np.median([abs(e.closest_line_offset_m) for e in missed])),
                    heading_error_deg=float(np.median([abs(e.closest_heading_error_deg) for e in missed])),
                    speed_mps=float(np.median([e.closest_speed_mps for e in missed])))

    def misses_text(self) -> str:
        """:attr:`misses` in words ("none" without misses), as the table and the training's [eval] lines give it."""
        m = self.misses
        if m["n"] == 0:
            return "none"
        return (f"{m['distance_m']:.2f} m away, {m['line_offset_m']:.2f} m off the line, "
                f"{m['heading_error_deg']:.1f}° off its heading, at {m['speed_mps']:.2f} m/s")

    def summary(self) -> dict:
        """JSON-ready summary with the episodes."""
        return dict(lesson=self.lesson, terrain_seed=self.terrain_seed, terrain=self.terrain,
                    n_episodes=len(self.episodes),
                    success_rate=self.success_rate, normalised_return_mean=self.return_mean,
                    normalised_return_std=self.return_std,
                    mean_steps=float(np.mean([e.steps for e in self.episodes])),
                    reasons=self.reasons, misses_at_closest=self.misses,
                    episodes=[_finite_or_none(asdict(e)) for e in self.episodes])


def _finite_or_none(record: dict) -> dict:
    """``record`` with its non-finite floats as None (JSON has no NaN; an episode without a closest approach)."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in record.items()}


def run_episodes(actor, env, seeds) -> list[Episode]:
    """Roll the actor out deterministically in ``env`` (an :class:`~xt28_sim.env.Xt28Env`, wrapped or not), one
    episode per seed."""
    out = []
    base = env.unwrapped
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        closest = (math.inf, math.nan, math.nan, math.nan)
        while True:
            obs, _, terminated, truncated, info = env.step(np.asarray(actor(obs), dtype=np.float32).reshape(-1))
            if info["distance_m"] < closest[0]:
                closest = _to_target(base, info)
            if terminated or truncated:
                break
        out.append(Episode(int(seed), info["reason"], float(info["normalised_return"]), int(info["episode_steps"]),
                           bool(info["is_success"]), *closest))
    return out


def _to_target(env, info: dict) -> tuple[float, float, float, float]:
    """(distance [m], offset from the target line [m], heading error [deg], forward speed [m/s]) after the step
    whose ``info`` is given: the distance and heading error the env judged the step by, the rest from its
    snapshot."""
    snap, target = env.snapshot, env.target
    dx, dy = float(snap.ref_xyz[0]) - target.x, float(snap.ref_xyz[1]) - target.y
    offset = -dx * math.sin(target.heading) + dy * math.cos(target.heading)
    return (float(info["distance_m"]), offset, math.degrees(float(info["heading_error_rad"])),
            float(snap.body_velocity[0]))


def _progress(message: str) -> None:
    print(f"xt28-evaluate: {message}", flush=True)


def _worker(packed: PackedActor, lesson: int, terrain_seed: int, seeds: list[int],
            terrain: PackedTerrain | None = None) -> list[Episode]:
    from xt28_policy.actor import load_packed

    actor = load_packed(packed)
    if "torch" in sys.modules:  # (a network's actor imported it: one thread a worker; the controller needs none)
        import torch

        torch.set_num_threads(1)
    if terrain is not None:
        from xt28_sim.env import Xt28Env

        env = Xt28Env(lesson=lesson, terrain=load_packed_terrain(terrain))
    else:
        env = make_env(lesson, terrain_seed, eval_patch=True)
    try:
        return run_episodes(actor, env, seeds)
    finally:
        env.close()


def _network_worker(network: dict, state: dict, residual: dict, lesson: int, terrain_seed: int,
                    seeds: list[int], max_steps: int | None) -> list[Episode]:
    import torch

    from xt28_policy.classical import config_from_dict
    from xt28_policy.export import ExportedActor
    from xt28_policy.networks import ActorCritic, torch_state_kept
    from xt28_sim import constants

    with torch_state_kept():  # (run in the trainer's own process, with one chunk: its torch left as it was)
        torch.set_num_threads(1)
        module = ActorCritic(constants.N_ACTIONS, **network)
        module.load_state_dict(state)
        config = residual.get("classical_config")
        actor = ExportedActor(module, residual, Path("training-network.pt"),
                              None if config is None else config_from_dict(config, "the trained network's controller"))
        env = make_env(lesson, terrain_seed, eval_patch=True, max_steps=max_steps)
        try:
            return run_episodes(actor, env, seeds)
        finally:
            env.close()


def network_episodes(network: dict, state: dict, lesson: int, terrain_seed: int, seeds: list[int],
                     workers: int, max_steps: int | None = None, residual: dict | None = None) -> list[Episode]:
    """:func:`run_episodes` of a network that is being trained, in ``workers`` local processes, each on its own
    copy of the lesson's evaluation env (``make_env(lesson, terrain_seed, eval_patch=True, max_steps)``).

    ``network``: the architecture (``xt28_policy.export.NETWORK_KEYS``); ``state``: its actor-critic weights
    (``xt28_policy.export.actor_state_dict``); ``residual``: what its export's metadata says of what its action
    passes through: for a residual network its controller (``{"residual": "classical", "residual_channels",
    "residual_on", "classical_config"}``, the last as ``xt28_policy.classical.config_dict`` writes it), for one of
    speed commands ``{"residual": None, "wheel_actions": "speed"}``; None: a plain network of torques.  The actor is the
    exported one (:class:`~xt28_policy.export.ExportedActor`), whose action is SB3's deterministic one bit for
    bit, so the episodes are those the network drives in the trainer's process; nothing in this process draws
    from a random generator.
    """
    n = max(1, min(int(workers), len(seeds)))
    chunks = [list(seeds[i::n]) for i in range(n)]
    # (the trainer's own processes: a Ctrl-C ends its session at the next rollout boundary, after these episodes)
    parts = Workers(n, ignore_interrupts=True).map(
        _network_worker, [(network, state, residual or {}, lesson, terrain_seed, chunk, max_steps) for chunk in chunks])
    return sorted((e for part in parts for e in part), key=lambda e: e.seed)


def evaluate_spec(spec: str | PackedActor, lesson: int, n_episodes: int = 20, workers: int | Workers = 1,
                  seed_base: int = 10_000, terrain: str | PackedTerrain = "") -> LessonResult:
    """Evaluate an actor spec (``xt28_policy.actor.load_actor``'s: "classical", "classical:FILE.json", "shipped"
    or an exported file; or one packed with its files, ``pack_actor``) on a lesson, episodes split over ``workers``
    (a count of local processes, or :class:`~xt28_policy.parallel.Workers`: local processes or Ray tasks).

    ``terrain``: run on this terrain (a shipped name, DEM or scan file; or one packed, ``pack_terrain``) instead
    of the lesson's own.
    """
    ts = eval_terrain_seed(lesson, seed_base)
    seeds = list(range(n_episodes))
    # a terrain checked (a scan: its DEM built, cached) once and carried with the episodes, to any machine
    packed_terrain = None if not terrain else terrain if isinstance(terrain, PackedTerrain) else \
        pack_terrain(terrain, progress=_progress)
    workers = workers if isinstance(workers, Workers) else Workers(workers)
    # (its files read once and carried with the episodes, to any machine)
    packed = spec if isinstance(spec, PackedActor) else pack_actor(resolve_spec(spec))
    n = workers.parallel
    chunks = [seeds[i::n] for i in range(n) if seeds[i::n]]
    parts = workers.map(_worker, [(packed, lesson, ts, chunk, packed_terrain) for chunk in chunks])
    episodes = sorted((e for p in parts for e in p), key=lambda e: e.seed)
    return LessonResult(lesson, ts, tuple(episodes), packed_terrain.spec if packed_terrain else "")


def format_table(name: str, results: list[LessonResult]) -> str:
    """A markdown table of the results."""
    terrains = sorted({r.terrain for r in results if r.terrain})
    lines = [f"Actor: {name}" + (f", on terrain {', '.join(terrains)}" if terrains else ""), "",
             "| lesson | episodes | success | normalised return | episode ends | misses at their closest (medians) |",
             "|---|---|---|---|---|---|"]
    for r in results:
        reasons = ", ".join(f"{k} {v}" for k, v in r.reasons.items())
        lines.append(f"| {r.lesson} | {len(r.episodes)} | {100 * r.success_rate:.0f} % | "
                     f"{r.return_mean:.3f} ± {r.return_std:.3f} | {reasons} | {r.misses_text()} |")
    return "\n".join(lines)


def write_results(out_dir: Path, name: str, results: list[LessonResult]) -> None:
    """``evaluation.json`` (summaries + episodes), ``evaluation.csv`` (one row per episode), ``evaluation.md``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "evaluation.json").write_text(json.dumps(
        {"actor": name, "lessons": [r.summary() for r in results]}, indent=1))
    with open(out_dir / "evaluation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["lesson", "seed", "reason", "normalised_return", "steps", "success", "closest_m",
                    "closest_line_offset_m", "closest_heading_error_deg", "closest_speed_mps"])
        for r in results:
            for e in r.episodes:
                w.writerow([r.lesson, e.seed, e.reason, f"{e.normalised_return:.6f}", e.steps, int(e.success),
                            f"{e.closest_m:.4f}", f"{e.closest_line_offset_m:.4f}",
                            f"{e.closest_heading_error_deg:.3f}", f"{e.closest_speed_mps:.4f}"])
    (out_dir / "evaluation.md").write_text(format_table(name, results) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="xt28-evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("actor", help='"classical", "classical:FILE.json" (the controller configured by a JSON object '
                                 'of ClassicalConfig fields) or the path of an exported actor (.pt or its .json)')
    p.add_argument("--lessons", type=int, nargs="+", default=[1], choices=[1, 2, 3, 4])
    p.add_argument("--episodes", type=int, default=20, help="episodes per lesson (seeds 0..n-1)")
    p.add_argument("--workers", type=int, default=1, help="processes running episodes in parallel")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray tasks: without ADDRESS Ray starts embedded on this machine "
                        "(--workers CPUs); 'auto', 'ray://HOST:10001' or 'HOST:6379' joins a cluster (same numbers)")
    p.add_argument("--out", type=Path, default=None, help="folder for evaluation.json/.csv/.md")
    p.add_argument("--terrain", default="", metavar="NAME|DEM|SCAN",
                   help=f"evaluate on this terrain instead of the lessons' own: {SPEC_HELP}")
    a = p.parse_args(argv)
    from xt28_policy.actor import load_packed
    from xt28_policy.errors import Xt28PolicyError
    from xt28_sim.errors import Xt28SimError

    results = []
    try:
        packed = pack_actor(resolve_spec(a.actor))  # (read once: the same actor for every lesson)
        name = load_packed(packed).name
        workers = Workers(a.workers, a.ray)
        # (a bad --terrain fails here, before any episode; read once for every lesson)
        terrain = pack_terrain(a.terrain, progress=_progress) \
            if a.terrain else ""
        for lesson in a.lessons:
            results.append(evaluate_spec(packed, lesson, a.episodes, workers, terrain=terrain))
            r = results[-1]
            print(f"lesson {lesson}: success {100 * r.success_rate:.0f} %, return {r.return_mean:.3f} "
                  f"± {r.return_std:.3f}", flush=True)
    except (Xt28PolicyError, Xt28SimError, OSError) as e:
        print(f"xt28-evaluate: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(format_table(name, results))
    if a.out is not None:
        write_results(a.out, name, results)
        print(f"wrote {a.out}/evaluation.json, evaluation.csv, evaluation.md")
    return 0 if all(math.isfinite(r.return_mean) for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
