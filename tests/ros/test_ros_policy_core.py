"""xt28_policy.policy_core without ROS: input freshness, the checked actor call, the safe stop."""

from __future__ import annotations

import numpy as np
import pytest

from xt28_msgs_py import pistons
from xt28_policy.policy_core import CONTROL_PERIOD_NS, PolicyConfig, PolicyCore, PolicyNodeError, hold_action
from xt28_sim import constants

P = CONTROL_PERIOD_NS
OBS = np.full(634, 0.5, dtype=np.float32)


def _core(action=None, **config) -> PolicyCore:
    return PolicyCore(PolicyConfig(**config), actor=lambda obs: np.full(14, 0.5) if action is None else action)


def test_inputs_missing_wait_and_older_than_three_periods_stop():
    core = _core()
    assert core.input_problem(10 * P, {"imu": None, "odom": 10 * P})[0] == "wait"
    assert core.input_problem(10 * P, {"imu": 7 * P, "odom": 10 * P}) == ("", "")  # exactly 3 periods: fresh
    kind, why = core.input_problem(10 * P, {"imu": 7 * P - 1, "odom": 10 * P})
    assert kind == "stale" and "imu 0.250 s" in why and "older than 3 control periods" in why


@pytest.mark.parametrize("bad", [np.full(14, np.nan), np.zeros(13), np.r_[np.zeros(13), np.inf]])
def test_unusable_actor_output_becomes_the_safe_stop(bad):
    d = _core(bad).act(OBS, q=None)
    assert d.brake and np.isfinite(d.action).all() and d.action.shape == (14,) and d.reason


def test_action_is_clipped_and_the_observation_checked():
    d = _core(np.full(14, 3.0)).act(OBS, q=None)
    assert not d.brake and np.all(d.action == 1.0)
    assert _core().act(np.full(634, np.nan, dtype=np.float32), q=None).brake


def test_hold_action_holds_the_measured_joints():
    q = np.zeros(14)
    q[0:2] = [0.1, -0.2]
    q[constants.ACTION_SUSPENSION] = constants.ARM_ANGLE_MID_RAD
    a = hold_action(q)
    np.testing.assert_allclose(a[0:2], np.array([0.1, -0.2]) / constants.ARTICULATION_LIMIT_RAD)
    piston = (
        pistons.PISTON_MIN_M + 0.5 * (a[constants.ACTION_SUSPENSION] + 1.0) * pistons.PISTON_STROKE_M
    )  # Vehicle.set_action's map
    np.testing.assert_allclose(piston, pistons.piston_length(q[constants.ACTION_SUSPENSION]))
    assert np.all(a[constants.ACTION_WHEELS] == 0.0)
    assert np.all(hold_action(None)[constants.ACTION_WHEELS] == 0.0)


def test_config_is_validated():
    with pytest.raises(PolicyNodeError, match="stale_periods"):
        PolicyConfig(stale_periods=0.0)
