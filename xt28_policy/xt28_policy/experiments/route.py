"""Forest route [P VI-C]: 9 waypoints on scanned terrain, from a road-like start out and back, in ONE env.

The vehicle is dropped once at the start; each waypoint is one leg.  A leg ends
as an episode does (target reached, passed, time limit, or a terminal failure).
After reached / passed / time limit the next waypoint becomes the target
*without resetting the vehicle* (``Xt28Env.set_target``): the env's reset would
re-drop it.  A terminal failure (roll, chassis contact, off terrain) ends the
route; the waypoints left are counted as not reached.

Waypoints (ours; the paper's route is not published) on the shipped
``forest_route`` DEM (80 m x 80 m, centred on 0, 0, mean slope 12 deg): the
start sits on the flat lower-left corner (the road side), the route climbs
north-east along the slope's diagonal band, turns, and comes back parallel to
it, legs of 12-16 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from xt28_policy.experiments import figures
from xt28_policy.experiments.base import Context, Metric, Outcome
from xt28_policy.experiments.common import (
    EnvSpec,
    actor_in_process,
    build_terrain,
    episode_seed,
    fmt_pm,
    make_env,
)
from xt28_sim import constants, episode
from xt28_sim import reward as rewards
from xt28_sim.scan.shipped import role_name
from xt28_waypoints.route import LEG_STEPS, load_route, routes_dir

NAME = "route"
TITLE = "Forest route (9 waypoints)"
#: the shipped terrain of the route experiment, by its role (its name is the manifest's)
ROUTE_ROLE = "route"
FATAL = (episode.ROLL_LIMIT, episode.CHASSIS_CONTACT, episode.FELL_THROUGH, episode.OFF_TERRAIN)


#: The route file the demo drives too (xt28_waypoints/data/routes/forest_route.yaml).
_ROUTE = load_route(routes_dir() / "forest_route.yaml")
START = _ROUTE.start
WAYPOINTS = tuple(w.pose for w in _ROUTE.waypoints)


@dataclass(frozen=True)
class RouteConfig:
    """Attributes: n_waypoints: how many of :data:`WAYPOINTS` to drive; max_steps_per_leg: truncation of a leg."""

    n_waypoints: int = len(WAYPOINTS)
    max_steps_per_leg: int = LEG_STEPS


FULL = RouteConfig()
QUICK = RouteConfig(n_waypoints=2, max_steps_per_leg=25)
PAPER = {"reached": "6 / 9", "return": "0.60 ± 0.12", "overspeed": "≤ 0.37 m/s"}


@dataclass(frozen=True)
class Leg:
    """One leg: waypoint index, end reason, normalised return, steps, top speed [m/s], path (n, 2) [m]."""

    index: int
    reason: str
    normalised_return: float
    steps: int
    speed_max_mps: float
    xy: np.ndarray

    def row(self) -> dict:
        return {"leg": self.index + 1, "reason": self.reason, "reached": int(self.reason == episode.TARGET_REACHED),
                "normalised_return": f"{self.normalised_return:.5f}", "steps": self.steps,
                "speed_max_mps": f"{self.speed_max_mps:.3f}"}


def drive_route(env, actor, start: episode.Pose2D, waypoints: tuple[episode.Pose2D, ...], seed: int) -> list[Leg]:
    """Drive the waypoints in order in one env (one drop at ``start``); legs after a terminal failure are absent."""
    obs, _ = env.reset(seed=seed, options={"start": start, "target": waypoints[0]})
    legs = []
    for i, wp in enumerate(waypoints):
        if i:
            obs = env.set_target(wp)
        xy, speed, total = [env.snapshot.ref_xyz[:2].copy()], [0.0], 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(np.asarray(actor(obs), dtype=np.float32).reshape(-1))
            total += reward
            xy.append(env.snapshot.ref_xyz[:2].copy())
            speed.append(info["speed_mps"])
            if terminated or truncated:
                break
        legs.append(Leg(i, info["reason"], total / env.max_return, env.steps, float(max(speed)), np.asarray(xy)))
        if info["reason"] in FATAL:
            break
    return legs


def run(ctx: Context) -> Outcome:
    cfg = QUICK if ctx.quick else FULL
    key, dem = ctx.scanned_terrain(role_name(ROUTE_ROLE))
    env = make_env(EnvSpec(key, max_steps=cfg.max_steps_per_leg, dem=dem))
    terrain = build_terrain(key)  # (cached)
    waypoints = WAYPOINTS[: cfg.n_waypoints]
    try:
        legs = drive_route(env, actor_in_process(ctx.actor_spec), START, waypoints, episode_seed(ctx.seed, NAME, 0))
    finally:
        env.close()
    reached = sum(leg.reason == episode.TARGET_REACHED for leg in legs)
    top = max(leg.speed_max_mps for leg in legs)
    metrics = [
        Metric("reached", "waypoints reached", f"{reached} / {len(waypoints)}", PAPER["reached"]),
        Metric("return", "normalised return per leg", fmt_pm(leg.normalised_return for leg in legs),
               PAPER["return"]),
        Metric("overspeed", "top speed above the 0.8 m/s limit",
               f"{max(0.0, top - rewards.V_LIM_MPS):.2f} m/s (top {top:.2f} m/s)", PAPER["overspeed"]),
        Metric("legs", "leg ends", ", ".join(f"{leg.index + 1}: {leg.reason}" for leg in legs)),
    ]
    _figure(ctx, terrain, waypoints, legs)
    return Outcome(metrics, [], {"legs": [leg.row() for leg in legs]}, ["route.png"],
                   f"terrain `{key}`; start ({START.x:g}, {START.y:g}) heading {math.degrees(START.heading):g}°; "
                   f"{len(waypoints)} waypoints in one env (targets switched without reset); "
                   f"{cfg.max_steps_per_leg} steps per leg max.", n_episodes=len(legs))


def _figure(ctx: Context, terrain, waypoints, legs: list[Leg]) -> None:
    fig, ax = figures.plt.subplots(figsize=(7, 6.4))
    pts = np.array([[p.x, p.y] for p in (START, *waypoints)])
    lo, hi = pts.min(axis=0) - 6.0, pts.max(axis=0) + 6.0
    figures.terrain_background(ax, terrain, (lo[0], hi[0], lo[1], hi[1]), step=2)
    ax.contour(*_grid(terrain), terrain.heights[::4, ::4], levels=15, colors="k", linewidths=0.3, alpha=0.5)
    lc = None
    for leg in legs:
        speeds = np.r_[0.0, np.linalg.norm(np.diff(leg.xy, axis=0), axis=1) * constants.RATES.control_hz]
        lc = figures.coloured_path(ax, leg.xy, speeds, "plasma", 0.0, 1.2, lw=2.5)
    if lc is not None:
        fig.colorbar(lc, ax=ax, label="speed [m/s]", shrink=0.8)
    figures.pose_arrow(ax, START, "black", 2.5, 0.3)
    done = {leg.index: leg.reason for leg in legs}
    for i, wp in enumerate(waypoints):
        ok = done.get(i) == episode.TARGET_REACHED
        figures.pose_arrow(ax, wp, "tab:green" if ok else "tab:red", 2.5, 0.3)
        ax.annotate(str(i + 1), (wp.x, wp.y), xytext=(4, 4), textcoords="offset points", fontsize=9, weight="bold")
    ax.set_title("forest route: waypoints (green reached, red missed), path by speed", fontsize=10)
    figures.save(fig, ctx.out_dir / "route.png")


def _grid(terrain) -> tuple[np.ndarray, np.ndarray]:
    x0, x1, y0, y1 = terrain.extent
    rows, cols = terrain.heights[::4, ::4].shape
    return np.meshgrid(np.linspace(x0, x1, cols), np.linspace(y0, y1, rows))
