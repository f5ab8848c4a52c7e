"""Gymnasium registration of kartrl's environments."""

import gymnasium

KART_ENV_ID = "kartrl/Kart-v0"


def register_envs() -> None:
    """Register ``kartrl/Kart-v0`` once (safe to call again)."""
    if KART_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=KART_ENV_ID, entry_point="kartrl.envs.sim.kart_env:KartEnv")
