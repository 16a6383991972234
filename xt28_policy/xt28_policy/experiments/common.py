"""What every experiment shares: environment specs, seeded episode specs, rollouts and the process pool.

An experiment is a list of *groups*: one :class:`EnvSpec` (terrain, friction,
load, episode length) and the :class:`EpisodeSpec` s run in it, each with an
explicit start and target pose and its own reset seed.  A group's episodes are
cut into about as many tasks as can run at once (local processes or Ray: :mod:`xt28_policy.parallel`);
each task builds a fresh env
and runs its episodes in order.  An episode's numbers depend on its seed, start
and target only: the env builds the vehicle anew at every reset, so what ran
before in the same env does not matter, nor how the episodes were cut into tasks
or which process ran them (tested).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from xt28_policy.errors import Xt28PolicyError
from xt28_policy.parallel import Workers
from xt28_sim import constants, episode

MIN_TASK_EPISODES = 10  # a task builds an env (a second or two for a 700 x 700 height field): not fewer episodes
SLIP_MIN_SPEED_MPS = 0.2  # slip statistics leave out slower steps
TRACE_TERMS = ("r_energy", "r_slip_par", "r_slip_perp")  # reward terms kept per step (domain figure)


class ExperimentError(Xt28PolicyError, ValueError):
    """An experiment name, option, terrain or actor given to the experiment suite is not usable."""


@dataclass(frozen=True)
class EnvSpec:
    """How to build the env of a group of episodes.

    Attributes:
        terrain: terrain key, see :func:`build_terrain` (``"plane:18"``, ``"bump:1"``,
            ``"boulders:<seed>"``, ``"shipped:<name>"``, ``"dem:<stem>-<digest>"``).
        friction: tyre-ground friction coefficient mu [-].
        load_kg: static load on the bunk [kg].
        max_steps: truncation [control steps].
        lesson: the env's lesson preset (only its defaults matter: the terrain is given).
        render: build the visual height field (rgb_array rendering).
        dem: for a ``dem:`` key, the DEM file's contents (:func:`user_terrain`): the episodes carry it to
            wherever they run (not compared: the key names its digest).
    """

    terrain: str
    friction: float = constants.DEFAULT_FRICTION
    load_kg: float = 0.0
    max_steps: int = 500
    lesson: int = 4
    render: bool = False
    dem: bytes = field(default=b"", repr=False, compare=False)


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: its case label, index within the case, reset seed, start and target poses (world frame)."""

    case: str
    index: int
    seed: int
    start: episode.Pose2D
    target: episode.Pose2D


@dataclass
class EpisodeResult:
    """What one episode measured.

    Attributes:
        reason: episode-end reason (``xt28_sim.episode.END_REASONS``); success = ``target_reached``.
        normalised_return: episode return / maximum return.
        roll_deg_mean, roll_deg_max: mean and max |roll| over the steps [deg].
        speed_max_mps: top speed of the reference frame [m/s].
        slip_max, slip_mean: (6,) max and mean |longitudinal slip| per wheel [-], over the steps faster
            than :data:`SLIP_MIN_SPEED_MPS` (all steps if none is).
        xy: (n + 1, 2) reference-frame path [m] (the settled start first).
        cum_norm: (n + 1,) cumulative reward / maximum return.
        value: (n + 1,) the critic's estimate per observation, or None when the actor has no critic.
        terms: (n, 3) the :data:`TRACE_TERMS` per step.
    """

    case: str
    index: int
    seed: int
    start: episode.Pose2D
    target: episode.Pose2D
    reason: str
    normalised_return: float
    episode_return: float
    max_return: float
    steps: int
    roll_deg_mean: float
    roll_deg_max: float
    speed_max_mps: float
    slip_max: np.ndarray = field(repr=False)
    slip_mean: np.ndarray = field(repr=False)
    xy: np.ndarray = field(repr=False)
    cum_norm: np.ndarray = field(repr=False)
    value: np.ndarray | None = field(repr=False)
    terms: np.ndarray = field(repr=False)

    @property
    def success(self) -> bool:
        return self.reason == episode.TARGET_REACHED

    def row(self) -> dict:
        """One CSV row (scalars only)."""
        return {
            "case": self.case, "index": self.index, "seed": self.seed,
            "start_x": f"{self.start.x:.3f}", "start_y": f"{self.start.y:.3f}",
            "start_heading": f"{self.start.heading:.4f}", "target_x": f"{self.target.x:.3f}",
            "target_y": f"{self.target.y:.3f}", "target_heading": f"{self.target.heading:.4f}",
            "reason": self.reason, "success": int(self.success),
            "normalised_return": f"{self.normalised_return:.5f}", "steps": self.steps,
            "roll_deg_mean": f"{self.roll_deg_mean:.3f}", "roll_deg_max": f"{self.roll_deg_max:.3f}",
            "speed_max_mps": f"{self.speed_max_mps:.3f}",
            "slip_max": f"{float(np.max(self.slip_max)):.5f}", "slip_mean": f"{float(np.mean(self.slip_mean)):.5f}",
        }


