"""The PyBullet world: one physics client, the terrain height field and boulder bodies.

The world knows nothing of the vehicle; :mod:`xt28_sim.vehicle` adds it.  All
calls pass ``physicsClientId`` so several worlds can live in one process.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from xt28_sim.constants import RATES
from xt28_sim.terrain import Boulder, Terrain

#: PyBullet's friction is the product of the two bodies' coefficients; the
#: ground has 1 so that the wheels' coefficient is the contact's mu.
GROUND_FRICTION_FACTOR = 1.0
#: Solver settings: PyBullet's 50 iterations, with an early exit only once the residual is 1e-6.
#: The friction of a rolling wheel converges slowly: with 30 iterations and an exit at 1e-3 (a third
#: cheaper) wheels in contact read 7 % slip while rolling straight on lesson-1 ground with next to no
#: torque (stick-slip of an unconverged friction impulse at every physics step); with these 0.7 %.
SOLVER_ITERATIONS = 50
SOLVER_RESIDUAL = 1e-6


#: collision shapes each new client makes first, and never uses: PyBullet's shape pool doubles when its last
#: slot is taken, and each doubling with a height field in the pool took ~0.25 s (PyBullet 3.2.7, measured:
#: at shapes 1, 3, 7, 15, ... after the field; two of them while a vehicle's shapes were made, one every few
#: episodes of boulders).  With these taken up front (~1 ms) the field sits at slot 255 and the next doubling
#: comes 256 shapes later: an environment is made in ~0.5 s less, and its first ~60 episodes with boulders
#: reset without one.
SHAPE_POOL_RESERVE = 255


def connect() -> int:
    """A new headless physics client at the project's physics rate (its shape pool reserved, see
    :data:`SHAPE_POOL_RESERVE`)."""
    cid = p.connect(p.DIRECT)
    for _ in range(SHAPE_POOL_RESERVE):
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.01, physicsClientId=cid)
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
