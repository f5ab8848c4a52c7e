"""A fake gym-mupen64plus (tests only): the real API and HUD layout, no emulator, no ROM."""

import gym_mupen64plus.envs.MarioKart64  # noqa: F401  (registers the envs, as the real one)
