"""The PyBullet world: one physics client, the terrain height field and boulder bodies.

The world knows nothing of the vehicle; :mod:`xt28_sim.vehicle` adds it.  All
calls pass ``physicsClientId`` so several worlds can live in one process.

A height field is the dearest part of an environment: PyBullet takes ~1 s and
~300 MB for a lesson's 700 x 700 grid (its internal-edge table of the
triangles), far more than the vehicle and the boulders.  So a closed
environment's world (:func:`open_world`, :func:`close_world`) is kept, up to
:data:`POOL_WORLDS` of them per process, for the next environment on the same
terrain: with every body but the terrain's own removed and the world's
settings applied again, it is what a new client would be (tested: the same
episodes, bit for bit).  By default a world of another terrain disconnects the
kept ones before it is built, so a process never holds more worlds than it had
open at once (a worker running one episode task after another keeps one);
:data:`POOL_EVICTION_ENV` = ``oldest`` keeps them instead, the oldest going
first beyond :data:`POOL_WORLDS`: for a process that comes back to terrains it
left (a test suite, a notebook alternating terrains), at ~300 MB per kept world.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import threading

import numpy as np
import pybullet as p

from xt28_sim.constants import RATES
from xt28_sim.errors import ConfigError
from xt28_sim.terrain import Boulder, Terrain

#: PyBullet's friction is the product of the two bodies' coefficients; the
#: ground has 1 so that the wheels' coefficient is the contact's mu.
GROUND_FRICTION_FACTOR = 1.0
#: Solver settings: PyBullet's 50 iterations, with an early exit only once the residual is 1e-6 (a rolling
#: wheel's friction converges slowly; why: ``docs/design_notes.md``, "Solver settings").
SOLVER_ITERATIONS = 50
SOLVER_RESIDUAL = 1e-6


#: collision shapes each new client makes first, and never uses, so that PyBullet's shape pool does not double
#: (~0.25 s each with a height field in it) while vehicles and boulders are made (``docs/design_notes.md``,
#: "PyBullet's shape pool").
SHAPE_POOL_RESERVE = 255


def connect() -> int:
    """A new headless physics client at the project's physics rate (its shape pool reserved, see
    :data:`SHAPE_POOL_RESERVE`)."""
    cid = p.connect(p.DIRECT)
    for _ in range(SHAPE_POOL_RESERVE):
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.01, physicsClientId=cid)
    return configure(cid)


def configure(cid: int) -> int:
    """Gravity and the solver settings of every world (a new client's, and a pooled one's again)."""
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setPhysicsEngineParameter(
        fixedTimeStep=RATES.physics_dt_s,
        numSubSteps=0,
        numSolverIterations=SOLVER_ITERATIONS,
        solverResidualThreshold=SOLVER_RESIDUAL,
        physicsClientId=cid,
    )
    return cid


def build_heightfield(cid: int, terrain: Terrain, visual: bool = False, replace_shape: int = -1) -> tuple[int, int]:
    """Create (or replace in place) the terrain's height field; returns (body id, shape id).

    PyBullet centres a height field on its bounding box, so the body is placed at
    the grid's centre in x, y and half-way between its lowest and highest sample.
    Without ``visual`` the body gets an invisible placeholder visual: PyBullet
    would otherwise build a render mesh of the whole field (about 165 MB for
    700 x 700), which only pictures need.
    """
    rows, cols = terrain.shape
    kwargs = dict(
        shapeType=p.GEOM_HEIGHTFIELD,
        meshScale=[terrain.resolution_m, terrain.resolution_m, 1.0],
        heightfieldData=terrain.heights.ravel(),
        numHeightfieldRows=cols,  # PyBullet: samples along x
        numHeightfieldColumns=rows,
        physicsClientId=cid,
    )
    if replace_shape >= 0:
        kwargs["replaceHeightfieldIndex"] = replace_shape
    shape = p.createCollisionShape(**kwargs)
    cx, cy = terrain.centre_xy
    cz = 0.5 * (terrain.heights.min() + terrain.heights.max())
    placeholder = -1 if visual else p.createVisualShape(
        p.GEOM_BOX, halfExtents=[0.01] * 3, rgbaColor=[0, 0, 0, 0], physicsClientId=cid
    )
    body = p.createMultiBody(0, shape, placeholder, basePosition=[cx, cy, cz], physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=GROUND_FRICTION_FACTOR, restitution=0.0, physicsClientId=cid)
    if visual:
        p.changeVisualShape(body, -1, rgbaColor=[0.55, 0.5, 0.38, 1.0], physicsClientId=cid)
    return body, shape


def add_boulders(cid: int, boulders: list[Boulder]) -> list[int]:
    """Static convex bodies for ``boulders``; returns their body ids."""
    ids = []
    for b in boulders:
        verts = b.mesh_vertices()
        col = p.createCollisionShape(p.GEOM_MESH, vertices=verts.tolist(), physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_MESH, vertices=verts.tolist(), indices=Boulder.mesh_triangles().ravel().tolist(),
            rgbaColor=[0.45, 0.45, 0.47, 1.0], physicsClientId=cid,
        )
        body = p.createMultiBody(0, col, vis, basePosition=[b.x, b.y, b.base_z], physicsClientId=cid)
        p.changeDynamics(body, -1, lateralFriction=GROUND_FRICTION_FACTOR, restitution=0.0, physicsClientId=cid)
        ids.append(body)
    return ids


def remove_bodies(cid: int, bodies: list[int]) -> None:
    for body in bodies:
        p.removeBody(body, physicsClientId=cid)


def surface_height(cid: int, x: float, y: float, top: float = 1e3) -> float:
    """Height of the first surface under (x, y) by a ray test (nan when it hits nothing)."""
    hit = p.rayTest([x, y, top], [x, y, -top], physicsClientId=cid)[0]
    return float(hit[3][2]) if hit[0] >= 0 else float(np.nan)


# ---------------------------------------------------------------------------- worlds kept for reuse
#: environment variable: how many closed worlds a process keeps for reuse (0: none, every world is disconnected)
POOL_WORLDS_ENV = "XT28_POOL_WORLDS"
#: closed worlds kept per process by default: a training lesson's in-process envs and its evaluation env (each
#: ~300 MB for a 700 x 700 field while kept, until the process closes them or opens a world of another terrain)
POOL_WORLDS = 3
#: environment variable: when kept worlds go: "on-miss" (the default: all of them, before a world of another terrain
#: is built) or "oldest" (only beyond :func:`pool_size`, the oldest first)
POOL_EVICTION_ENV = "XT28_POOL_EVICTION"
POOL_EVICTIONS = ("on-miss", "oldest")


@dataclasses.dataclass(eq=False)
class World:
    """A physics client holding a terrain's height field and the terrain's own boulders.

    ``vehicle_shapes``: the shapes a :class:`~xt28_sim.vehicle.Vehicle` made in this client, for the next
    vehicle built in it (PyBullet keeps every shape until the client disconnects)."""

    cid: int
    ground: int
    boulder_bodies: list[int]
    key: tuple
    vehicle_shapes: dict = dataclasses.field(default_factory=dict)
    pid: int = dataclasses.field(default_factory=os.getpid)


_pool: list[World] = []  # closed worlds, the oldest first
_pool_lock = threading.Lock()


def pool_size() -> int:
    """How many closed worlds this process keeps (:data:`POOL_WORLDS_ENV`, else :data:`POOL_WORLDS`)."""
    value = os.environ.get(POOL_WORLDS_ENV, "").strip()
    if not value:
        return POOL_WORLDS
    try:
        n = int(value)
    except ValueError:
        n = -1
    if n < 0:
        raise ConfigError(f"{POOL_WORLDS_ENV} must be a whole number of worlds >= 0, got {value!r}")
    return n


def pool_eviction() -> str:
    """When this process's kept worlds are disconnected (:data:`POOL_EVICTION_ENV`, one of :data:`POOL_EVICTIONS`;
    default "on-miss")."""
    value = os.environ.get(POOL_EVICTION_ENV, "").strip() or POOL_EVICTIONS[0]
    if value not in POOL_EVICTIONS:
        raise ConfigError(f"{POOL_EVICTION_ENV} must be one of {', '.join(POOL_EVICTIONS)}, got {value!r}")
    return value


def terrain_key(terrain: Terrain, visual: bool = False) -> tuple:
    """What makes two worlds the same: the grid's samples (a digest), spacing, origin and boulders."""
    digest = hashlib.blake2b(np.ascontiguousarray(terrain.heights).view(np.uint8), digest_size=16).hexdigest()
    boulders = tuple(dataclasses.astuple(b) for b in terrain.boulders)
    return (bool(visual), terrain.shape, digest, float(terrain.resolution_m), tuple(terrain.origin_xy), boulders)


