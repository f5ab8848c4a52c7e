"""A fake of the old gym 0.7.4 API, only as much as gym-mupen64plus uses (tests only)."""

from gym import error, spaces, wrappers  # noqa: F401
from gym.core import Env, Wrapper  # noqa: F401
from gym.envs.registration import make, register, spec  # noqa: F401

__version__ = "0.7.4"
