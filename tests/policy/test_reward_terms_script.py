"""scripts/reward_terms.py: the reward terms' means of an actor's episodes, its speed and wheel action, as a table."""

from __future__ import annotations

import numpy as np
import pytest
from script_helpers import load_script


def _script():
    return load_script("reward_terms")


def test_the_classical_controllers_terms_and_a_table_of_them(capsys):
    script = _script()
    found = script.actor_terms("classical", 1, [0])
    assert {"r_prog", "r_speed", "r_forces", "r_slip_par", "r_slip_perp", "r_energy"} <= set(found["terms"])
    (reason, ret), = found["ends"]
    # the controller holds its cruise speed under the reward's 0.8 m/s limit: the speed factor is 1 throughout
    assert reason == "target_reached" and ret > 0.8 and found["terms"]["r_speed"] == pytest.approx(1.0)
    assert 0.5 < found["speed_mps"] < 0.8 and abs(found["wheel_action"]) < 0.1
    assert max(found["action_change"].values()) < 0.05  # its actions change smoothly
    text = script.table({"classical": found})
    header, rule, row = text.splitlines()
    assert header.startswith("| actor | episodes (end, return) | speed m/s | wheel action | r_tar |")
    assert header.endswith("| change articulation | change pistons | change wheels |")
    assert row.startswith(f"| classical | target_reached {ret:.3f} | ") and rule.count("|---") == header.count("|") - 1


def test_bang_bang_actions_show_as_their_change_per_step():
    """An actor whose piston actions flip between -0.5 and 0.5 at every step: a root mean square change of 1.0
    there; its articulation and wheels, held, 0."""
    steps = iter(range(10**6))

    def flipping(obs):
        action = np.zeros(14, np.float32)
        action[2:8] = 0.5 if next(steps) % 2 else -0.5
        return action

    found = _script().actor_terms(flipping, 1, [0])
    assert found["action_change"] == {"articulation": 0.0, "pistons": pytest.approx(1.0), "wheels": 0.0}


def test_no_episodes_is_refused(capsys):
    with pytest.raises(SystemExit):
        _script().main(["classical", "--episodes", "0"])
    assert "--episodes must be >= 1, got 0" in capsys.readouterr().err