def open_world(terrain: Terrain, visual: bool = False) -> World:
    """A world of ``terrain``: a kept one of the same terrain if this process has one, else (the kept worlds
    disconnected first, unless :func:`pool_eviction` is "oldest") a new client with its height field and boulders
    (``visual``: with the field's render mesh, for pictures)."""
    pool_size()  # (a bad XT28_POOL_WORLDS is refused here, when an env is made, not when it is closed)
    eviction = pool_eviction()
    key = terrain_key(terrain, visual)
    with _pool_lock:
        _pool[:] = [w for w in _pool if w.pid == os.getpid()]  # (a forked child's copies are its parent's)
        found = next((w for w in reversed(_pool) if w.key == key), None)
        if found is not None:
            _pool.remove(found)
    if found is not None and _intact(found):
        configure(found.cid)
        return found
    if eviction == "on-miss":
        clear_pool()  # (never more worlds than this process had open at once)
    cid = connect()
    ground, _ = build_heightfield(cid, terrain, visual=visual)
    return World(cid, ground, add_boulders(cid, terrain.boulders), key)


def close_world(world: World) -> None:
    """Done with ``world``: every body but the terrain's own and every constraint removed, it is kept for the
    next :func:`open_world` of its terrain (the oldest kept one disconnected beyond :func:`pool_size`), or
    disconnected when none are kept."""
    if world.pid != os.getpid():
        return  # (a forked child's copy of its parent's world: the parent's to close)
    try:
        keep = pool_size()
    except ConfigError:
        _disconnect(world)
        raise
    if keep == 0:
        _disconnect(world)
        return
    try:
        _clear(world)
    except p.error:  # (disconnected by someone else, or half cleared: not kept)
        _disconnect(world)
        return
    with _pool_lock:
        _pool[:] = [w for w in _pool if w.pid == os.getpid()]  # (a forked child's copies are its parent's)
        _pool.append(world)
        evicted = _pool[:-keep] if len(_pool) > keep else []
        del _pool[: len(evicted)]
    for old in evicted:
        _disconnect(old)


