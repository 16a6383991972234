"""numpy <-> standard ROS messages, for every stream of the Xt28 stack.

Conventions (see ``docs/ros.md`` for the table):

* every message carries ``header.stamp`` = the sim time of the state it describes;
* ``float64[]`` arrays are always filled (empty arrays serialise badly, ENVIRONMENT.md);
* arrays go in through ``array.array`` (the generated setters' fast path).

Messages:

* joint states, ``sensor_msgs/JointState``: the 14 actuated joints in
  :data:`conventions.JOINT_NAMES` order; position [rad] (articulation angle,
  suspension-arm angle below the horizontal, wheel angle), velocity [rad/s],
  effort = measured motor torque [N m];
* IMU, ``sensor_msgs/Imu`` in ``base_link``: orientation (world from body),
  angular velocity [rad/s] and linear acceleration (specific force, gravity
  included, [m/s^2]) in the body frame;
* odometry, ``nav_msgs/Odometry``: pose of ``base_link`` in ``odom``, twist in
  ``base_link`` [m/s, rad/s];
* wheel contact, ``sensor_msgs/JointState`` on the six wheel joints:
  position = longitudinal slip [-], velocity = slip angle [rad], effort =
  normal load as a fraction of the vehicle's weight [-] (its load included);
* elevation grid, ``sensor_msgs/Image`` ``32FC1``, 30 rows x 20 columns in
  ``base_footprint``: row i is x = 7.25 - 0.5 i m ahead, column j is
  y = 4.75 - 0.5 j m to the left (front row and left column first); values are
  terrain heights [m] relative to the terrain under ``base_link``
  (:mod:`xt28_sim.sensors` samples it);
* target, ``geometry_msgs/PoseStamped`` in ``map``: x, y [m], heading as a yaw quaternion;
* command, ``sensor_msgs/JointState`` on the 14 joints: position = the
  actor's action in [-1, 1] (:mod:`xt28_sim.env`'s action order and scaling),
  velocity = brake request (>= 0.5 on the six wheel joints brakes the
  wheels: the safe stop; 0 otherwise), effort = 0 (reserved);
* clock, ``rosgraph_msgs/Clock``.
"""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, Imu, JointState

from xt28_msgs_py import conventions, layout
from xt28_msgs_py.errors import CommandError, MessageError, require
from xt28_msgs_py.layout import HEIGHTMAP_SHAPE, Pose2D

ELEVATION_ENCODING = "32FC1"
_ZEROS14 = np.zeros(layout.N_ACTIONS)


# ------------------------------------------------------------------ time and geometry
def ns_to_time(ns: int) -> Time:
    """builtin_interfaces/Time of ``ns`` nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def time_to_ns(t: Time) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _f64(values: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_from_quaternion(q: np.ndarray) -> float:
    """Yaw [rad] (z-y-x) of a quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _set_quaternion(msg_q, q) -> None:
    msg_q.x, msg_q.y, msg_q.z, msg_q.w = map(float, q)


def _quaternion(msg_q) -> np.ndarray:
    return np.array([msg_q.x, msg_q.y, msg_q.z, msg_q.w])


def _vec(msg_v) -> np.ndarray:
    return np.array([msg_v.x, msg_v.y, msg_v.z])


def _set_vec(msg_v, v) -> None:
    msg_v.x, msg_v.y, msg_v.z = map(float, v)


# ------------------------------------------------------------------ clock
def clock_msg(ns: int) -> Clock:
    return Clock(clock=ns_to_time(ns))


# ------------------------------------------------------------------ joint states
def _joint_msg(stamp_ns: int, frame: str, names: tuple[str, ...], pos, vel, eff) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = _f64(pos), _f64(vel), _f64(eff)
    return msg


