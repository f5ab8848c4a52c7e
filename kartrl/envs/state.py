"""Saving and restoring an env mid-episode, wrappers included, for exact resume.

An env supports it when its unwrapped core has ``get_state()`` / ``set_state(state)`` returning
and taking JSON-able values (the built-in simulator does). Wrappers with their own counters
(Gymnasium's ``TimeLimit``) are saved alongside. Envs without it (CarRacing, Mario Kart 64 in
an emulator) cannot be frozen: a resumed run starts their interrupted episode afresh.
"""

from __future__ import annotations

import gymnasium as gym


def _chain(env: gym.Env) -> list[gym.Env]:
    out = [env]
    while isinstance(out[-1], gym.Wrapper):
        out.append(out[-1].env)
    return out


def supports_state(env: gym.Env) -> bool:
    """Whether :func:`get_env_state` can freeze this env."""
    core = env.unwrapped
    return callable(getattr(core, "get_state", None)) and callable(getattr(core, "set_state", None))


def get_env_state(env: gym.Env) -> dict | None:
    """JSON-able state of ``env`` and its wrappers, or ``None`` if the env cannot be frozen."""
    if not supports_state(env):
        return None
    wrappers = []
    for layer in _chain(env):
        if isinstance(layer, gym.wrappers.TimeLimit):
            wrappers.append({"TimeLimit": int(layer._elapsed_steps or 0)})
    return {"core": env.unwrapped.get_state(), "wrappers": wrappers}


def set_env_state(env: gym.Env, state: dict) -> None:
    """Restore what :func:`get_env_state` saved into an env built the same way."""
    env.unwrapped.set_state(state["core"])
    limits = [layer for layer in _chain(env) if isinstance(layer, gym.wrappers.TimeLimit)]
    saved = [w["TimeLimit"] for w in state["wrappers"] if "TimeLimit" in w]
    if len(limits) != len(saved):
        raise ValueError("the env's wrappers differ from the saved ones")
    for layer, elapsed in zip(limits, saved, strict=True):
        layer._elapsed_steps = elapsed
