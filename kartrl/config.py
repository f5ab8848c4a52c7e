"""Typed training configuration: dataclasses, presets and ``key=value`` overrides.

A :class:`Config` groups four sections, one per box of the design: :class:`EnvConfig`,
:class:`ModelConfig`, :class:`ReplayConfig` and :class:`TrainConfig`. Three presets exist:

``paper``
    The numbers of Chen et al. (320x240 grey input, the 32-64-128-256 conv stack, LSTM of 900,
    minibatch 40, sequences of 8 with a burn-in of 4, 10 000-frame replay, reward-proportional
    priority, gamma 0.9, RMSProp, epsilon 1.0 -> 0.1, target copy every N episodes). Meant for a
    GPU: one update pushes 40 x 8 frames of 240x320 through the network.
``cpu`` (default)
    Same kernels, strides, heads and sequence scheme, but 72x136 grey input, narrower channels
    (16-32-32-64) and an LSTM of 128, so that env + actor + learner run at a few hundred env
    steps/s on two cores. 72x136 is chosen so that the stride-4 convs and the pools tile the
    whole frame (at 60x80 conv2 would never see the bottom 40% of the image, at 72x96 the right
    quarter) and the final 1x2 map keeps left and right apart; see :mod:`kartrl.model`.
    Minibatch 16 x 8 and one update per 8 env steps: measured on the 2-core dev machine, the
    learner does ~37 updates/s, and the whole loop on the farm track ~275 env steps/s
    (~640 steps/s for acting alone); see ``benchmarks/learner_throughput.py``. It also departs
    from the paper where that was needed to learn within the budget (measured in
    ``docs/training.md``): no batch norm, 3-step double-DQN targets, epsilon decaying over 100k
    steps, 400k steps in all, the ``plain`` head (``--set model.head=paper`` for the
    paper's two streams), rewards clipped to 1 and the finish line bootstrapped past.
``tiny``
    A few-second configuration for tests.

The paper's "learning rate from 1.0 to 0.1, linear, then fixed" cannot be an optimiser step
size (an RMSProp step of 1.0 diverges at once). It reads like a second epsilon-style schedule,
so kartrl uses it for nothing and picks a working optimiser rate instead (``train.lr``,
2.5e-4 for RMSProp as in Nature DQN; see :class:`TrainConfig`).

Overrides are ``"section.field=value"`` strings (``"train.lr=1e-3"``); a bare field name
(``"lr=1e-3"``) is accepted when it names exactly one field. Values are converted to the field's
declared type; an unknown preset, section or field raises :class:`ValueError` naming it.

Example::

    cfg = build_config("cpu", ["train.total_steps=20000", "model.head=dueling"])
    blob = json.dumps(cfg.to_dict())
    assert Config.from_dict(json.loads(blob)) == cfg
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Union

__all__ = [
    "Config",
    "EnvConfig",
    "ModelConfig",
    "ReplayConfig",
    "TrainConfig",
    "PRESETS",
    "build_config",
    "apply_overrides",
    "preset",
]


@dataclass
class EnvConfig:
    """What the environment factory is asked for.

    Attributes:
        kind: which env: ``kart`` (the built-in simulator), ``mk64``, ``carracing`` or
            ``gym:<id>`` (see :mod:`kartrl.envs.adapters`).
        kwargs: extra env arguments as a JSON object or ``key=value,...`` text.
        track: track name (``farm``, ``raceway``, ``mountain`` for the built-in simulator).
        obs_height: observation height in pixels (the network input height H).
        obs_width: observation width in pixels (the network input width W).
        frame_skip: each action is repeated this many frames; one observation is kept.
        action_set: name of the discrete action set (``paper``: the paper's 5 actions).
        max_episode_steps: optional step limit passed to the env (``None``: env default).
        start_jitter: (``kart`` only) start each episode up to 1.5 m aside and 0.1 rad askew
            (seeded), as the race protocol does, so the agent does not learn one start by heart.
    """

    kind: str = "kart"
    kwargs: str = ""
    track: str = "farm"
    obs_height: int = 72
    obs_width: int = 136
    frame_skip: int = 4
    action_set: str = "paper"
    max_episode_steps: int | None = None
    start_jitter: bool = True


@dataclass
class ModelConfig:
    """Shape of the DRQN (see :mod:`kartrl.model`).

    Attributes:
        channels: output channels of conv1..conv4 (kernels 8/4/3/3, strides 4/4/1/1 are fixed).
        batch_norm: batch normalisation after each convolution.
        pool: 2x2 max-pool after a conv layer while its output map is at least 2x2.
        lstm_hidden: LSTM hidden size.
        head: ``paper`` (Q = V * softmax A), ``plain`` (LSTM -> Q) or ``dueling``.
        recurrent: ``False`` resets the LSTM state at every step (a memoryless ablation with the
            same parameters).
    """

    channels: tuple[int, int, int, int] = (16, 32, 32, 64)
    batch_norm: bool = True
    pool: bool = True
    lstm_hidden: int = 128
    head: str = "paper"
    recurrent: bool = True


@dataclass
class ReplayConfig:
    """Sequence replay (see :mod:`kartrl.replay`).

    Attributes:
        capacity: frames kept (each frame is stored once, uint8).
        seq_len: sequence length L; steps ``burn_in .. L-2`` (0-based) get the loss and step
            L-1 only provides the target of step L-2.
        burn_in: number of leading steps that only warm up the LSTM.
        priority: ``uniform``, ``reward`` (the paper's: p = eps + |sum of rewards in the loss
            window|) or ``td`` (Schaul et al. proportional priorities from TD errors).
        priority_eps: floor added to every priority so zero-reward / zero-error sequences
            still get sampled (reward units for ``reward``, TD-error units for ``td``).
        alpha: priority exponent for ``td`` (``reward`` is proportional, exponent 1).
        beta_start: initial importance-sampling exponent for ``td``, annealed linearly to
            ``beta_end`` over ``train.total_steps``.
        beta_end: final importance-sampling exponent.
        td_eta: sequence TD priority = eta * max|delta| + (1 - eta) * mean|delta| (R2D2).
        initial_state: ``zero`` (DRQN: each sequence starts from a zero LSTM state) or
            ``stored`` (R2D2: the actor's recurrent state is stored per frame as float16 and the
            state at the sequence start is used).
    """

    capacity: int = 30_000
    seq_len: int = 8
    burn_in: int = 4
    priority: str = "reward"
    priority_eps: float = 0.5
    alpha: float = 0.6
    beta_start: float = 0.4
    beta_end: float = 1.0
    td_eta: float = 0.9
    initial_state: str = "zero"


@dataclass
class TrainConfig:
    """Training loop, learner and exploration.

    Attributes:
        total_steps: environment steps to train for.
        learning_starts: env steps collected before the first update.
        train_every: one learner update every this many env steps.
        batch_size: sequences per minibatch.
        gamma: discount factor.
        optimizer: ``rmsprop`` (paper) or ``adam``.
        lr: optimiser step size (see the module docstring for the paper's "1.0 -> 0.1").
        rmsprop_alpha: RMSProp smoothing constant.
        optim_eps: optimiser epsilon.
        loss: ``squared`` (paper, mean of squared TD errors) or ``huber``.
        double_dqn: pick the bootstrap action with the online net (van Hasselt et al.).
        n_step: reward steps per TD target, up to the sequence's end (1: the paper's one-step
            targets; R2D2 uses 5).
        stall_is_terminal: learn a "stuck" DNF (``info["stalled"]``) as the end of the episode,
            not as a time limit to bootstrap past (see :class:`kartrl.train.actor.Actor`).
        finish_is_terminal: learn a finished race (``info["finished"]``) as the end of the
            episode (the paper). ``False`` bootstraps past it as past a time limit: the last lap
            looks like the others, so a terminal finish teaches different values for the same
            picture of the start/finish line.
        reward_clip: clip each step's reward to ``[-reward_clip, reward_clip]`` before it goes
            into the replay (``0``: no clipping, the paper). Episode rows keep the env's reward.
        stall_seconds: (``kart`` only) cut a training episode off as stalled after this many
            game seconds without a new landmark (``0``: the env's own rule, 10 s). A shorter
            cut-off ends a crash against a wall within a few agent steps, so its cost is not
            discounted away. Evaluations and races always use the env's own rule.
        grad_clip: max global gradient norm (``0`` disables clipping).
        target_update_every: copy Q to Q' every this many ``target_update_unit``.
        target_update_unit: ``episodes`` (paper) or ``updates``.
        eps_start: initial exploration rate.
        eps_end: final exploration rate (kept after the decay).
        eps_decay_steps: env steps over which epsilon decays linearly.
        checkpoint_every: env steps between checkpoints (``0``: only at the end).
        eval_episodes: greedy episodes raced at every checkpoint (``0``: none); the results go
            to the run's ``evaluations`` table and ``checkpoints/best`` names the best
            checkpoint (see :mod:`kartrl.train.validation`).
        eval_seed: those episodes start from seeds ``eval_seed``, ``eval_seed + 1``, ...
        init_from: a checkpoint file whose online network starts this run (``""``: random
            weights); the target network starts as its copy. Replay, optimiser, exploration
            schedule and counters start fresh. The network sections must match.
        init_optimizer: with ``init_from``, also take the checkpoint's optimiser moments (same
            ``train.optimizer``; this config's step size and other settings). A fresh RMSProp's
            first steps are several times ``train.lr`` on every weight.
        device: ``cpu``, ``cuda`` or ``auto``.
        seed: seed for torch, numpy and the env.
        torch_threads: torch intra-op threads (``0``: leave torch's default).
    """

    total_steps: int = 500_000
    learning_starts: int = 2_000
    train_every: int = 8
    batch_size: int = 16
    gamma: float = 0.9
    optimizer: str = "rmsprop"
    lr: float = 2.5e-4
    rmsprop_alpha: float = 0.95
    optim_eps: float = 1e-5
    loss: str = "squared"
    double_dqn: bool = False
    n_step: int = 1
    stall_is_terminal: bool = True
    finish_is_terminal: bool = True
    reward_clip: float = 0.0
    stall_seconds: float = 0.0
    grad_clip: float = 10.0
    target_update_every: int = 10
    target_update_unit: str = "episodes"
    eps_start: float = 1.0
    eps_end: float = 0.1
    eps_decay_steps: int = 150_000
    checkpoint_every: int = 50_000
    eval_episodes: int = 0
    eval_seed: int = 1000
    init_from: str = ""
    init_optimizer: bool = False
    device: str = "auto"
    seed: int = 0
    torch_threads: int = 0


_CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("model", "head"): ("paper", "plain", "dueling"),
    ("replay", "priority"): ("uniform", "reward", "td"),
    ("replay", "initial_state"): ("zero", "stored"),
    ("train", "optimizer"): ("rmsprop", "adam"),
    ("train", "loss"): ("squared", "huber"),
    ("train", "target_update_unit"): ("episodes", "updates"),
    ("train", "device"): ("cpu", "cuda", "auto"),
}

_SECTIONS = ("env", "model", "replay", "train")


@dataclass
class Config:
    """The full configuration of a run; ``preset`` records where it started from."""

    preset: str = "cpu"
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ValueError` for inconsistent or out-of-range settings."""
        check_choices(self, _CHOICES)
        r = self.replay
        if r.seq_len < 2 or not 0 <= r.burn_in <= r.seq_len - 2:
            raise ValueError(
                f"replay.seq_len={r.seq_len}, replay.burn_in={r.burn_in}: need seq_len >= 2 and "
                "0 <= burn_in <= seq_len - 2 (at least one loss step and one target step)"
            )
        if r.capacity < 2 * r.seq_len:
            raise ValueError(f"replay.capacity={r.capacity} must be at least 2 * seq_len")
        if len(self.model.channels) != 4 or min(self.model.channels) < 1:
            raise ValueError(f"model.channels={self.model.channels}: need 4 positive widths")
        if self.env.obs_height < 8 or self.env.obs_width < 8:
            raise ValueError("env.obs_height and env.obs_width must be at least 8 (conv1 is 8x8)")
        t = self.train
        if t.n_step < 1:
            raise ValueError(f"train.n_step={t.n_step} must be at least 1")
        if t.eval_episodes < 0:
            raise ValueError(f"train.eval_episodes={t.eval_episodes} must be >= 0 (0: none)")
        if t.reward_clip < 0:
            raise ValueError(f"train.reward_clip={t.reward_clip} must be >= 0 (0: no clipping)")
        if t.stall_seconds < 0:
            raise ValueError(f"train.stall_seconds={t.stall_seconds} must be >= 0 (0: the env's)")
        if t.stall_seconds > 0 and self.env.kind != "kart":
            raise ValueError("train.stall_seconds is for the built-in simulator (env.kind=kart)")
        if t.batch_size < 1 or t.train_every < 1 or t.target_update_every < 1:
            raise ValueError("train.batch_size, train_every, target_update_every must be >= 1")

    @property
    def obs_shape(self) -> tuple[int, int]:
        """``(H, W)`` of the network input."""
        return (self.env.obs_height, self.env.obs_width)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ValueError`."""
        return sections_from_dict(cls, data, _SECTIONS, "config")


def check_choices(cfg: Any, choices: dict[tuple[str, str], tuple[str, ...]]) -> None:
    """Raise :class:`ValueError` when a ``(section, field)`` of ``cfg`` is not one of its
    allowed values."""
    for (section, name), allowed in choices.items():
        value = getattr(getattr(cfg, section), name)
        if value not in allowed:
            raise ValueError(f"{section}.{name}={value!r}: expected one of {allowed}")


def sections_from_dict(cls: type, data: dict[str, Any], sections: tuple[str, ...], what: str):
    """Build a sectioned config dataclass ``cls`` from its ``to_dict()`` form.

    ``preset`` is copied; every other key must be one of ``sections`` and each of its fields a
    declared field, converted to the declared type. Unknown names raise :class:`ValueError`
    naming ``what`` (``"config"``, ``"supervised config"``).
    """
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "preset":
            kwargs[key] = str(value)
            continue
        if key not in sections:
            raise ValueError(f"unknown {what} section {key!r}")
        section_cls = type(getattr(cls(), key))
        hints = typing.get_type_hints(section_cls)
        fields = {}
        for name, raw in value.items():
            if name not in hints:
                raise ValueError(f"unknown {what} field {key}.{name}")
            fields[name] = _coerce(raw, hints[name], f"{key}.{name}")
        kwargs[key] = section_cls(**fields)
    return cls(**kwargs)


def _paper() -> Config:
    return Config(
        preset="paper",
        env=EnvConfig(obs_height=240, obs_width=320),
        model=ModelConfig(channels=(32, 64, 128, 256), lstm_hidden=900, head="paper"),
        replay=ReplayConfig(capacity=10_000, seq_len=8, burn_in=4, priority="reward"),
        train=TrainConfig(
            total_steps=2_000_000,
            learning_starts=5_000,
            train_every=4,
            batch_size=40,
            gamma=0.9,
            optimizer="rmsprop",
            lr=2.5e-4,
            eps_decay_steps=500_000,
            target_update_every=10,
            target_update_unit="episodes",
        ),
    )


def _cpu() -> Config:
    # The recipe of the shipped farm model (models/README.md, docs/training.md): departures from
    # the paper that made the DRQN learn on two cores. No batch norm (its train/eval statistics
    # disagree between learner, target and actor), 3-step double-DQN targets, a faster epsilon
    # decay, and the plain head, which learnt fastest of the heads tried. Rewards clipped to 1
    # and the finish bootstrapped past: every lap then pays the same for the same picture, so the
    # start/finish line no longer looks like a 100-point cliff on laps 1 and 2.
    return Config(
        preset="cpu",
        model=ModelConfig(batch_norm=False, head="plain"),
        train=TrainConfig(
            total_steps=400_000,
            eps_decay_steps=100_000,
            n_step=3,
            double_dqn=True,
            finish_is_terminal=False,
            reward_clip=1.0,
            checkpoint_every=25_000,
            eval_episodes=5,
        ),
    )


def _tiny() -> Config:
    return Config(
        preset="tiny",
        env=EnvConfig(obs_height=36, obs_width=36, max_episode_steps=50),
        model=ModelConfig(channels=(4, 8, 8, 8), lstm_hidden=16),
        replay=ReplayConfig(capacity=400, seq_len=6, burn_in=2),
        train=TrainConfig(
            total_steps=300,
            learning_starts=50,
            train_every=4,
            batch_size=4,
            eps_decay_steps=200,
            checkpoint_every=0,
            target_update_every=20,
            target_update_unit="updates",
            device="cpu",
        ),
    )


PRESETS = {"paper": _paper, "cpu": _cpu, "tiny": _tiny}


def preset(name: str) -> Config:
    """A fresh copy of the named preset; unknown names raise :class:`ValueError`."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}: expected one of {sorted(PRESETS)}") from None


def build_config(preset_name: str = "cpu", overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The named preset with ``"key=value"`` overrides applied (what the CLI calls)."""
    cfg = apply_overrides(preset(preset_name), overrides)
    cfg.preset = preset_name
    return cfg


def apply_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A copy of ``cfg`` with ``"section.field=value"`` (or unique ``"field=value"``) applied."""
    data = cfg.to_dict()
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"override {item!r} is not of the form key=value")
        section, name = _resolve_key(key)
        hints = typing.get_type_hints(type(getattr(cfg, section)))
        data[section][name] = _parse(raw.strip(), hints[name], f"{section}.{name}")
    return Config.from_dict(data)


def _resolve_key(key: str) -> tuple[str, str]:
    if "." in key:
        section, _, name = key.partition(".")
        if section not in _SECTIONS:
            raise ValueError(f"unknown config section {section!r} in {key!r}: use {_SECTIONS}")
        names = {f.name for f in dataclasses.fields(getattr(Config(), section))}
        if name not in names:
            raise ValueError(f"unknown config field {key!r}; {section} has {sorted(names)}")
        return section, name
    matches = [
        s for s in _SECTIONS if key in {f.name for f in dataclasses.fields(getattr(Config(), s))}
    ]
    if not matches:
        raise ValueError(f"unknown config field {key!r}")
    if len(matches) > 1:
        raise ValueError(f"ambiguous config field {key!r}: prefix it with one of {matches}")
    return matches[0], key


def _parse(raw: str, hint: Any, where: str) -> Any:
    """Convert the text of an override to a value of type ``hint``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        if raw.lower() in ("none", "null") and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _parse(raw, inner, where)
    if origin is tuple:
        parts = [p for p in raw.strip("()[] ").split(",") if p.strip()]
        return tuple(_parse(p.strip(), args[0], where) for p in parts)
    if hint is bool:
        low = raw.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{where}: cannot read {raw!r} as a bool")
    try:
        if hint is int:
            return int(float(raw)) if "e" in raw.lower() else int(raw.replace("_", ""))
        if hint is float:
            return float(raw)
    except ValueError:
        raise ValueError(f"{where}: cannot read {raw!r} as {hint.__name__}") from None
    return raw


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Convert a JSON-decoded value to type ``hint`` (lists to tuples, ints to floats)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(value, inner, where)
    if origin is tuple:
        return tuple(_coerce(v, args[0], where) for v in value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, bool, str) and not isinstance(value, hint):
        raise ValueError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value