def episode_seed(seed: int, case: str, index: int) -> int:
    """A reset seed from the run seed, the case label and the episode index (stable across runs and machines)."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(case.encode()), int(index)]).generate_state(1)[0])


def case_rng(seed: int, label: str) -> np.random.Generator:
    """A generator for drawing a case's start/target poses, from the run seed and a label."""
    return np.random.default_rng([int(seed), zlib.crc32(label.encode())])


# ---------------------------------------------------------------------------- terrains
def _vehicle_reach_m() -> float:
    """The vehicle's farthest point from its reference point, seen from above [m]: a frame's corner or a
    tyre's front or back (the rear frame's end, 7.8 m behind it)."""
    frames = [(x, w) for x0, x1, w, _, _ in constants.FRAME_BOX_M.values() for x in (x0, x1)]
    tyres = [
        (hx - constants.ARM_LENGTH_M * math.cos(constants.ARM_ANGLE_MID_RAD) + dx, abs(hy))
        for hx, hy, _ in constants.ARM_HINGE_M.values()
        for dx in (-constants.WHEEL_RADIUS_M, constants.WHEEL_RADIUS_M)
    ]
    return max(math.hypot(x - constants.REFERENCE_X_M, y) for x, y in frames + tyres)


#: Boulders keep this far from the terrain's centre [m]: the vehicle's reach (:func:`_vehicle_reach_m`)
#: around any start of the box, in any heading, and 0.5 m for its first swing.  Within 5 m only, as
#: before, 17 of 240 episodes of six such terrains started with the rear frame over a boulder, 8-18 cm
#: above it, and ended in a chassis contact within their first 40 steps (``docs/design_notes.md``).
BOULDER_CLEAR_RADIUS_M = round(_vehicle_reach_m() + math.sqrt(2.0) * episode.START_BOX_M + 0.5, 2)
#: Boulders have their centres within this distance of the terrain's centre [m] (the target ring stays clear).
BOULDER_RING_OUTER_M = 17.0


