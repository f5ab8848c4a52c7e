"""Environments: the built-in kart simulator (``sim``), action sets and wrappers.

:func:`make_env` builds the env every command uses (training, evaluation, racing), so their
preprocessing can never differ. Heavy imports happen inside it: ``import kartrl`` stays light.
"""

from __future__ import annotations

TRACKS = ("farm", "raceway", "mountain")
"""The built-in simulator's tracks (after Moo Moo Farm, Luigi Raceway, Choco Mountain)."""


def make_env(
    track: str = "farm",
    *,
    obs_size: tuple[int, int] = (240, 320),
    grayscale: bool = True,
    frame_skip: int = 4,
    action_set: str | None = "paper",
    seed: int | None = None,
    render_mode: str | None = None,
    **env_kwargs,
):
    """The built-in simulator, preprocessed for an agent.

    Args:
        track: ``farm``, ``raceway``, ``mountain`` or a track JSON file.
        obs_size: ``(height, width)`` the screen is drawn at (the paper: 240×320).
        grayscale: grey observations of shape ``(H, W)``.
        frame_skip: game frames each action is held for (the paper's k = 3 is 4).
        action_set: a named discrete set (``paper``, ``mk64``, ``fine``) or ``None`` for the
            raw controller ``Box``.
        seed: seeds the first ``reset`` and the action space.
        render_mode: ``"rgb_array"`` to record full-size colour frames with ``render()``.
        **env_kwargs: any other :class:`~kartrl.envs.sim.kart_env.KartEnv` argument.
    """
    from kartrl.envs.sim.kart_env import KartEnv
    from kartrl.envs.wrappers import DiscreteActions

    env = KartEnv(
        track=track,
        obs_size=obs_size,
        grayscale=grayscale,
        frame_skip=frame_skip,
        render_mode=render_mode,
        **env_kwargs,
    )
    if action_set is not None:
        env = DiscreteActions(env, action_set)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env
