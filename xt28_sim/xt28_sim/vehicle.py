"""The Xt28 as a PyBullet multibody, its actuators and its raw sensor readings.

Links, in creation order (``Vehicle.joints`` maps them to PyBullet's indices,
in the order of :data:`constants.ACTUATED_JOINTS`): base = front frame (its
link frame is the paper's reference frame), 0 middle
frame and 1 rear frame on the two articulation (yaw) joints, 2-7 the six
suspension arms (hinges about the lateral axis; joint angle = arm angle below
the horizontal, arms trailing), 8-13 the six sphere wheels on hinge motors, and
an optional 14: a fixed load on the bunk.

Control (docs/specification.md §2-3):
* articulation: P controller on the angle, target speed capped, 50 kN m; the
  joint axes point down, so that positive angles on both joints turn the
  vehicle left (counter-clockwise, REP-103);
* suspension: hydro-pneumatic cylinders.  A P controller moves each cylinder's
  servo reference ``s_ref`` towards the commanded piston length (speed = gain x
  error, capped at 0.25 m/s), and the cylinder pushes with
  ``F = F_hold(theta) + k (s_ref - s) - c ds/dt``, clipped to the 270 kN limit:
  the gas spring ``k`` and orifice damping ``c`` of ``constants`` (the piston
  follows its reference compliantly, as a sprung cylinder does), and the hold
  force ``F_hold`` that carries the wheel's level static load
  (:func:`suspension.hold_torque_scale`), so that the level machine at rest
  stands with its pistons at their references.  The force acts on the arm as
  the hinge torque ``F ds/dtheta`` (virtual work), set at every 60 Hz physics
  step (an explicit law: stable at 60 Hz with a wide margin, see
  :func:`suspension_step_margin`), not PyBullet's position motor (why:
  ``docs/design_notes.md``, "Suspension");
* wheels: the commanded torque, set at every 60 Hz physics step, clamped so
  that the wheel accelerates no further once it turns at 1.5 rad/s (see
  :meth:`Vehicle.step`).
The articulation's P controller updates its motor speed targets at the 12 Hz
control rate; the suspension's runs at every physics step.

Sensing (:meth:`Vehicle.take_wheel_readings`): wheel loads, longitudinal slip and
slip angle are read at every physics sub-step from the contact points (normal
forces and normals) and the wheels' 3-D velocities (definitions in
:mod:`xt28_sim.sensors`), and reported as their means over the control period.

The sub-step loop (suspension law, wheel motors, joint reads, work, sensing) runs as
compiled code inside PyBullet's step where a C compiler has built it
(:mod:`xt28_sim.native`): the arithmetic of :meth:`Vehicle._step_python`, which
stays the reference, to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from xt28_msgs_py import pistons
from xt28_sim import constants, native, sensors, suspension
from xt28_sim.errors import ConfigError, require

BASE = -1
# Creation order of the links (PyBullet renumbers them depth-first; the
# vehicle maps these to its own indices after building).
MIDDLE, REAR = 0, 1
ARM_LINKS = tuple(range(2, 8))
WHEEL_LINKS = tuple(range(8, 14))
LOAD_LINK = 14

_REF = np.array([constants.REFERENCE_X_M, 0.0, 0.0])
_COM_FROM_REF = np.array(constants.FRAME_COM_M["front"]) - _REF  # front-frame centre of mass in the reference frame
_FRAME_ORIGIN = {  # link-frame origins in the layout frame
    "front": _REF,
    "middle": np.array([constants.ARTICULATION_X_M["articulation_front"], 0.0, 0.0]),
    "rear": np.array([constants.ARTICULATION_X_M["articulation_rear"], 0.0, 0.0]),
}

# Per-joint power bounds for W_max (the energy term's normaliser): motor limit x top speed.
_ARM_SPEED_MAX = constants.PISTON_MAX_SPEED_MPS / float(
    np.min(np.abs(pistons.lever_arm(pistons.ARM_ANGLE_TABLE_RAD))))
POWER_BOUND_W = (
    2 * constants.ARTICULATION_TORQUE_LIMIT_NM * constants.ARTICULATION_MAX_SPEED_RADPS
    + constants.N_WHEELS * constants.ACTUATOR_FORCE_LIMIT_N * constants.PISTON_MAX_SPEED_MPS
    + constants.N_WHEELS * constants.WHEEL_TORQUE_LIMIT_NM * constants.WHEEL_SPEED_LIMIT_RADPS
)


@dataclass(frozen=True)
class VehicleParams:
    """Domain parameters of one vehicle.

    Attributes:
        friction: tyre-ground friction coefficient mu [-], >= 0 (training: 0.7).
        load_kg: extra load on the bunk [kg], 0 to 10 000.
    """

    friction: float = constants.DEFAULT_FRICTION
    load_kg: float = 0.0

    def __post_init__(self) -> None:
        require(
            np.isfinite(self.friction) and self.friction >= 0.0,
            ConfigError,
            f"friction must be a finite coefficient >= 0, got {self.friction!r}",
        )
        require(
            np.isfinite(self.load_kg) and 0.0 <= self.load_kg <= constants.MAX_BUNK_LOAD_KG,
            ConfigError,
            f"load_kg must be in [0, {constants.MAX_BUNK_LOAD_KG:.0f}] kg, got {self.load_kg!r}",
        )

    @property
    def total_mass_kg(self) -> float:
        return constants.TOTAL_MASS_KG + self.load_kg


#: A contact point counts when the bodies are closer than this [m] (PyBullet also reports points up to
#: ~2 cm apart, inside its contact margin).
CONTACT_DISTANCE_M = 1e-3
#: Contact points farther apart than this [m] are left out of the constraint solver (PyBullet's
#: ``contactProcessingThreshold``, set on the wheels and frames; a pair takes the smaller of its two bodies'): the
#: speculative points of the height field's neighbouring triangles were most of the physics, and the sensors read
#: the same without them (the measurements: ``docs/design_notes.md``, "Contact points the solver sees").
SOLVER_CONTACT_DISTANCE_M = 0.01
#: Fields of a PyBullet contact point (``getContactPoints``): body A's link, the point on A, the normal on B
#: (out of B, towards A), the distance (negative: penetration) and the normal force.
CP_LINK_A, CP_POSITION_ON_A, CP_NORMAL_ON_B, CP_DISTANCE, CP_NORMAL_FORCE = 3, 5, 7, 8, 9
#: Fields of a PyBullet joint's info (``getJointInfo``): its name (bytes) and its first velocity DoF's index (uIndex)
JI_NAME, JI_VELOCITY_INDEX = 1, 4
# The cylinder pin geometry (xt28_msgs_py.pistons), for the per-step law on floats.
_PIN_CX, _PIN_CZ = constants.ACTUATOR_CHASSIS_PIN_M
_PIN_A = constants.ACTUATOR_ARM_PIN_M
_PISTON_GAIN_DT = constants.PISTON_GAIN_PER_S * constants.RATES.physics_dt_s  # the P controller per physics step
_PISTON_STEP_MAX_M = constants.PISTON_MAX_SPEED_MPS * constants.RATES.physics_dt_s
_K_SPRING, _C_DAMPER = constants.SUSPENSION_STIFFNESS_N_PER_M, constants.SUSPENSION_DAMPING_N_S_PER_M


def suspension_step_margin(dt_s: float = constants.RATES.physics_dt_s) -> float:
    """Stability margin of the explicit suspension law at the physics step: the worst case over the
    stroke of 4 - (a + 2 b) for a wheel in the air (its arm swinging freely on the gas spring), with
    a = k_theta dt^2 / I and b = c_theta dt / I, k_theta and c_theta the spring and damper through the
    lever arm squared and I the arm and wheel's inertia about the hinge.  Semi-implicit Euler on
    x'' = -(k x + c x') / I is stable for 0 < b < 2 and a + 2 b < 4 (Jury's test); > 0 means stable."""
    inertia = (
        constants.MASS_WHEEL_KG * constants.ARM_LENGTH_M**2 + constants.MASS_ARM_KG * constants.ARM_LENGTH_M**2 / 3.0
    )
    lever = pistons.lever_arm(pistons.ARM_ANGLE_TABLE_RAD)
    a = constants.SUSPENSION_STIFFNESS_N_PER_M * lever**2 * dt_s**2 / inertia
    b = constants.SUSPENSION_DAMPING_N_S_PER_M * lever**2 * dt_s / inertia
    if np.any(b >= 2.0):
        return float(2.0 - b.max())
    return float(np.min(4.0 - (a + 2.0 * b)))


_FRAME_RGBA = (0.85, 0.6, 0.1, 1.0)
_ARM_CENTRE = [-0.5 * constants.ARM_LENGTH_M, 0.0, 0.0]  # the arm box's centre from its hinge
_LOAD_HALF_M = [1.5, 0.9, 0.5]  # the bunk load's box (half extents)


@dataclass(frozen=True)
class _Link:
    """One link of the multibody as ``p.createMultiBody`` takes it."""

    mass: float
    collision: int
    visual: int
    position: list  # joint frame in the parent's frame
    com: list  # inertial frame in the link frame
    parent: int  # PyBullet link index + 1 (0: the base)
    joint_type: int
    axis: list


@dataclass
class StepReadings:
    """What the actuators did over one control step (accumulated over the physics sub-steps)."""

    work_j: float  # sum over joints and sub-steps of |torque * speed| * dt [J]
    max_wheel_speed_radps: float  # largest |wheel joint speed| seen in the step


@dataclass
class WheelReadings:
    """The wheels' contact with the ground, as means over the physics sub-steps of a control period.

    Attributes:
        load_n: (6,) normal load [N] (0 for a sub-step without contact).
        slip: (6,) longitudinal slip [-]; slip_angle: (6,) [rad] (0 without contact).
        chassis_contact: a chassis frame touched something in one of the sub-steps.
    """

    load_n: np.ndarray
    slip: np.ndarray
    slip_angle: np.ndarray
    chassis_contact: bool


def _quat(yaw: float) -> list[float]:
    return list(p.getQuaternionFromEuler([0.0, 0.0, yaw]))


class Vehicle:
    """The Xt28 multibody in a PyBullet client; see the module docstring for links and control."""

    def __init__(self, cid: int, params: VehicleParams = VehicleParams(), shapes: dict | None = None):
        """``shapes``: the collision and visual shapes of an earlier Vehicle in the same client, to build a
        new body from (PyBullet keeps every shape it creates until the client disconnects)."""
        self.cid = cid
        self.params = params
        #: the shape ids this body was built from, reusable by a next Vehicle in the same client
        self.shapes: dict = {} if shapes is None else shapes
        self.body = self._build()
        # PyBullet names joints "joint<k>" by creation order k (1-based) but
        # renumbers links depth-first: map creation order -> link index.
        order = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=cid)):
            name = p.getJointInfo(self.body, j, physicsClientId=cid)[JI_NAME].decode()
            order[int(name.removeprefix("joint")) - 1] = j
        #: link/joint indices in ACTUATED_JOINTS order (2 articulation, 6 arms, 6 wheels)
        self.joints = tuple(order[k] for k in range(14))
        self.middle, self.rear = order[MIDDLE], order[REAR]
        self.arm_links = tuple(order[k] for k in ARM_LINKS)
        self.wheel_links = tuple(order[k] for k in WHEEL_LINKS)
        self.chassis_links = (BASE, self.middle, self.rear)
        self.load_link = order.get(LOAD_LINK)
        self._wheel_index = {link: k for k, link in enumerate(self.wheel_links)}
        self._configure()
        self.action = np.zeros(constants.N_ACTIONS)
        self._art_target = np.zeros(2)
        self._piston_target = np.full(constants.N_WHEELS, pistons.piston_length(constants.ARM_ANGLE_MID_RAD))
        #: the cylinders' servo references s_ref [m] (module docstring), one per wheel
        self._servo_ref = self._piston_target.tolist()
        #: (N_i - m_hang g) L per wheel: the hold torque is this times cos(theta) [N m]
        self._hold = suspension.hold_torque_scale(params.load_kg).tolist()
        #: level static loads [N] and their share of the weight, wheel order
        self.static_loads_n = suspension.static_wheel_loads(params.load_kg)
        self.static_loads = self.static_loads_n / (params.total_mass_kg * constants.GRAVITY_MPS2)
        self._wheel_torque = np.zeros(constants.N_WHEELS)
        self.applied_wheel_torque = np.zeros(constants.N_WHEELS)
        self.braked = False
        #: with the parking brake on: the wheel angles it holds [rad] (None: off)
        self._parked_at: list[float] | None = None
        self.q = np.zeros(14)
        self.qd = np.zeros(14)
        self.tau = np.zeros(14)
        self._piston_length = pistons.piston_length(self.q[2:8])
        self._arm_states = [(0.0, 0.0)] * constants.N_WHEELS
        self._clear_sensing()
        # the last sensing (a physics step's): the Python loop keeps PyBullet's tuples and derives the rest when
        # asked; the plugin gives the derived parts
        self._last_contacts: tuple = ()
        self._last_links: tuple = ()
        self._last_axles: list = []
        self._last_frames: tuple[list, list] | None = ([], [])
        self._last_points: tuple[list, list] | None = ([], [])
        #: the block of the compiled sub-step loop (:mod:`xt28_sim.native`), or None: the Python loop runs
        self._block = self._native_block()

    # ------------------------------------------------------------------ build
    def _build(self) -> int:
        """Create the multibody: the front frame as the base, then :meth:`_links` (PyBullet's order)."""
        shapes = self._shapes()
        links = self._links(shapes)
        fo = _FRAME_ORIGIN
        n = len(links)
        return p.createMultiBody(
            baseMass=constants.MASS_FRONT_FRAME_KG,
            baseCollisionShapeIndex=shapes["front"][0],
            baseVisualShapeIndex=shapes["front"][1],
            basePosition=[0, 0, 3],
            baseInertialFramePosition=(np.array(constants.FRAME_COM_M["front"]) - fo["front"]).tolist(),
            linkMasses=[k.mass for k in links],
            linkCollisionShapeIndices=[k.collision for k in links],
            linkVisualShapeIndices=[k.visual for k in links],
            linkPositions=[k.position for k in links],
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[k.com for k in links],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[k.parent for k in links],
            linkJointTypes=[k.joint_type for k in links],
            linkJointAxis=[k.axis for k in links],
            physicsClientId=self.cid,
        )

    def _shapes(self) -> dict[str, tuple[int, int]]:
        """(collision, visual) shape of each part: front (its visual with the cabin), middle, rear, arm,
        wheel and, with a load, load.  Created once per physics client (kept in :attr:`shapes`), in a fixed
        order."""
        cid, cache = self.cid, self.shapes

        def cached(key: str, make):
            if key not in cache:
                cache[key] = make()
            return cache[key]

        def frame_box(frame: str) -> tuple[int, int]:
            x0, x1, hw, z0, z1 = constants.FRAME_BOX_M[frame]
            half = [0.5 * (x1 - x0), hw, 0.5 * (z1 - z0)]
            centre = (np.array([0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)]) - _FRAME_ORIGIN[frame]).tolist()
            col = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=half, collisionFramePosition=centre, physicsClientId=cid
            )
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, visualFramePosition=centre, rgbaColor=_FRAME_RGBA, physicsClientId=cid
            )
            return col, vis

        def front_visual() -> int:  # the frame box with the cabin on top
            x0, x1, hw, z0, z1 = constants.FRAME_BOX_M["front"]
            cab_half = [0.5 * (constants.CABIN_X_M[1] - constants.CABIN_X_M[0]), 0.65, 0.75]
            cab_centre = [0.5 * sum(constants.CABIN_X_M) - _REF[0], 0.0, z1 + 0.75]
            frame_centre = [0.5 * (x0 + x1) - _REF[0], 0.0, 0.5 * (z0 + z1)]
            return p.createVisualShapeArray(
                shapeTypes=[p.GEOM_BOX, p.GEOM_BOX],
                halfExtents=[[0.5 * (x1 - x0), hw, 0.5 * (z1 - z0)], cab_half],
                visualFramePositions=[frame_centre, cab_centre],
                rgbaColors=[list(_FRAME_RGBA), [0.3, 0.45, 0.6, 1.0]],
                physicsClientId=cid,
            )

        def box(half, centre, rgba) -> tuple[int, int]:
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, collisionFramePosition=centre,
                                         physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, visualFramePosition=centre, rgbaColor=rgba,
                                      physicsClientId=cid)
            return col, vis

        def sphere(radius, rgba) -> tuple[int, int]:
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=rgba, physicsClientId=cid)
            return col, vis

        out = {"front": (cached("box_front", lambda: frame_box("front"))[0], cached("front_visual", front_visual))}
        out["middle"] = cached("box_middle", lambda: frame_box("middle"))
        out["rear"] = cached("box_rear", lambda: frame_box("rear"))
        out["arm"] = cached(
            "arm", lambda: box([0.5 * constants.ARM_LENGTH_M, 0.1, 0.1], _ARM_CENTRE, [0.2, 0.2, 0.2, 1])
        )
        out["wheel"] = cached("wheel", lambda: sphere(constants.WHEEL_RADIUS_M, [0.1, 0.1, 0.1, 1]))
        if self.params.load_kg > 0:
            out["load"] = cached("load", lambda: box(_LOAD_HALF_M, [0, 0, 0], [0.55, 0.35, 0.2, 1]))
        return out

    def _links(self, shapes: dict[str, tuple[int, int]]) -> list[_Link]:
        """The links in PyBullet's order (see the module's link indices): middle and rear frame on the yaw
        joints, the six trailing arms on their hinges, the six wheels on the arms' ends, the bunk load."""
        fo = _FRAME_ORIGIN

        def on(part: str, mass, position, com, parent, joint_type, axis) -> _Link:
            col, vis = shapes[part]
            return _Link(mass, col, vis, list(position), list(com), parent, joint_type, axis)

        links = [
            on("middle", constants.MASS_MIDDLE_FRAME_KG, fo["middle"] - fo["front"],
               np.array(constants.FRAME_COM_M["middle"]) - fo["middle"], 0, p.JOINT_REVOLUTE, [0, 0, -1]),
            on("rear", constants.MASS_REAR_FRAME_KG, fo["rear"] - fo["middle"],
               np.array(constants.FRAME_COM_M["rear"]) - fo["rear"], MIDDLE + 1, p.JOINT_REVOLUTE, [0, 0, -1]),
        ]
        frame_parent = {"front": 0, "middle": MIDDLE + 1, "rear": REAR + 1}
        for w in constants.WHEEL_POSITIONS:  # joint axis -y: a positive angle swings the trailing arm (and wheel) down
            frame = constants.WHEEL_FRAME[w]
            hinge = np.array(constants.ARM_HINGE_M[w]) - fo[frame]
            links.append(on("arm", constants.MASS_ARM_KG, hinge, _ARM_CENTRE, frame_parent[frame], p.JOINT_REVOLUTE,
                            [0, -1, 0]))
        for k in range(len(constants.WHEEL_POSITIONS)):
            links.append(
                on(
                    "wheel",
                    constants.MASS_WHEEL_KG,
                    [-constants.ARM_LENGTH_M, 0.0, 0.0],
                    [0, 0, 0],
                    ARM_LINKS[k] + 1,
                    p.JOINT_REVOLUTE,
                    [0, 1, 0],
                )
            )
        if self.params.load_kg > 0:
            links.append(
                on(
                    "load",
                    self.params.load_kg,
                    np.array(constants.BUNK_LOAD_POSITION_M) - fo["middle"],
                    [0, 0, 0],
                    MIDDLE + 1,
                    p.JOINT_FIXED,
                    [0, 0, 1],
                )
            )
        return links

    def _configure(self) -> None:
        cid, body = self.cid, self.body
        mu = self.params.friction
        for link_id in (*self.chassis_links, *self.wheel_links):
            p.changeDynamics(
                body, link_id, lateralFriction=mu, restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                contactProcessingThreshold=SOLVER_CONTACT_DISTANCE_M, physicsClientId=cid,
            )
        # Arms and load carry mass but touch nothing: the wheels and frames are the contact geometry.
        for link_id in (*self.arm_links, *(() if self.load_link is None else (self.load_link,))):
            p.setCollisionFilterGroupMask(body, link_id, 0, 0, physicsClientId=cid)
        # joint limits as rigid end stops (constants.END_STOP_TORQUE_NM)
        for j in (self.middle, self.rear):
            p.changeDynamics(
                body,
                j,
                jointLowerLimit=-constants.ARTICULATION_LIMIT_RAD,
                jointUpperLimit=constants.ARTICULATION_LIMIT_RAD,
                jointLimitForce=constants.END_STOP_TORQUE_NM,
                physicsClientId=cid,
            )
        for j in self.arm_links:
            p.changeDynamics(
                body, j, jointLowerLimit=constants.ARM_ANGLE_MIN_RAD, jointUpperLimit=constants.ARM_ANGLE_MAX_RAD,
                jointLimitForce=constants.END_STOP_TORQUE_NM, physicsClientId=cid,
            )
        # Wheels and suspension arms are torque-driven: switch off their default velocity motors.
        p.setJointMotorControlArray(
            body, self.wheel_links + self.arm_links, p.VELOCITY_CONTROL, forces=[0.0] * (2 * constants.N_WHEELS),
            physicsClientId=cid,
        )

    # --------------------------------------------------------------- commands
    def reset(self, position: np.ndarray, yaw: float, piston: np.ndarray | None = None) -> None:
        """Place the reference frame at ``position`` with ``yaw``, joints straight, pistons at ``piston``."""
        cid, body = self.cid, self.body
        quat = _quat(yaw)
        R = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        com = np.asarray(position, dtype=float) + R @ _COM_FROM_REF
        p.resetBasePositionAndOrientation(body, com.tolist(), quat, physicsClientId=cid)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        piston = (
            np.full(constants.N_WHEELS, pistons.piston_length(constants.ARM_ANGLE_MID_RAD))
            if piston is None
            else piston
        )
        q0 = np.zeros(14)
        q0[constants.ACTION_SUSPENSION] = pistons.arm_angle(piston)
        for k, j in enumerate(self.joints):
            p.resetJointState(body, j, float(q0[k]), 0.0, physicsClientId=cid)
        self._art_target[:] = 0.0
        self._piston_target[:] = piston
        self._servo_ref = np.asarray(piston, dtype=float).tolist()
        self._wheel_torque[:] = 0.0
        self.action[:] = 0.0
        self.read_joints()
        self._clear_sensing()

    def set_action(self, action: np.ndarray) -> None:
        """Map a validated action in [-1, 1]^14 to the controllers' targets and the wheel torques."""
        a = sensors.clip(action, -1.0, 1.0)
        self.action = a
        self._art_target = a[constants.ACTION_ARTICULATION] * constants.ARTICULATION_LIMIT_RAD
        self._piston_target = pistons.piston_length_of_action(a[constants.ACTION_SUSPENSION])
        self._wheel_torque = a[constants.ACTION_WHEELS] * constants.WHEEL_TORQUE_LIMIT_NM

    def set_targets(self, articulation_rad: np.ndarray, piston_m: np.ndarray, wheel_torque_nm: np.ndarray) -> None:
        """Set the controllers in physical units (used by settling and the classical controller)."""
        self._art_target = np.clip(
            articulation_rad, -constants.ARTICULATION_LIMIT_RAD, constants.ARTICULATION_LIMIT_RAD
        )
        self._piston_target = np.clip(piston_m, pistons.PISTON_MIN_M, pistons.PISTON_MAX_M)
        self._wheel_torque = np.clip(wheel_torque_nm, -constants.WHEEL_TORQUE_LIMIT_NM, constants.WHEEL_TORQUE_LIMIT_NM)

    def set_brake(self, on: bool, park: bool = False) -> None:
        """Brake the wheels, or release them to torque control.

        ``park=False``: velocity motors holding zero wheel speed with the motors' full torque (a start's
        settling: the wheels may still slide into place as the warm-up moves the arms).  ``park=True``, the
        parking brake of a safe stop: the wheels held at the angles where it came on (position motors, full
        torque) and the tyre contacts anchored (PyBullet friction anchors), so that a stopped vehicle stays
        put (< 1 cm in 10 s loaded, flat and 18 deg: ``tests/sim/test_sim_brake.py``; why both:
        ``docs/design_notes.md``, "Parking brake").
        """
        if self.braked and not on:
            p.setJointMotorControlArray(
                self.body,
                self.wheel_links,
                p.VELOCITY_CONTROL,
                forces=[0.0] * constants.N_WHEELS,
                physicsClientId=self.cid,
            )
        parked = on and park
        if parked != (self._parked_at is not None):
            for link in self.wheel_links:
                p.changeDynamics(self.body, link, frictionAnchor=int(parked), physicsClientId=self.cid)
            self._parked_at = ([s[0] for s in p.getJointStates(self.body, self.wheel_links, physicsClientId=self.cid)]
                               if parked else None)
        self.braked = on
        self._apply_joint_controllers()

    @property
    def parked(self) -> bool:
        """The parking brake is on (:meth:`set_brake` with ``park=True``)."""
        return self._parked_at is not None

    # ------------------------------------------------------------------ step
    def read_joints(self) -> None:
        """Refresh joint positions, speeds and motor torques (ACTUATED_JOINTS order)."""
        states = p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        self._keep_joints([s[0] for s in states], [s[1] for s in states], [s[3] for s in states])

    def _keep_joints(self, q: list, qd: list, tau: list) -> None:
        """Keep joint positions, speeds and torques (lists of floats, ACTUATED_JOINTS order), and the piston
        lengths at those positions (the controllers and the observation both need them)."""
        self._arm_states = list(zip(q[2:8], qd[2:8], strict=True))
        self.q = np.array(q)
        self.qd = np.array(qd)
        self.tau = np.array(tau)
        self._piston_length = pistons.piston_length(self.q[2:8])

    def _apply_joint_controllers(self) -> None:
        """The articulation's P controller, from the latest joint readings (and the wheel brakes).

        It runs at the control rate (12 Hz): the motors hold the commanded speed
        within their torque limits in between, which is a discrete P controller
        with gain x dt = 0.25 (stable, no overshoot).
        """
        # (on two floats: Python arithmetic, the same values as numpy's, at a fraction of its cost)
        k_art, v_art = constants.ARTICULATION_GAIN_PER_S, constants.ARTICULATION_MAX_SPEED_RADPS
        speeds = [min(max(k_art * (t - a), -v_art), v_art)
                  for t, a in zip(self._art_target.tolist(), self.q[0:2].tolist(), strict=True)]
        p.setJointMotorControlArray(
            self.body, self.joints[:2], p.VELOCITY_CONTROL, targetVelocities=speeds,
            forces=[constants.ARTICULATION_TORQUE_LIMIT_NM] * 2, physicsClientId=self.cid,
        )
        if self._parked_at is not None:  # hold the wheels' angles with the motors' full torque
            p.setJointMotorControlArray(
                self.body,
                self.wheel_links,
                p.POSITION_CONTROL,
                targetPositions=self._parked_at,
                targetVelocities=[0.0] * constants.N_WHEELS,
                forces=[constants.WHEEL_TORQUE_LIMIT_NM] * constants.N_WHEELS,
                positionGains=[1.0] * constants.N_WHEELS,
                velocityGains=[1.0] * constants.N_WHEELS,
                physicsClientId=self.cid,
            )
        elif self.braked:  # hold the wheels' speed at zero with the motors' full torque
            p.setJointMotorControlArray(
                self.body, self.wheel_links, p.VELOCITY_CONTROL, targetVelocities=[0.0] * constants.N_WHEELS,
                forces=[constants.WHEEL_TORQUE_LIMIT_NM] * constants.N_WHEELS, physicsClientId=self.cid,
            )

    def _suspension_torques(self, arm_states, targets: list[float]) -> list[float]:
        """The cylinders' hinge torques [N m] at the arms' states (PyBullet joint-state tuples), after
        moving the servo references one physics step towards the ``targets`` [m] (module docstring)."""
        step_max = _PISTON_STEP_MAX_M
        gain_dt, k, c, f_max = _PISTON_GAIN_DT, _K_SPRING, _C_DAMPER, constants.ACTUATOR_FORCE_LIMIT_N
        cx, cz, a = _PIN_CX, _PIN_CZ, _PIN_A
        refs, hold, cos, sin = self._servo_ref, self._hold, math.cos, math.sin
        torques = []
        for i in range(constants.N_WHEELS):
            theta, theta_dot = arm_states[i][0], arm_states[i][1]
            cos_t, sin_t = cos(theta), sin(theta)
            dx, dz = cx + a * cos_t, cz + a * sin_t
            length = (dx * dx + dz * dz) ** 0.5
            lever = a * (dz * cos_t - dx * sin_t) / length  # ds/dtheta
            move = gain_dt * (targets[i] - refs[i])  # the P controller's piston speed x dt, capped
            ref = refs[i] + (step_max if move > step_max else (-step_max if move < -step_max else move))
            refs[i] = ref
            force = hold[i] * cos_t / lever + k * (ref - length) - c * lever * theta_dot
            force = f_max if force > f_max else (-f_max if force < -f_max else force)
            torques.append(force * lever)
        return torques

    def step(self, substeps: int = constants.RATES.substeps) -> StepReadings:
        """Advance ``substeps`` physics steps under the current commands (:meth:`_step_python`, or the
        same in compiled code, :meth:`_step_native`, where :mod:`xt28_sim.native` has it)."""
        if self._block is not None:
            return self._step_native(substeps)
        return self._step_python(substeps)

    def _step_python(self, substeps: int) -> StepReadings:
        """Advance ``substeps`` physics steps under the current commands: the reference loop.

        At every physics step: the suspension law sets the arms' torques
        (:meth:`_suspension_torques`); the wheel motors are set (a wheel already
        faster than 1.5 rad/s in the torque's direction gets zero torque, the
        clamp; otherwise its motor is a velocity motor aiming at +-1.5 rad/s with
        the commanded torque as its force limit: below the limit it applies
        exactly the commanded torque, and it cannot push the wheel past the limit
        within a physics step); after the step the work of all 14 actuators,
        |torque x speed| dt, is integrated and the wheels' contact is sensed
        (:meth:`take_wheel_readings`).
        """
        cid, body, joints, arms = self.cid, self.body, self.joints, self.arm_links
        dt = constants.RATES.physics_dt_s
        braked = self.braked
        self._apply_joint_controllers()
        speeds = self.qd[8:14].tolist()
        work = 0.0
        max_w = 0.0
        set_motors, step_sim, get_states, torque_mode = (
            p.setJointMotorControlArray, p.stepSimulation, p.getJointStates, p.TORQUE_CONTROL
        )
        wheels = _WheelMotors(self._wheel_torque.tolist(), braked)
        fastest = max(map(abs, speeds))
        arm_states = self._arm_states
        piston_targets = self._piston_target.tolist()
        states = None
        for _ in range(substeps):
            arm_torques = self._suspension_torques(arm_states, piston_targets)
            set_motors(body, arms, torque_mode, forces=arm_torques, physicsClientId=cid)
            if not braked:
                wheels.send(self, speeds, fastest)
            step_sim(physicsClientId=cid)
            states = get_states(body, joints, physicsClientId=cid)
            arm_states = states[2:8]
            speeds = [s[1] for s in states[8:]]
            work += _actuator_power(states, arm_torques, wheels.forces) * dt
            fastest = max(map(abs, speeds))
            if fastest > max_w:
                max_w = fastest
            self._sense()
        if states is not None:
            self._end_period([s[0] for s in states], [s[1] for s in states], [s[3] for s in states], arm_torques,
                             wheels.forces)
        self.applied_wheel_torque = self.tau[8:14].copy()
        return StepReadings(work_j=work, max_wheel_speed_radps=max_w)

    def _end_period(self, q: list, qd: list, motor_tau: list, arm_torques: list, wheel_forces: list) -> None:
        """Keep the joints as the period's last physics step left them: positions, speeds, and the torques the
        actuators applied (the articulation's motors as they report, the arms' as set, a wheel's as its motor
        reports unless its force limit was zero)."""
        tau = list(motor_tau)
        tau[2:8] = arm_torques
        for k, f in enumerate(wheel_forces, start=8):
            if not f > 0.0:  # (a motor with zero force reports its last torque: count it as zero)
                tau[k] = 0.0
        self._keep_joints(q, qd, tau)

    @property
    def compiled_loop_seconds(self) -> float:
        """Wall time the compiled sub-step loop has spent on this vehicle inside PyBullet's steps [s] (0 where the
        Python loop runs; benchmarks count it as the env's time, not the physics')."""
        return 0.0 if self._block is None else float(self._block.seconds[0])

    def _native_block(self) -> native.Block | None:
        """This vehicle's block for the compiled sub-step loop, its constants filled in and the client's plugin
        pointed at it; None where the Python loop runs (:func:`xt28_sim.native.library`)."""
        if native.library() is None:
            return None
        b = native.Block()
        cid, body = self.cid, self.body
        b.body[0] = body
        b.joints[:] = self.joints
        b.arm_dofs[:] = [p.getJointInfo(body, j, physicsClientId=cid)[JI_VELOCITY_INDEX] for j in self.arm_links]
        b.wheel_dofs[:] = [p.getJointInfo(body, j, physicsClientId=cid)[JI_VELOCITY_INDEX] for j in self.wheel_links]
        b.wheel_links[:] = self.wheel_links
        b.chassis_links[:] = self.chassis_links
        b.spring[0], b.damper[0], b.force_limit[0] = _K_SPRING, _C_DAMPER, constants.ACTUATOR_FORCE_LIMIT_N
        b.piston_step_max[0], b.piston_gain_dt[0] = _PISTON_STEP_MAX_M, _PISTON_GAIN_DT
        b.pin_cx[0], b.pin_cz[0], b.pin_a[0] = _PIN_CX, _PIN_CZ, _PIN_A
        b.dt[0] = constants.RATES.physics_dt_s
        b.speed_limit[0], b.torque_limit[0] = constants.WHEEL_SPEED_LIMIT_RADPS, constants.WHEEL_TORQUE_LIMIT_NM
        b.contact_distance[0], b.radius[0] = CONTACT_DISTANCE_M, constants.WHEEL_RADIUS_M
        b.slip_guard[0] = sensors.SLIP_SPEED_GUARD_MPS
        b.hold[:] = self._hold
        return b if native.start(cid, b) else None

    def _step_native(self, substeps: int) -> StepReadings:
        """:meth:`_step_python` in the client's sub-step plugin (``substeps.c``): the same inputs go into this
        vehicle's block, PyBullet steps ``substeps`` times, the same results come back."""
        b, cid = self._block, self.cid
        if not native.attached(cid, b):  # (another vehicle in this client was built since)
            native.attach(cid, b)
        braked = self.braked
        self._apply_joint_controllers()
        arm = self._arm_states
        b.speeds[:] = self.qd[8:14]
        b.arm_q[:] = [s[0] for s in arm]
        b.arm_qd[:] = [s[1] for s in arm]
        b.servo_ref[:] = self._servo_ref
        b.piston_target[:] = self._piston_target
        b.wheel_torque[:] = self._wheel_torque
        b.wheel_force[:] = constants.WHEEL_TORQUE_LIMIT_NM if braked else 0.0
        b.braked[0] = braked
        b.load[:], b.slip[:], b.angle[:] = self._acc_load, self._acc_slip, self._acc_angle
        b.readings[0], b.chassis[0] = self._acc_n, self._acc_chassis
        b.work[0] = b.max_speed[0] = b.error[0] = 0.0
        b.armed[0] = native.NEW_PERIOD
        step_sim = p.stepSimulation
        try:
            for _ in range(substeps):
                step_sim(physicsClientId=cid)
        finally:
            b.armed[0] = 0.0
        if b.error[0]:
            raise RuntimeError(f"the sub-step plugin stopped: {native.ERRORS.get(float(b.error[0]), b.error[0])}")
        if substeps > 0:
            self._servo_ref = b.servo_ref.tolist()
            self._acc_load, self._acc_slip, self._acc_angle = b.load.tolist(), b.slip.tolist(), b.angle.tolist()
            self._acc_n, self._acc_chassis = int(b.readings[0]), bool(b.chassis[0])
            self._end_period(b.q.tolist(), b.qd.tolist(), b.tau.tolist(), b.arm_torque.tolist(),
                             b.wheel_force.tolist())
            self._last_frames = (b.centre.reshape(-1, 3).tolist(), b.axle.reshape(-1, 3).tolist())
            n = int(b.n_points[0])
            if n <= native.MAX_POINTS:
                points = b.point_xyz[: 3 * n].reshape(-1, 3).tolist()
                self._last_points = (points, b.point_wheel[:n].astype(int).tolist())
            else:  # (more than the block keeps: read them again, the world has not moved since)
                self._last_contacts, self._last_points = self.contacts(), None
        self.applied_wheel_torque = self.tau[8:14].copy()
        return StepReadings(work_j=float(b.work[0]), max_wheel_speed_radps=float(b.max_speed[0]))

    # ---------------------------------------------------------------- sensing
    def _clear_sensing(self) -> None:
        self._acc_n = 0
        self._acc_load = [0.0] * constants.N_WHEELS
        self._acc_slip = [0.0] * constants.N_WHEELS
        self._acc_angle = [0.0] * constants.N_WHEELS
        self._acc_chassis = False

    def _sense(self) -> None:
        """Read the contacts and the wheels' motion now and add them to the control period's means."""
        cid, body = self.cid, self.body
        contacts = p.getContactPoints(bodyA=body, physicsClientId=cid)
        links = p.getLinkStates(body, self.wheel_links, computeLinkVelocity=1, physicsClientId=cid)
        wheel_index = self._wheel_index
        load = [0.0] * constants.N_WHEELS
        nx, ny, nz = [0.0] * constants.N_WHEELS, [0.0] * constants.N_WHEELS, [0.0] * constants.N_WHEELS
        chassis = False
        for cp in contacts:
            if cp[CP_DISTANCE] > CONTACT_DISTANCE_M:  # within PyBullet's margin, but not touching
                continue
            k = wheel_index.get(cp[CP_LINK_A])
            if k is None:
                if not chassis and cp[CP_LINK_A] in self.chassis_links:
                    chassis = True
                continue
            f = cp[CP_NORMAL_FORCE]
            n = cp[CP_NORMAL_ON_B]  # out of the ground, towards the wheel
            load[k] += f
            nx[k] += f * n[0]
            ny[k] += f * n[1]
            nz[k] += f * n[2]
        acc_load, acc_slip, acc_angle = self._acc_load, self._acc_slip, self._acc_angle
        slip_one = sensors.wheel_slip_one
        axles = []
        for k in range(constants.N_WHEELS):
            state = links[k]
            x, y, z, w = state[1]
            # the wheel's y axis (its rotation axis) in the world: column 1 of R(q)
            axle = (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x))
            axles.append(axle)
            f = load[k]
            if f > 0.0:  # (a wheel without contact: load, slip and slip angle 0)
                m = (nx[k] * nx[k] + ny[k] * ny[k] + nz[k] * nz[k]) ** 0.5
                acc_load[k] += f
                slip, angle = slip_one(state[6], axle, state[7], (nx[k] / m, ny[k] / m, nz[k] / m))
                acc_slip[k] += slip
                acc_angle[k] += angle
        self._acc_n += 1
        if chassis:
            self._acc_chassis = True
        self._last_contacts, self._last_links, self._last_axles = contacts, links, axles
        self._last_frames = self._last_points = None

    @property
    def last_wheel_frames(self) -> tuple[list, list]:
        """The wheels at the last sensing: centres and unit axles (world frame, one (x, y, z) per wheel)."""
        if self._last_frames is None:
            self._last_frames = ([st[0] for st in self._last_links], self._last_axles)
        return self._last_frames

    def wheel_contact_points(self) -> tuple[list, list]:
        """The last sensing's touching wheel contact points: their positions on the wheels (world frame,
        (x, y, z) each) and their wheels' indices (wheel order)."""
        if self._last_points is None:
            points, wheels = [], []
            wheel_index = self._wheel_index
            for cp in self._last_contacts:
                if cp[CP_DISTANCE] > CONTACT_DISTANCE_M:  # within PyBullet's margin, but not touching
                    continue
                k = wheel_index.get(cp[CP_LINK_A])
                if k is not None:
                    points.append(cp[CP_POSITION_ON_A])
                    wheels.append(k)
            self._last_points = (points, wheels)
        return self._last_points

    def sense_now(self) -> None:
        """Start the wheel readings afresh from the vehicle as it is now (after a reset or settling)."""
        self._clear_sensing()
        self._sense()

    def take_wheel_readings(self) -> WheelReadings:
        """The means of loads, slip and slip angle over the physics sub-steps since the last call (or
        since :meth:`sense_now`), and whether a chassis frame touched anything; starts the next period."""
        if self._acc_n == 0:
            self._sense()
        n = self._acc_n
        out = WheelReadings(
            load_n=np.array(self._acc_load) / n, slip=np.array(self._acc_slip) / n,
            slip_angle=np.array(self._acc_angle) / n, chassis_contact=self._acc_chassis,
        )
        self._clear_sensing()
        return out

    # --------------------------------------------------------------- readings
    @property
    def servo_reference(self) -> np.ndarray:
        """(6,) the cylinders' servo references s_ref [m]: the piston lengths they would hold with their
        level static loads (a command that holds the suspension as it is targets these, not the
        momentary piston lengths, which give way under load)."""
        return np.array(self._servo_ref)

    @property
    def piston_lengths(self) -> np.ndarray:
        """(6,) piston lengths [m] in wheel order."""
        return self._piston_length.copy()

    def base_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reference frame: position (3,), rotation (3, 3) world-from-body, linear and angular velocity (3,)."""
        cid, body = self.cid, self.body
        com, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        v, w = p.getBaseVelocity(body, physicsClientId=cid)
        R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        offset = R @ _COM_FROM_REF
        pos = np.asarray(com) - offset
        w = np.asarray(w)
        # velocity of the reference point: v_com + w x (ref - com)
        r = -offset
        w_cross_r = [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        vel = np.asarray(v) + np.array(w_cross_r)
        return pos, R, vel, w

    def contacts(self) -> tuple:
        """All contact points of the vehicle with anything else (PyBullet tuples)."""
        return p.getContactPoints(bodyA=self.body, physicsClientId=self.cid)

    def remove(self) -> None:
        p.removeBody(self.body, physicsClientId=self.cid)


class _WheelMotors:
    """The wheel motors within one control period: each a velocity motor aiming at +-1.5 rad/s in its
    torque's direction with |torque| as its force limit, or, while the wheel is already faster than the
    limit in that direction (the clamp), zero force.  Velocity motors keep their settings between physics
    steps, so a setting is sent only when the clamp pattern changes (braked: the brake's settings stay)."""

    def __init__(self, torques: list[float], braked: bool):
        self.sign = [1.0 if t > 0.0 else (-1.0 if t < 0.0 else 0.0) for t in torques]
        self.target = [g * constants.WHEEL_SPEED_LIMIT_RADPS for g in self.sign]
        self.force = [abs(t) for t in torques]
        #: the force limits in effect (what the actuator power counts)
        self.forces = [constants.WHEEL_TORQUE_LIMIT_NM] * constants.N_WHEELS if braked else [0.0] * constants.N_WHEELS
        self._sent: tuple[bool, ...] | None = None

    def send(self, vehicle: Vehicle, speeds: list[float], fastest: float) -> None:
        """Set the motors for wheel ``speeds`` [rad/s] (``fastest``: their largest magnitude, known already)."""
        limit = constants.WHEEL_SPEED_LIMIT_RADPS
        if fastest <= limit:
            clamped = _UNCLAMPED
        else:
            clamped = tuple(w * g > limit for w, g in zip(speeds, self.sign, strict=True))
        if clamped != self._sent:
            targets = [0.0 if c else v for c, v in zip(clamped, self.target, strict=True)]
            self.forces = [0.0 if c else f for c, f in zip(clamped, self.force, strict=True)]
            p.setJointMotorControlArray(vehicle.body, vehicle.wheel_links, p.VELOCITY_CONTROL,
                                        targetVelocities=targets, forces=self.forces,
                                        physicsClientId=vehicle.cid)
            self._sent = clamped


_UNCLAMPED = (False,) * constants.N_WHEELS


def _actuator_power(states, arm_torques: list[float], wheel_forces: list[float]) -> float:
    """|torque x speed| summed over the 14 actuators after a physics step [W] (``states``: getJointStates of
    the 14 joints; the arms' torques as set; a wheel motor with zero force counts zero)."""
    power = abs(states[0][1] * states[0][3]) + abs(states[1][1] * states[1][3])
    for s, t in zip(states[2:8], arm_torques, strict=True):
        power += abs(s[1] * t)
    for s, f in zip(states[8:], wheel_forces, strict=True):
        if f > 0.0:
            power += abs(s[1] * s[3])
    return power