def joint_state_msg(stamp_ns: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> JointState:
    """JointState of the 14 joints: positions (14,) [rad], velocities (14,) [rad/s], efforts (14,) [N m]."""
    return _joint_msg(stamp_ns, conventions.FRAME_BASE, conventions.JOINT_NAMES, q, qd, tau)


def _joint_arrays(msg: JointState, names: tuple[str, ...], what: str) -> tuple[np.ndarray, ...]:
    """position, velocity, effort of ``msg`` in the order of ``names`` (reordered by name if needed)."""
    got = tuple(msg.name)
    arrays = [np.asarray(a, dtype=float) for a in (msg.position, msg.velocity, msg.effort)]
    for label, a in zip(("position", "velocity", "effort"), arrays, strict=True):
        require(a.size == len(got), MessageError,
                f"{what}: '{label}' has {a.size} values for {len(got)} names; fill every array")
    if got != names:
        require(sorted(got) == sorted(names), MessageError,
                f"{what}: joint names must be {list(names)} (any order), got {list(got)}")
        order = [got.index(n) for n in names]
        arrays = [a[order] for a in arrays]
    return tuple(arrays)


def joint_state_arrays(msg: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, tau), each (14,), in :data:`conventions.JOINT_NAMES` order."""
    return _joint_arrays(msg, conventions.JOINT_NAMES, "joint_states")


# ------------------------------------------------------------------ IMU and odometry
def imu_msg(stamp_ns: int, quaternion_xyzw: np.ndarray, angular_velocity: np.ndarray,
            linear_acceleration: np.ndarray) -> Imu:
    """Imu in base_link: orientation (world from body), body rates [rad/s], specific force [m/s^2] (3,) each."""
    msg = Imu()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = conventions.FRAME_BASE
    _set_quaternion(msg.orientation, quaternion_xyzw)
    _set_vec(msg.angular_velocity, angular_velocity)
    _set_vec(msg.linear_acceleration, linear_acceleration)
    # simulated ground truth: zero covariances (not "unknown", which would be -1 in element 0)
    return msg


def imu_arrays(msg: Imu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(quaternion xyzw (4,), angular velocity (3,) [rad/s], linear acceleration (3,) [m/s^2])."""
    q = _quaternion(msg.orientation)
    require(np.isfinite(q).all() and np.linalg.norm(q) > 0.5, MessageError,
            f"imu: orientation must be a unit quaternion, got {q.tolist()}")
    return q, _vec(msg.angular_velocity), _vec(msg.linear_acceleration)


def odometry_msg(stamp_ns: int, position: np.ndarray, quaternion_xyzw: np.ndarray, linear_velocity_body: np.ndarray,
                 angular_velocity_body: np.ndarray) -> Odometry:
    """Odometry: base_link pose in odom (3,) [m] + (4,), twist in base_link (3,) [m/s] + (3,) [rad/s]."""
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = conventions.FRAME_ODOM
    msg.child_frame_id = conventions.FRAME_BASE
    _set_vec(msg.pose.pose.position, position)
    _set_quaternion(msg.pose.pose.orientation, quaternion_xyzw)
    _set_vec(msg.twist.twist.linear, linear_velocity_body)
    _set_vec(msg.twist.twist.angular, angular_velocity_body)
    return msg


def odometry_arrays(msg: Odometry) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position (3,), quaternion xyzw (4,), body linear velocity (3,), body angular velocity (3,))."""
    require(msg.header.frame_id in conventions.TARGET_FRAMES, MessageError,
            f"odom: header.frame_id must be one of {conventions.TARGET_FRAMES}, got '{msg.header.frame_id}'")
    return (_vec(msg.pose.pose.position), _quaternion(msg.pose.pose.orientation), _vec(msg.twist.twist.linear),
            _vec(msg.twist.twist.angular))


# ------------------------------------------------------------------ wheel contact
def wheel_contact_msg(stamp_ns: int, slip: np.ndarray, slip_angle: np.ndarray, load: np.ndarray) -> JointState:
    """Wheel contact as JointState: position = slip (6,) [-], velocity = slip angle (6,) [rad], effort = load (6,)."""
    return _joint_msg(stamp_ns, conventions.FRAME_BASE, conventions.WHEEL_NAMES, slip, slip_angle, load)


def wheel_contact_arrays(msg: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(slip, slip angle [rad], normal load / weight), each (6,), in :data:`conventions.WHEEL_NAMES` order."""
    return _joint_arrays(msg, conventions.WHEEL_NAMES, "wheel_contact")


# ------------------------------------------------------------------ elevation grid
def elevation_msg(stamp_ns: int, heights_m: np.ndarray) -> Image:
    """The (30, 20) local elevation grid [m] as a 32FC1 Image in base_footprint (row-major, front row first)."""
    h = np.ascontiguousarray(heights_m, dtype="<f4")
    require(h.shape == HEIGHTMAP_SHAPE, MessageError, f"elevation grid must be {HEIGHTMAP_SHAPE}, got {h.shape}")
    msg = Image()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = conventions.FRAME_FOOTPRINT
    msg.height, msg.width = HEIGHTMAP_SHAPE
    msg.encoding = ELEVATION_ENCODING
    msg.is_bigendian = 0
    msg.step = 4 * HEIGHTMAP_SHAPE[1]
    data = array.array("B")
    data.frombytes(h.tobytes())
    msg.data = data
    return msg