def boulder_terrain(seed: int):
    """Level Perlin ground (lesson 1) with boulders fixed in it, as in lessons 2-3 [P VI-B].

    Boulders lie where the 20 m episodes from the centre drive, between the vehicle at its start and the
    target ring, as training places them ahead of the vehicle: 8 impassable ones (lesson 3's group), 12 of
    lesson 2's sizes and 12 small ones, each centred within 17 m of the centre and clear of the
    :data:`BOULDER_CLEAR_RADIUS_M` around it (where the vehicle stands at every start, in every heading).
    """
    from xt28_sim.lessons import IMPASSABLE, SMALL, get_lesson
    from xt28_sim.terrain import BOULDER_HEIGHT_RANGE_M, BOULDER_SIZE_RANGE_M, sample_boulder

    rng = np.random.default_rng([int(seed), 7])
    base = get_lesson(1).base_terrain(rng)
    boulders = []
    inner, outer = BOULDER_CLEAR_RADIUS_M, BOULDER_RING_OUTER_M
    for count, sizes, heights in ((8, IMPASSABLE.size_range_m, IMPASSABLE.height_range_m),
                                  (12, BOULDER_SIZE_RANGE_M, BOULDER_HEIGHT_RANGE_M),
                                  (12, SMALL.size_range_m, SMALL.height_range_m)):
        for _ in range(count):
            while True:  # (drawn again until its footprint is clear of the starts)
                r, a = math.sqrt(rng.uniform(inner**2, outer**2)), rng.uniform(0.0, 2.0 * math.pi)
                b = sample_boulder(rng, r * math.cos(a), r * math.sin(a), base, sizes, heights)
                if r - max(b.semi_a, b.semi_b) >= inner:
                    break
            boulders.append(b)
    out = base.with_boulders(boulders)
    out.name = f"boulders_{seed}"
    return out


@lru_cache(maxsize=4)
def build_terrain(key: str):
    """The terrain of a key (cached per process).

    ``plane:<deg>`` an even plane rising towards +x; ``bump:<height m>`` flat with one
    Gaussian bump at the origin; ``boulders:<seed>`` :func:`boulder_terrain`;
    ``shipped:<name>`` a shipped scanned DEM (``xt28_sim.scan.shipped``); ``dem:<stem>-<digest>`` a DEM file
    given by the user (:func:`user_terrain`), its contents registered in this process (:func:`make_env` does it
    from the :class:`EnvSpec`).

    Raises:
        ExperimentError: the key is malformed or names a terrain that does not exist.
    """
    from xt28_sim.errors import Xt28SimError
    from xt28_sim.terrain import gaussian_bump_terrain, plane_terrain

    kind, _, arg = str(key).partition(":")
    try:
        if kind == "plane":
            return plane_terrain(float(arg), 0.0)
        if kind == "bump":
            return gaussian_bump_terrain(float(arg))
        if kind == "boulders":
            return boulder_terrain(int(arg))
        if kind == "shipped":
            from xt28_sim.scan.shipped import load_shipped

            return load_shipped(arg)
        if kind == "dem":
            from xt28_sim.terrain_spec import PackedTerrain, load_packed_terrain

            if key not in _DEM_FILES:
                raise ExperimentError(f"terrain '{key}': its DEM was not given to this process")
            return load_packed_terrain(PackedTerrain(key, key, _DEM_FILES[key]))
    except (Xt28SimError, ValueError, OSError) as exc:
        raise ExperimentError(f"terrain '{key}' cannot be built: {exc}") from exc
    raise ExperimentError(
        f"unknown terrain key '{key}'; expected plane:<deg>, bump:<m>, boulders:<seed>, shipped:<name> or "
        "dem:<stem>-<digest>"
    )


#: the contents of the DEM files of ``dem:`` keys given to this process (:func:`user_terrain`, :func:`make_env`)
_DEM_FILES: dict[str, bytes] = {}


def user_terrain(spec: str):
    """A terrain a user names (``xt28-experiments --terrain``: a shipped name, a DEM file or a laser scan), read
    through the one parser and packed (``xt28_sim.terrain_spec.PackedTerrain``): its ``key`` is the terrain key
    here, its ``dem`` what the episodes carry (``EnvSpec.dem``; empty for a shipped name), so that they load the
    same terrain on any machine.  Pack it once for a whole run: every experiment then drives on the same terrain.

    Raises:
        ExperimentError: ``spec`` is neither a shipped name nor a readable DEM or scan (one line naming it).
    """
    from xt28_sim.errors import Xt28SimError
    from xt28_sim.terrain_spec import pack_terrain

    try:
        packed = pack_terrain(spec, progress=lambda line: print(line, flush=True))
    except (Xt28SimError, OSError) as exc:
        raise ExperimentError(f"--terrain: {exc}") from exc
    register_dem(packed.key, packed.dem)
    return packed


