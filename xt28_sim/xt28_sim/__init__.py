"""PyBullet simulation of the Xt28 forwarder: vehicle, terrains, sensors, reward and a Gymnasium env.

Importing the package registers the environment, so that
``gymnasium.make("Xt28-v0", lesson=1)`` works.
"""

import gymnasium as _gym

ENV_ID = "Xt28-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="xt28_sim.env:Xt28Env")
