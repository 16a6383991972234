"""The observation assembler: the latest messages -> the exact (634,) vector of :class:`xt28_sim.env.Xt28Env`.

It goes through the one shared layout, :func:`xt28_msgs_py.observation.assemble`,
with the same physical inputs the environment uses:

=================  =================================================================
field              from
=================  =================================================================
target x, y, Psi   target (map) and odometry pose (odom == map), via
                   :func:`xt28_sim.episode.target_in_frame` with the odometry yaw
linear velocity    odometry twist (base_link) [m/s]
roll, pitch        IMU orientation, via :func:`xt28_sim.sensors.roll_pitch_yaw`
articulation       joint_states positions 0-1 [rad]
piston             joint_states suspension-arm angles -> :func:`xt28_msgs_py.pistons.piston_length`
slip, slip angle   wheel_contact position, velocity
wheel load         wheel_contact effort (fraction of the weight)
height map         elevation Image (30, 20) [m]
=================  =================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Image, Imu, JointState

from xt28_msgs_py import convert, observation, pistons
from xt28_sim import constants, sensors
from xt28_sim.episode import target_in_frame


@dataclass(frozen=True)
class ObservationInputs:
    """One message of each stream the observation needs."""

    joint_states: JointState
    imu: Imu
    odom: Odometry
    wheel_contact: JointState
    elevation: Image
    target: PoseStamped


def assemble_from_messages(inputs: ObservationInputs, out: np.ndarray | None = None) -> np.ndarray:
    """The (634,) float32 observation of :mod:`xt28_msgs_py.observation` from the latest messages.

    Raises:
        xt28_msgs_py.errors.MessageError: a message breaks the conventions.
        xt28_msgs_py.observation.ObservationError: a field is non-finite.
    """
    q, _, _ = convert.joint_state_arrays(inputs.joint_states)
    imu_q, _, _ = convert.imu_arrays(inputs.imu)
    position, odom_q, v_body, _ = convert.odometry_arrays(inputs.odom)
    slip, slip_angle, load = convert.wheel_contact_arrays(inputs.wheel_contact)
    heights = convert.elevation_array(inputs.elevation)
    target = convert.target_pose(inputs.target)
    roll, pitch, _ = sensors.roll_pitch_yaw(convert.matrix_from_quaternion(imu_q))
    _, _, yaw = sensors.roll_pitch_yaw(convert.matrix_from_quaternion(odom_q))
    local, psi, _ = target_in_frame(target, position[:2], yaw)
    return observation.assemble(
        target_xy=local,
        target_heading=psi,
        linear_velocity=v_body,
        roll_pitch=np.array([roll, pitch]),
        articulation=q[constants.ACTION_ARTICULATION],
        piston_length=pistons.piston_length(q[constants.ACTION_SUSPENSION]),
        slip=slip,
        slip_angle=slip_angle,
        wheel_load=load,
        heightmap_m=heights,
        out=out,
    )