def register_dem(key: str, dem: bytes) -> None:
    """Give this process the DEM of a ``dem:`` terrain key (nothing for an empty ``dem``)."""
    if dem:
        _DEM_FILES.setdefault(key, dem)


def make_env(spec: EnvSpec):
    """A fresh ``Xt28Env`` for ``spec``."""
    from xt28_sim.env import Xt28Env

    register_dem(spec.terrain, spec.dem)
    return Xt28Env(lesson=spec.lesson, terrain=build_terrain(spec.terrain), friction=spec.friction,
                   load_kg=spec.load_kg, max_steps=spec.max_steps, render_mode="rgb_array" if spec.render else None)


# ---------------------------------------------------------------------------- rollouts
START_TURNS = 8  # a start past a limit once settled is tried again turned by 1/8 of a turn, up to 7 times


def turned(spec: EpisodeSpec, angle_rad: float) -> EpisodeSpec:
    """``spec`` with its start heading and its target turned by ``angle_rad`` about the start point (the
    same episode relative to the vehicle: 20 m ahead at the same bearing and relative heading)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    dx, dy = spec.target.x - spec.start.x, spec.target.y - spec.start.y
    start = episode.Pose2D(spec.start.x, spec.start.y, spec.start.heading + angle_rad)
    target = episode.Pose2D(
        spec.start.x + c * dx - s * dy, spec.start.y + s * dx + c * dy, spec.target.heading + angle_rad
    )
    return EpisodeSpec(spec.case, spec.index, spec.seed, start, target)


def rollout(env, actor, spec: EpisodeSpec, on_step=None) -> EpisodeResult:
    """Run one episode of ``actor`` in ``env`` from ``spec``'s start to its target; ``on_step(env, info)`` per step.

    A start that is past an episode limit once settled (chassis contact or roll beyond 25 deg, e.g. on
    a steep patch of a scanned terrain) would end the episode at its first step: it is tried again turned
    by 1/8 of a turn about the start point, start and target together (:func:`turned`), up to seven times;
    the result records the start and target driven.
    """
    for k in range(START_TURNS):
        tried = turned(spec, 2.0 * math.pi * k / START_TURNS) if k else spec
        obs, info0 = env.reset(seed=spec.seed, options={"start": tried.start, "target": tried.target})
        if info0.get("start_problem") is None:
            break
    spec = tried
    has_value = callable(getattr(actor, "value", None))
    xy, cum, values, terms, roll, speed, slip = [env.snapshot.ref_xyz[:2].copy()], [0.0], [], [], [], [], []
    if has_value:
        values.append(float(actor.value(obs)))
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.asarray(actor(obs), dtype=np.float32).reshape(-1))
        total += reward
        xy.append(env.snapshot.ref_xyz[:2].copy())
        cum.append(total / env.max_return)
        if has_value:
            values.append(float(actor.value(obs)))
        terms.append([info["reward_terms"][k] for k in TRACE_TERMS])
        roll.append(abs(info["roll_rad"]))
        speed.append(info["speed_mps"])
        slip.append(np.abs(info["slip"]))
        if on_step is not None:
            on_step(env, info)
        if terminated or truncated:
            break
    slip_a = np.asarray(slip)
    moving = np.asarray(speed) > SLIP_MIN_SPEED_MPS
    if moving.any():  # slip is ill-conditioned near standstill (its denominator is guarded there)
        slip_a = slip_a[moving]
    return EpisodeResult(
        case=spec.case, index=spec.index, seed=spec.seed, start=spec.start, target=spec.target,
        reason=info["reason"], normalised_return=float(info["normalised_return"]),
        episode_return=float(info["episode_return"]), max_return=float(info["max_return"]),
        steps=int(info["episode_steps"]), roll_deg_mean=float(np.degrees(np.mean(roll))),
        roll_deg_max=float(np.degrees(np.max(roll))), speed_max_mps=float(np.max(speed)),
        slip_max=slip_a.max(axis=0), slip_mean=slip_a.mean(axis=0), xy=np.asarray(xy), cum_norm=np.asarray(cum),
        value=np.asarray(values) if has_value else None, terms=np.asarray(terms),
    )


_ACTORS: dict[str, object] = {}


def actor_in_process(spec):
    """The actor of ``spec`` (a spec string or an ``xt28_policy.actor.PackedActor``) loaded once per process
    (torch held to one thread)."""
    from xt28_policy.actor import PackedActor, is_classical, load_actor, load_packed

    packed = isinstance(spec, PackedActor)
    key = spec.digest if packed else spec
    if key not in _ACTORS:
        if not is_classical(spec.spec if packed else spec):
            import torch

            torch.set_num_threads(1)
        _ACTORS[key] = load_packed(spec) if packed else load_actor(spec)
    return _ACTORS[key]


def _task(actor_spec, env_spec: EnvSpec, episodes: list[EpisodeSpec]) -> list[EpisodeResult]:
    actor = actor_in_process(actor_spec)
    env = make_env(env_spec)
    try:
        return [rollout(env, actor, ep) for ep in episodes]
    finally:
        env.close()


def run_groups(actor_spec, groups: list[tuple[EnvSpec, list[EpisodeSpec]]], workers: int | Workers = 1,
               chunk: int | None = None) -> list[EpisodeResult]:
    """Run every group's episodes on ``workers`` (a count of local processes, or :class:`Workers`: a local
    pool or Ray) with the actor ``actor_spec`` (a spec or a packed one, ``xt28_policy.actor.PackedActor``, which
    the workers load whatever files lie on their machines); results in input order.

    ``chunk``: episodes per task (one env each); by default a group is cut into about as many tasks as
    can run at once, of at least :data:`MIN_TASK_EPISODES`.  The results do not depend on it.
    """
    workers = workers if isinstance(workers, Workers) else Workers(workers)
    at_once = workers.parallel
    tasks = []
    for env_spec, eps in groups:
        size = chunk or max(MIN_TASK_EPISODES, math.ceil(len(eps) / max(1, at_once)))
        tasks += [(actor_spec, env_spec, eps[i:i + size]) for i in range(0, len(eps), size)]
    parts = workers.map(_task, tasks)
    return [r for part in parts for r in part]


# ---------------------------------------------------------------------------- statistics
def mean_std(values) -> tuple[float, float]:
    """Mean and population standard deviation (nan, nan for no values)."""
    a = np.asarray(list(values), dtype=float)
    return (float(a.mean()), float(a.std())) if a.size else (math.nan, math.nan)


def fmt_pm(values, digits: int = 2, scale: float = 1.0, unit: str = "") -> str:
    """``"0.64 ± 0.09"`` of the values (times ``scale``), with an optional unit."""
    m, s = mean_std(np.asarray(list(values), dtype=float) * scale)
    return f"{m:.{digits}f} ± {s:.{digits}f}{unit}"


def success_pct(results: list[EpisodeResult]) -> str:
    """Success rate counted from the episode-end reasons, e.g. ``"92.5 % (37/40)"``."""
    n_ok = sum(r.reason == episode.TARGET_REACHED for r in results)
    return f"{100.0 * n_ok / max(len(results), 1):.1f} % ({n_ok}/{len(results)})"


def reasons(results: list[EpisodeResult]) -> dict[str, int]:
    """Episode-end reason counts in ``END_REASONS`` order (zero counts left out)."""
    counts = {k: sum(r.reason == k for r in results) for k in episode.END_REASONS}
    return {k: v for k, v in counts.items() if v}


def fmt_reasons(results: list[EpisodeResult]) -> str:
    return ", ".join(f"{k} {v}" for k, v in reasons(results).items())