def elevation_array(msg: Image) -> np.ndarray:
    """(30, 20) float64 heights [m] from a 32FC1 elevation Image."""
    require(msg.encoding == ELEVATION_ENCODING and (msg.height, msg.width) == HEIGHTMAP_SHAPE, MessageError,
            f"elevation: expected {ELEVATION_ENCODING} {HEIGHTMAP_SHAPE[0]}x{HEIGHTMAP_SHAPE[1]}, "
            f"got {msg.encoding} {msg.height}x{msg.width}")
    require(msg.step == 4 * msg.width and len(msg.data) == 4 * msg.width * msg.height, MessageError,
            f"elevation: step {msg.step} / {len(msg.data)} bytes do not fit {msg.height}x{msg.width} float32")
    dtype = ">f4" if msg.is_bigendian else "<f4"
    return np.frombuffer(bytes(msg.data), dtype=dtype).reshape(HEIGHTMAP_SHAPE).astype(np.float64)


# ------------------------------------------------------------------ target
def target_msg(stamp_ns: int, target: Pose2D, frame_id: str = conventions.FRAME_MAP) -> PoseStamped:
    """PoseStamped of a target pose (x, y [m], heading [rad]) in ``map``."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(target.x), float(target.y)
    _set_quaternion(msg.pose.orientation, quaternion_from_yaw(target.heading))
    return msg


def target_pose(msg: PoseStamped) -> Pose2D:
    """The Pose2D of a target PoseStamped (frame map or odom: identical in the simulator)."""
    require(msg.header.frame_id in conventions.TARGET_FRAMES, MessageError,
            f"target: header.frame_id must be one of {conventions.TARGET_FRAMES}, got '{msg.header.frame_id}'")
    p = msg.pose.position
    return Pose2D(float(p.x), float(p.y), yaw_from_quaternion(_quaternion(msg.pose.orientation)))


# ------------------------------------------------------------------ command
def command_msg(stamp_ns: int, action: np.ndarray, brake: bool = False) -> JointState:
    """The 14-action command: position = action (14,) in [-1, 1]; velocity = brake request; effort = 0."""
    a = np.asarray(action, dtype=np.float64)
    require(a.shape == (layout.N_ACTIONS,), MessageError, f"command: action must have shape (14,), got {a.shape}")
    brake_v = np.zeros(layout.N_ACTIONS)
    if brake:
        brake_v[layout.ACTION_WHEELS] = 1.0
    return _joint_msg(stamp_ns, conventions.FRAME_BASE, conventions.JOINT_NAMES, a, brake_v, _ZEROS14)


def command_arrays(msg: JointState) -> tuple[np.ndarray, bool]:
    """(action (14,) in ACTUATED_JOINTS order, brake request) of a command; raises :class:`CommandError`.

    Names may be empty (then the order is taken as documented) or the 14 joint
    names in any order.  ``velocity`` and ``effort`` may be empty or of length 14.
    """
    pos = np.asarray(msg.position, dtype=float)
    names = tuple(msg.name)
    if pos.size != layout.N_ACTIONS:
        raise CommandError(conventions.REJECT_LENGTH, f"command: {pos.size} positions, expected {layout.N_ACTIONS}")
    if names and (len(names) != layout.N_ACTIONS or sorted(names) != sorted(conventions.JOINT_NAMES)):
        raise CommandError(
            conventions.REJECT_NAMES, f"command: names must be the 14 actuated joints, got {list(names)}"
        )
    vel = np.asarray(msg.velocity, dtype=float)
    if vel.size not in (0, layout.N_ACTIONS):
        raise CommandError(
            conventions.REJECT_LENGTH, f"command: {vel.size} velocities (brake requests), expected 0 or 14"
        )
    if names and names != conventions.JOINT_NAMES:
        order = [names.index(n) for n in conventions.JOINT_NAMES]
        pos = pos[order]
        vel = vel[order] if vel.size else vel
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        bad = np.flatnonzero(~np.isfinite(pos)).tolist()
        raise CommandError(conventions.REJECT_NONFINITE, f"command: non-finite values at indices {bad}")
    brake = bool(vel.size and np.all(vel[layout.ACTION_WHEELS] >= conventions.BRAKE_REQUEST_THRESHOLD))
    return pos, brake