def clear_pool() -> None:
    """Disconnect every kept world of this process (a forked child's copies are only dropped)."""
    with _pool_lock:
        kept = list(_pool)
        _pool.clear()
    for old in kept:
        if old.pid == os.getpid():
            _disconnect(old)


def _intact(world: World) -> bool:
    """A kept world is still its own: connected, with only the terrain's bodies (a client disconnected behind the
    pool's back hands its id to the next client that connects)."""
    try:
        return p.getNumBodies(physicsClientId=world.cid) == 1 + len(world.boulder_bodies)
    except p.error:  # (not connected)
        return False


def _clear(world: World) -> None:
    """Remove what was added to ``world`` since it was opened; then a collision pass drops their contact pairs."""
    cid = world.cid
    own = {world.ground, *world.boulder_bodies}
    for body in [p.getBodyUniqueId(i, physicsClientId=cid) for i in range(p.getNumBodies(physicsClientId=cid))]:
        if body not in own:
            p.removeBody(body, physicsClientId=cid)
    for c in [p.getConstraintUniqueId(i, physicsClientId=cid) for i in range(p.getNumConstraints(physicsClientId=cid))]:
        p.removeConstraint(c, physicsClientId=cid)
    p.performCollisionDetection(physicsClientId=cid)


def _disconnect(world: World) -> None:
    try:
        p.disconnect(world.cid)
    except p.error:
        pass
