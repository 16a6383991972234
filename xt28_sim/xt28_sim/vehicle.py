"""The Xt28 as a PyBullet multibody, its actuators and its raw sensor readings.

Links, in creation order (``Vehicle.joints`` maps them to PyBullet's indices,
in the order of :data:`constants.ACTUATED_JOINTS`): base = front frame (its
link frame is the paper's reference frame), 0 middle
frame and 1 rear frame on the two articulation (yaw) joints, 2-7 the six
suspension arms (hinges about the lateral axis; joint angle = arm angle below
the horizontal, arms trailing), 8-13 the six sphere wheels on hinge motors, and
an optional 14: a fixed load on the bunk.

Control (SPEC section 2):
* articulation: P controller on the angle, target speed capped, 50 kN m; the
  joint axes point down, so that positive angles on both joints turn the
  vehicle left (counter-clockwise, REP-103);
* suspension: P controller on the *piston length* (converted to an arm speed
  through the lever arm), 270 kN cylinder force as a torque limit through the
  lever arm at the current angle;
* wheels: the commanded torque, set at every 60 Hz physics step, clamped so
  that the wheel accelerates no further once it turns at 1.5 rad/s (see
  :meth:`Vehicle.step`).
The P controllers update their motor speed targets at the 12 Hz control rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from xt28_sim import constants as C
from xt28_sim import sensors
from xt28_sim import suspension as S
from xt28_sim.errors import ConfigError, require

BASE = -1
# Creation order of the links (PyBullet renumbers them depth-first; the
# vehicle maps these to its own indices after building).
MIDDLE, REAR = 0, 1
ARM_LINKS = tuple(range(2, 8))
WHEEL_LINKS = tuple(range(8, 14))
LOAD_LINK = 14

_REF = np.array([C.REFERENCE_X_M, 0.0, 0.0])
_COM_FROM_REF = np.array(C.FRAME_COM_M["front"]) - _REF  # front-frame centre of mass in the reference frame
_FRAME_ORIGIN = {  # link-frame origins in the layout frame
    "front": _REF,
    "middle": np.array([C.ARTICULATION_X_M["articulation_front"], 0.0, 0.0]),
    "rear": np.array([C.ARTICULATION_X_M["articulation_rear"], 0.0, 0.0]),
}

# Per-joint power bounds for W_max (the energy term's normaliser): motor limit x top speed.
_ARM_SPEED_MAX = C.PISTON_MAX_SPEED_MPS / float(np.min(np.abs(S.lever_arm(S._THETA_TABLE))))
POWER_BOUND_W = (
    2 * C.ARTICULATION_TORQUE_LIMIT_NM * C.ARTICULATION_MAX_SPEED_RADPS
    + C.N_WHEELS * C.ACTUATOR_FORCE_LIMIT_N * C.PISTON_MAX_SPEED_MPS
    + C.N_WHEELS * C.WHEEL_TORQUE_LIMIT_NM * C.WHEEL_SPEED_LIMIT_RADPS
)


@dataclass(frozen=True)
class VehicleParams:
    """Domain parameters of one vehicle.

    Attributes:
        friction: tyre-ground friction coefficient mu [-], >= 0 (training: 0.7).
        load_kg: extra load on the bunk [kg], 0 to 10 000.
    """

    friction: float = C.DEFAULT_FRICTION
    load_kg: float = 0.0

    def __post_init__(self) -> None:
        require(
            np.isfinite(self.friction) and self.friction >= 0.0,
            ConfigError,
            f"friction must be a finite coefficient >= 0, got {self.friction!r}",
        )
        require(
            np.isfinite(self.load_kg) and 0.0 <= self.load_kg <= C.MAX_BUNK_LOAD_KG,
            ConfigError,
            f"load_kg must be in [0, {C.MAX_BUNK_LOAD_KG:.0f}] kg, got {self.load_kg!r}",
        )

    @property
    def total_mass_kg(self) -> float:
        return C.TOTAL_MASS_KG + self.load_kg


@dataclass
class StepReadings:
    """What the actuators did over one control step (accumulated over the physics sub-steps)."""

    work_j: float  # sum over joints and sub-steps of |torque * speed| * dt [J]
    max_wheel_speed_radps: float  # largest |wheel joint speed| seen in the step


def _quat(yaw: float) -> list[float]:
    return list(p.getQuaternionFromEuler([0.0, 0.0, yaw]))


class Vehicle:
    """The Xt28 multibody in a PyBullet client; see the module docstring for links and control."""

    def __init__(self, cid: int, params: VehicleParams = VehicleParams()):
        self.cid = cid
        self.params = params
        self.body = self._build()
        # PyBullet names joints "joint<k>" by creation order k (1-based) but
        # renumbers links depth-first: map creation order -> link index.
        order = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=cid)):
            name = p.getJointInfo(self.body, j, physicsClientId=cid)[1].decode()
            order[int(name.removeprefix("joint")) - 1] = j
        #: link/joint indices in ACTUATED_JOINTS order (2 articulation, 6 arms, 6 wheels)
        self.joints = tuple(order[k] for k in range(14))
        self.middle, self.rear = order[MIDDLE], order[REAR]
        self.arm_links = tuple(order[k] for k in ARM_LINKS)
        self.wheel_links = tuple(order[k] for k in WHEEL_LINKS)
        self.chassis_links = (BASE, self.middle, self.rear)
        self.load_link = order.get(LOAD_LINK)
        self._configure()
        self.action = np.zeros(C.N_ACTIONS)
        self._art_target = np.zeros(2)
        self._piston_target = np.full(C.N_WHEELS, S.piston_length(C.ARM_ANGLE_MID_RAD))
        self._wheel_torque = np.zeros(C.N_WHEELS)
        self.applied_wheel_torque = np.zeros(C.N_WHEELS)
        self.braked = False
        self.q = np.zeros(14)
        self.qd = np.zeros(14)
        self.tau = np.zeros(14)
        self._piston_length, self._lever = S.length_and_lever(self.q[2:8])

    # ------------------------------------------------------------------ build
    def _build(self) -> int:
        cid = self.cid
        lay = C.FRAME_BOX_M

        def box(frame: str, visual_rgba=(0.85, 0.6, 0.1, 1.0)) -> tuple[int, int]:
            x0, x1, hw, z0, z1 = lay[frame]
            half = [0.5 * (x1 - x0), hw, 0.5 * (z1 - z0)]
            centre = (np.array([0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)]) - _FRAME_ORIGIN[frame]).tolist()
            col = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=half, collisionFramePosition=centre, physicsClientId=cid
            )
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, visualFramePosition=centre, rgbaColor=visual_rgba, physicsClientId=cid
            )
            return col, vis

        front_col, _ = box("front")
        # The front frame's visual adds the cabin on top of the frame box.
        x0, x1, hw, z0, z1 = lay["front"]
        cab_half = [0.5 * (C.CABIN_X_M[1] - C.CABIN_X_M[0]), 0.65, 0.75]
        cab_centre = [0.5 * sum(C.CABIN_X_M) - _REF[0], 0.0, z1 + 0.75]
        frame_centre = [0.5 * (x0 + x1) - _REF[0], 0.0, 0.5 * (z0 + z1)]
        front_vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX, p.GEOM_BOX],
            halfExtents=[[0.5 * (x1 - x0), hw, 0.5 * (z1 - z0)], cab_half],
            visualFramePositions=[frame_centre, cab_centre],
            rgbaColors=[[0.85, 0.6, 0.1, 1.0], [0.3, 0.45, 0.6, 1.0]],
            physicsClientId=cid,
        )
        mid_col, mid_vis = box("middle")
        rear_col, rear_vis = box("rear")

        arm_half = [0.5 * C.ARM_LENGTH_M, 0.1, 0.1]
        arm_centre = [-0.5 * C.ARM_LENGTH_M, 0.0, 0.0]
        arm_col = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=arm_half, collisionFramePosition=arm_centre, physicsClientId=cid
        )
        arm_vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=arm_half, visualFramePosition=arm_centre, rgbaColor=[0.2, 0.2, 0.2, 1],
            physicsClientId=cid,
        )
        wheel_col = p.createCollisionShape(p.GEOM_SPHERE, radius=C.WHEEL_RADIUS_M, physicsClientId=cid)
        wheel_vis = p.createVisualShape(
            p.GEOM_SPHERE, radius=C.WHEEL_RADIUS_M, rgbaColor=[0.1, 0.1, 0.1, 1], physicsClientId=cid
        )

        masses, cols, viss, pos, inertial, parents, types, axes = [], [], [], [], [], [], [], []

        def link(mass, col, vis, position, com, parent, jtype, axis):
            masses.append(mass)
            cols.append(col)
            viss.append(vis)
            pos.append(list(position))
            inertial.append(list(com))
            parents.append(parent)
            types.append(jtype)
            axes.append(axis)

        fo = _FRAME_ORIGIN
        link(
            C.MASS_MIDDLE_FRAME_KG, mid_col, mid_vis, fo["middle"] - fo["front"],
            np.array(C.FRAME_COM_M["middle"]) - fo["middle"], 0, p.JOINT_REVOLUTE, [0, 0, -1],
        )
        link(
            C.MASS_REAR_FRAME_KG, rear_col, rear_vis, fo["rear"] - fo["middle"],
            np.array(C.FRAME_COM_M["rear"]) - fo["rear"], MIDDLE + 1, p.JOINT_REVOLUTE, [0, 0, -1],
        )
        frame_parent = {"front": 0, "middle": MIDDLE + 1, "rear": REAR + 1}
        for w in C.WHEEL_POSITIONS:
            frame = C.WHEEL_FRAME[w]
            hinge = np.array(C.ARM_HINGE_M[w]) - fo[frame]
            # joint axis -y: a positive angle swings the trailing arm (and wheel) down
            link(C.MASS_ARM_KG, arm_col, arm_vis, hinge, arm_centre, frame_parent[frame], p.JOINT_REVOLUTE, [0, -1, 0])
        for k, _w in enumerate(C.WHEEL_POSITIONS):
            link(
                C.MASS_WHEEL_KG, wheel_col, wheel_vis, [-C.ARM_LENGTH_M, 0.0, 0.0], [0, 0, 0], ARM_LINKS[k] + 1,
                p.JOINT_REVOLUTE, [0, 1, 0],
            )
        if self.params.load_kg > 0:
            load_half = [1.5, 0.9, 0.5]
            load_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=load_half, physicsClientId=cid)
            load_vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=load_half, rgbaColor=[0.55, 0.35, 0.2, 1], physicsClientId=cid
            )
            link(
                self.params.load_kg, load_col, load_vis, np.array(C.BUNK_LOAD_POSITION_M) - fo["middle"], [0, 0, 0],
                MIDDLE + 1, p.JOINT_FIXED, [0, 0, 1],
            )
        n = len(masses)
        body = p.createMultiBody(
            baseMass=C.MASS_FRONT_FRAME_KG,
            baseCollisionShapeIndex=front_col,
            baseVisualShapeIndex=front_vis,
            basePosition=[0, 0, 3],
            baseInertialFramePosition=(np.array(C.FRAME_COM_M["front"]) - fo["front"]).tolist(),
            linkMasses=masses,
            linkCollisionShapeIndices=cols,
            linkVisualShapeIndices=viss,
            linkPositions=pos,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=inertial,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=parents,
            linkJointTypes=types,
            linkJointAxis=axes,
            physicsClientId=cid,
        )
        return body

    def _configure(self) -> None:
        cid, body = self.cid, self.body
        mu = self.params.friction
        for link_id in (*self.chassis_links, *self.wheel_links):
            p.changeDynamics(
                body, link_id, lateralFriction=mu, restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                physicsClientId=cid,
            )
        # Arms and load carry mass but touch nothing: the wheels and frames are the contact geometry.
        for link_id in (*self.arm_links, *(() if self.load_link is None else (self.load_link,))):
            p.setCollisionFilterGroupMask(body, link_id, 0, 0, physicsClientId=cid)
        # joint limits as rigid end stops (C.END_STOP_TORQUE_NM)
        for j in (self.middle, self.rear):
            p.changeDynamics(
                body, j, jointLowerLimit=-C.ARTICULATION_LIMIT_RAD, jointUpperLimit=C.ARTICULATION_LIMIT_RAD,
                jointLimitForce=C.END_STOP_TORQUE_NM, physicsClientId=cid,
            )
        for j in self.arm_links:
            p.changeDynamics(
                body, j, jointLowerLimit=C.ARM_ANGLE_MIN_RAD, jointUpperLimit=C.ARM_ANGLE_MAX_RAD,
                jointLimitForce=C.END_STOP_TORQUE_NM, physicsClientId=cid,
            )
        # Wheels are torque-driven: switch off their default velocity motors.
        p.setJointMotorControlArray(
            body, self.wheel_links, p.VELOCITY_CONTROL, forces=[0.0] * C.N_WHEELS, physicsClientId=cid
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
        piston = np.full(C.N_WHEELS, S.piston_length(C.ARM_ANGLE_MID_RAD)) if piston is None else piston
        q0 = np.zeros(14)
        q0[C.ACTION_SUSPENSION] = S.arm_angle(piston)
        for k, j in enumerate(self.joints):
            p.resetJointState(body, j, float(q0[k]), 0.0, physicsClientId=cid)
        self._art_target[:] = 0.0
        self._piston_target[:] = piston
        self._wheel_torque[:] = 0.0
        self.action[:] = 0.0
        self.read_joints()

    def set_action(self, action: np.ndarray) -> None:
        """Map a validated action in [-1, 1]^14 to the controllers' targets and the wheel torques."""
        a = sensors.clip(action, -1.0, 1.0)
        self.action = a
        self._art_target = a[C.ACTION_ARTICULATION] * C.ARTICULATION_LIMIT_RAD
        self._piston_target = S.PISTON_MIN_M + 0.5 * (a[C.ACTION_SUSPENSION] + 1.0) * S.PISTON_STROKE_M
        self._wheel_torque = a[C.ACTION_WHEELS] * C.WHEEL_TORQUE_LIMIT_NM

    def set_targets(self, articulation_rad: np.ndarray, piston_m: np.ndarray, wheel_torque_nm: np.ndarray) -> None:
        """Set the controllers in physical units (used by settling and the classical controller)."""
        self._art_target = np.clip(articulation_rad, -C.ARTICULATION_LIMIT_RAD, C.ARTICULATION_LIMIT_RAD)
        self._piston_target = np.clip(piston_m, S.PISTON_MIN_M, S.PISTON_MAX_M)
        self._wheel_torque = np.clip(wheel_torque_nm, -C.WHEEL_TORQUE_LIMIT_NM, C.WHEEL_TORQUE_LIMIT_NM)

    def set_brake(self, on: bool) -> None:
        """Brake the wheels (velocity motors holding zero speed) or release them to torque control."""
        if self.braked and not on:
            p.setJointMotorControlArray(
                self.body, self.wheel_links, p.VELOCITY_CONTROL, forces=[0.0] * C.N_WHEELS, physicsClientId=self.cid
            )
        self.braked = on
        self._apply_joint_controllers()

    # ------------------------------------------------------------------ step
    def read_joints(self) -> None:
        """Refresh joint positions, speeds and motor torques (ACTUATED_JOINTS order)."""
        states = p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        self._store_readings(states, [s[3] for s in states])

    def _store_readings(self, states: list, tau: list) -> None:
        """Keep joint positions, speeds and the motor torques ``tau``, and the piston lengths and
        lever arms at those positions (the controllers and the observation both need them)."""
        self.q = np.array([s[0] for s in states])
        self.qd = np.array([s[1] for s in states])
        self.tau = np.array(tau)
        self._piston_length, self._lever = S.length_and_lever(self.q[2:8])

    def _apply_joint_controllers(self) -> None:
        """P controllers of articulation and suspension, from the latest joint readings.

        They run at the control rate (12 Hz): the motors hold the commanded speed
        within their torque limits in between, which is a discrete P controller
        with gain x dt = 0.25-0.33 (stable, no overshoot).
        """
        # (on two and six floats: Python arithmetic, the same values as numpy's, at a fraction of its cost)
        k_art, v_art = C.ARTICULATION_GAIN_PER_S, C.ARTICULATION_MAX_SPEED_RADPS
        k_pis, v_pis = C.PISTON_GAIN_PER_S, C.PISTON_MAX_SPEED_MPS
        lever = self._lever.tolist()
        speeds = [min(max(k_art * (t - a), -v_art), v_art)
                  for t, a in zip(self._art_target.tolist(), self.q[0:2].tolist(), strict=True)]
        speeds += [min(max(k_pis * (t - s), -v_pis), v_pis) / m  # piston speed -> arm angular speed
                   for t, s, m in zip(self._piston_target.tolist(), self._piston_length.tolist(), lever, strict=True)]
        limits = [C.ARTICULATION_TORQUE_LIMIT_NM] * 2 + [C.ACTUATOR_FORCE_LIMIT_N * abs(m) for m in lever]
        p.setJointMotorControlArray(
            self.body, self.joints[:8], p.VELOCITY_CONTROL,
            targetVelocities=speeds, forces=limits, physicsClientId=self.cid,
        )
        if self.braked:  # hold the wheels with the motors' full torque
            p.setJointMotorControlArray(
                self.body, self.wheel_links, p.VELOCITY_CONTROL, targetVelocities=[0.0] * C.N_WHEELS,
                forces=[C.WHEEL_TORQUE_LIMIT_NM] * C.N_WHEELS, physicsClientId=self.cid,
            )

    def step(self, substeps: int = C.RATES.substeps) -> StepReadings:
        """Advance ``substeps`` physics steps under the current commands.

        The wheel motors are set at every physics step.  A wheel already faster
        than 1.5 rad/s in the torque's direction gets zero torque (the clamp);
        otherwise its motor is a velocity motor aiming at +-1.5 rad/s with the
        commanded torque as its force limit: below the limit it applies exactly
        the commanded torque, and it cannot push the wheel past the limit within
        a physics step (at 60 Hz a spinning wheel would otherwise overshoot by
        ~2.5 rad/s before a sampled clamp could act).  The work of all 14
        motors, |torque x speed| dt, is integrated at every physics step.
        """
        cid, body, wheels, joints = self.cid, self.body, self.wheel_links, self.joints
        dt = C.RATES.physics_dt_s
        limit = C.WHEEL_SPEED_LIMIT_RADPS
        braked = self.braked
        self._apply_joint_controllers()
        command = self._wheel_torque.tolist()
        speeds = self.qd[8:14].tolist()
        work = 0.0
        max_w = 0.0
        set_motors, step_sim, get_states, velocity_mode = (
            p.setJointMotorControlArray, p.stepSimulation, p.getJointStates, p.VELOCITY_CONTROL
        )
        forces = [C.WHEEL_TORQUE_LIMIT_NM] * C.N_WHEELS if braked else [0.0] * C.N_WHEELS
        # per wheel: the torque's direction, and its unclamped motor (aim at +-limit, force |torque|)
        sign = [1.0 if t > 0.0 else (-1.0 if t < 0.0 else 0.0) for t in command]
        drive_target = [g * limit for g in sign]
        drive_force = [abs(t) for t in command]
        sent = None  # the clamp pattern last sent: velocity motors keep their settings between steps
        unclamped = (False,) * C.N_WHEELS
        fastest = max(map(abs, speeds))
        for _ in range(substeps):
            if not braked:
                # clamped: already faster than the limit in the torque's direction
                clamped = unclamped if fastest <= limit else tuple(
                    w * g > limit for w, g in zip(speeds, sign, strict=True)
                )
                if clamped != sent:
                    targets = [0.0 if c else v for c, v in zip(clamped, drive_target, strict=True)]
                    forces = [0.0 if c else f for c, f in zip(clamped, drive_force, strict=True)]
                    set_motors(body, wheels, velocity_mode, targetVelocities=targets, forces=forces,
                               physicsClientId=cid)
                    sent = clamped
            step_sim(physicsClientId=cid)
            states = get_states(body, joints, physicsClientId=cid)
            wheel_states = states[8:]
            speeds = [s[1] for s in wheel_states]
            # (a motor with zero force reports its last torque: count it as zero)
            joint_work = 0.0
            for s in states[:8]:
                joint_work += abs(s[1] * s[3])
            wheel_work = 0.0
            for s, f in zip(wheel_states, forces, strict=True):
                if f > 0.0:
                    wheel_work += abs(s[1] * s[3])
            work += (joint_work + wheel_work) * dt
            fastest = max(map(abs, speeds))
            if fastest > max_w:
                max_w = fastest
        tau = [s[3] for s in states]
        for k, f in enumerate(forces, start=8):
            if not f > 0.0:
                tau[k] = 0.0
        self._store_readings(states, tau)
        self.applied_wheel_torque = self.tau[8:14].copy()
        return StepReadings(work_j=work, max_wheel_speed_radps=max_w)

    # --------------------------------------------------------------- readings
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

    def wheel_states(self) -> tuple[list, list, list, list]:
        """Per wheel, in wheel order: centre, axle direction (unit, pointing left), linear and angular
        velocity, each a list of six (x, y, z) tuples in the world frame."""
        states = p.getLinkStates(self.body, self.wheel_links, computeLinkVelocity=1, physicsClientId=self.cid)
        axles = []
        for s in states:
            x, y, z, w = s[1]
            # the wheel's y axis (its rotation axis) in the world: column 1 of R(q)
            axles.append((2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)))
        return [s[0] for s in states], axles, [s[6] for s in states], [s[7] for s in states]

    def contacts(self) -> tuple:
        """All contact points of the vehicle with anything else (PyBullet tuples)."""
        return p.getContactPoints(bodyA=self.body, physicsClientId=self.cid)

    def remove(self) -> None:
        p.removeBody(self.body, physicsClientId=self.cid)
