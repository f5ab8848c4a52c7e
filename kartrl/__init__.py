"""kartrl: deep recurrent Q-learning for kart racing from raw pixels.

Importing the package registers the built-in simulator with Gymnasium as ``kartrl/Kart-v0``.
"""

__version__ = "0.1.0"

from kartrl.envs.registration import register_envs as _register_envs

_register_envs()
