"""The env kinds kartrl can drive: one table that the factory, the config checks, the CLI and
the docs all read.

=============  =====================================================================
kind           what it is
=============  =====================================================================
``kart``       the built-in simulator (:mod:`kartrl.envs.kart`), the default
``mk64``       Mario Kart 64 through gym-mupen64plus (:mod:`kartrl.envs.mk64`)
``carracing``  Gymnasium's ``CarRacing-v3``, discrete (:mod:`kartrl.envs.carracing`)
``gym:<id>``   any Gymnasium env with image observations and ``Discrete`` actions
               (:mod:`kartrl.envs.gym_image`)
=============  =====================================================================

Adding an env kind is one module with a builder function and one line in :data:`ENV_KINDS`
(``docs/architecture.md`` shows how). The builder is named by an entry point string, as
Gymnasium's registry does, so reading this table imports no adapter: ``kartrl --help`` stays
instant and an adapter's optional dependencies are only needed when it is used.

A builder is called with keyword arguments ``frame_skip``, ``render_mode`` and the user's env
kwargs, plus ``track`` when the kind has tracks, ``action_set`` when it takes the controller
action sets, ``obs_size`` and ``grayscale`` when it draws straight at the network's size, and
the id as its first argument when the kind takes one (``gym:<id>``). It returns a Gymnasium env
with ``Discrete`` actions and the race protocol's ``info`` keys (:mod:`kartrl.envs.race_info`);
:func:`kartrl.envs.adapters.make_agent_env` adds the resizing.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from kartrl.errors import KartrlError

__all__ = ["ENV_KINDS", "EnvKind", "env_kind", "env_label", "parse_env"]


@dataclass(frozen=True)
class EnvKind:
    """One kind of env and what it supports.

    Attributes:
        name: what ``--env`` / ``env.kind`` says (``gym`` is written ``gym:<id>``).
        entry_point: ``"module:function"`` of the builder (see the module docstring).
        summary: one line for help texts and docs.
        tracks: ``--track`` picks a course (else a track other than the default is an error).
        action_sets: the controller action sets (``env.action_set``) apply.
        start_jitter: the builder takes ``start_jitter`` (the race protocol's varied starts).
        stall_rule: the builder takes ``stall_seconds`` and ``wall_seconds`` (the training-only
            ``env.stall_seconds``, ``env.wall_seconds``).
        draws_at_size: the env draws at the network's size itself (no resize wrapper).
        takes_id: the kind is followed by ``:<id>``.
        seedable: ``reset(seed=...)`` is honoured (an emulator cannot be seeded).
    """

    name: str
    entry_point: str
    summary: str
    tracks: bool = False
    action_sets: bool = False
    start_jitter: bool = False
    stall_rule: bool = False
    draws_at_size: bool = False
    takes_id: bool = False
    seedable: bool = True

    @property
    def usage(self) -> str:
        """How a user writes it: ``kart``, ``gym:<id>``."""
        return f"{self.name}:<id>" if self.takes_id else self.name

    def builder(self) -> Callable:
        """The builder function (its module is imported now)."""
        module, _, name = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), name)

    def label(self, track: str, env_id: str | None = None) -> str:
        """What a run of this kind is called in tables: its track, or the env itself."""
        if self.tracks:
            return track
        return f"{self.name}:{env_id}" if self.takes_id else self.name


ENV_KINDS: dict[str, EnvKind] = {
    kind.name: kind
    for kind in (
        EnvKind("kart", "kartrl.envs.kart:make_kart_env", "the built-in simulator (default)",
                tracks=True, action_sets=True, start_jitter=True, stall_rule=True,
                draws_at_size=True),
        EnvKind("mk64", "kartrl.envs.mk64:make_mk64", "Mario Kart 64 through gym-mupen64plus",
                tracks=True, action_sets=True, seedable=False),
        EnvKind("carracing", "kartrl.envs.carracing:make_carracing",
                "Gymnasium's CarRacing-v3, its 5 discrete actions"),
        EnvKind("gym", "kartrl.envs.gym_image:make_gym_image",
                "any Gymnasium env with image observations and Discrete actions", takes_id=True),
    )
}  # fmt: skip
"""Every env kind, by name."""


def parse_env(text: str) -> tuple[EnvKind, str | None]:
    """``(kind, id)`` of an ``--env`` text (``kart``, ``gym:ALE/Pong-v5``, ...).

    Raises:
        KartrlError: an unknown kind, or a missing or unexpected ``:<id>``.
    """
    name, sep, env_id = str(text).strip().partition(":")
    kind = ENV_KINDS.get(name.lower())
    if kind is None:
        choices = ", ".join(k.usage for k in ENV_KINDS.values())
        raise KartrlError(f"unknown env {text!r}: choose {choices}")
    env_id = env_id.strip()
    if kind.takes_id and not env_id:
        raise KartrlError(f"{kind.usage} needs an env id after '{kind.name}:', e.g. "
                          f"{kind.name}:CarRacing-v3")  # fmt: skip
    if sep and not kind.takes_id:
        raise KartrlError(f"env {text!r}: {kind.name} takes no ':<id>'")
    return kind, (env_id if kind.takes_id else None)


def env_kind(text: str) -> EnvKind:
    """The :class:`EnvKind` of an ``--env`` text (see :func:`parse_env`)."""
    return parse_env(text)[0]


def env_label(kind: str, track: str) -> str:
    """What a run on env ``kind`` (``--env`` text) and ``track`` is called in tables: its
    track for kinds with tracks, else the env (``carracing``, ``gym:ALE/Pong-v5``)."""
    found, env_id = parse_env(kind)
    return found.label(track, env_id)
