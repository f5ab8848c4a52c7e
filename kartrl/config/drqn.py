"""The DRQN's configuration: sections, presets and their checks.

A :class:`Config` has six sections, one per part of the system:

==========  =====================================================================
``env``     what the agent sees and the rules that end an episode or shape what it learns
``model``   the network (:mod:`kartrl.model`)
``replay``  sequence replay and priorities (:mod:`kartrl.replay`)
``learner`` the TD targets, the loss, the optimiser and how often it updates
``explore`` epsilon-greedy exploration, optionally with random actions held (εz-greedy)
``run``     length, checkpoints, evaluations, warm start, device, seed, threads
==========  =====================================================================

The presets (``paper``, ``cpu``, ``tiny``) are in :mod:`kartrl.config.presets`.

The paper's "learning rate from 1.0 to 0.1, linear, then fixed" cannot be an optimiser step
size (an RMSProp step of 1.0 diverges at once). It reads like a second epsilon-style schedule,
so kartrl uses it for nothing and picks a working optimiser rate instead (``learner.lr``,
2.5e-4 for RMSProp as in Nature DQN).

Overrides are ``"section.field=value"`` strings (``"learner.lr=1e-3"``); a bare field name
(``"lr=1e-3"``) is accepted when it names exactly one field. The names of kartrl 0.1's single
``train`` section (``"train.gamma=0.97"``) still read, on the command line and in old run files.
Values are converted to the field's declared type and checked (:data:`RULES`) before anything is
built; an unknown preset, section or field, or a value out of range, raises :class:`ValueError`
naming it.

Example::

    cfg = build_config("cpu", ["run.total_steps=20000", "model.head=dueling"])
    blob = json.dumps(cfg.to_dict())
    assert Config.from_dict(json.loads(blob)) == cfg
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import ClassVar

from kartrl.config.checks import RULES, check_sections
from kartrl.config.engine import SectionedConfig, check_rules

__all__ = [
    "LEGACY",
    "Config",
    "EnvConfig",
    "ExploreConfig",
    "LearnerConfig",
    "ModelConfig",
    "ReplayConfig",
    "RULES",
    "RunConfig",
]


@dataclass
class EnvConfig:
    """What the environment factory is asked for, and the episode rules the learner sees.

    Attributes:
        kind: which env: ``kart`` (the built-in simulator), ``mk64``, ``carracing`` or
            ``gym:<id>`` (the table in :mod:`kartrl.envs.registry`).
        kwargs: extra env arguments as a JSON object or ``key=value,...`` text.
        track: track name (``farm``, ``raceway``, ``mountain`` for the built-in simulator).
        obs_height: observation height in pixels (the network input height H).
        obs_width: observation width in pixels (the network input width W).
        frame_skip: each action is repeated this many frames; one observation is kept.
        action_set: name of the discrete action set (``paper``: the paper's 5 actions).
        max_episode_steps: optional step limit passed to the env (``None``: env default).
        start_jitter: (envs that have a start line) start each episode up to 1.5 m aside and
            0.1 rad askew (seeded), as the race protocol does, so the agent does not learn one
            start by heart.
        stall_is_terminal: learn a "stuck" DNF (``info["stalled"]``) as the end of the episode,
            not as a time limit to bootstrap past (see :class:`kartrl.train.actor.Actor`).
        finish_is_terminal: learn a finished race (``info["finished"]``) as the end of the
            episode (the paper). ``False`` bootstraps past it as past a time limit: the last lap
            looks like the others, so a terminal finish teaches different values for the same
            picture of the start/finish line.
        reward_clip: clip each step's reward to ``[-reward_clip, reward_clip]`` before it goes
            into the replay (``0``: no clipping, the paper). Episode rows keep the env's reward.
        stall_seconds: (envs with a stall rule) cut a training episode off as stalled after
            this many game seconds without a new landmark (``0``: the env's own rule, 10 s). A
            shorter cut-off ends a crash against a wall within a few agent steps, so its cost
            is not discounted away. Evaluations and races always use the env's own rule.
        wall_seconds: (envs with a stall rule) also cut a training episode off as stalled once
            the kart has been against a wall for this many game seconds since its last new
            landmark (``0``: off). On the simulator a kart that hits a wall head-on seldom gets
            off it again, so the crash then ends the episode at once instead of after 10 s
            held against the wall. Evaluations and races never use it.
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
    stall_is_terminal: bool = True
    finish_is_terminal: bool = True
    reward_clip: float = 0.0
    stall_seconds: float = 0.0
    wall_seconds: float = 0.0

    def training_env_kwargs(self) -> dict[str, float]:
        """The arguments only the training envs get (evaluations and races get none)."""
        rules = {"stall_seconds": self.stall_seconds, "wall_seconds": self.wall_seconds}
        return {name: value for name, value in rules.items() if value > 0}


@dataclass
class ModelConfig:
    """Shape of the DRQN (see :mod:`kartrl.model`).

    Attributes:
        channels: output channels of conv1..conv4 (kernels 8/4/3/3, strides 4/4/1/1 are fixed).
        batch_norm: batch normalisation after each convolution.
        pool: 2x2 max-pool after a conv layer while its output map is at least 2x2.
        lstm_hidden: LSTM hidden size.
        head: ``paper`` (Q = V * softmax A), ``plain`` (LSTM -> Q), ``dueling``, or any
            other head of :data:`kartrl.model.heads.HEADS`.
        recurrent: ``False`` resets the LSTM state at every step (a memoryless ablation with the
            same parameters).
        frame_stack: conv1 sees the last ``k`` frames as ``k`` input channels (with
            ``recurrent=false``: the classic DQN frame stack instead of memory). The replay still
            stores each frame once; the stacks are made from the sequences.
    """

    channels: tuple[int, int, int, int] = (16, 32, 32, 64)
    batch_norm: bool = True
    pool: bool = True
    lstm_hidden: int = 128
    head: str = "paper"
    recurrent: bool = True
    frame_stack: int = 1


@dataclass
class ReplayConfig:
    """Sequence replay (see :mod:`kartrl.replay`).

    Attributes:
        capacity: frames kept (each frame is stored once, uint8).
        seq_len: sequence length L; steps ``burn_in .. L-2`` (0-based) get the loss and step
            L-1 only provides the target of step L-2.
        burn_in: number of leading steps that only warm up the LSTM.
        priority: ``uniform``, ``reward`` (the paper's: p = eps + |sum of rewards in the loss
            window|), ``td`` (Schaul et al. proportional priorities from TD errors), or any other
            rule of :data:`kartrl.replay.priorities.PRIORITIES`.
        priority_eps: floor added to every priority so zero-reward / zero-error sequences
            still get sampled (reward units for ``reward``, TD-error units for ``td``).
        alpha: priority exponent for ``td`` (``reward`` is proportional, exponent 1).
        beta_start: initial importance-sampling exponent for ``td``, annealed linearly to
            ``beta_end`` over ``run.total_steps``.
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
class LearnerConfig:
    """How the learner learns (see :mod:`kartrl.train.learner`) and how often.

    Attributes:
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
        grad_clip: max global gradient norm (``0`` disables clipping).
        target_update_every: copy Q to Q' every this many ``target_update_unit``.
        target_update_unit: ``episodes`` (paper) or ``updates``.
        replay_ratio: frames sampled per frame inserted into the replay (``batch_size *
            seq_len`` per update), held by the loop and, with actor processes, by the rate
            limiter of :mod:`kartrl.train.limiter`; ``0``: one update every ``train_every``
            env steps, which is ``batch_size * seq_len / train_every`` (16 in the cpu preset).
        weight_sync_every: with actor processes, publish the acting network to them every
            this many updates.
        value_rescaling: ``eps`` of R2D2's value rescaling ``h(x) = sign(x)(sqrt(|x|+1)-1) +
            eps x`` (1e-3 there): the networks learn ``h(Q)`` (``0``: off, the paper's Q).
        average: decay per update of a moving average of the online network that acting,
            evaluations and checkpoints use (``0``: the online network; 0.99-0.999 smooth
            the greedy policy from update to update).
        lr_decay_steps: env steps over which the step size falls linearly from ``lr`` to
            ``lr_end``, then stays there (``0``: ``lr`` throughout). One command's version of
            the shipped models' second stage, trained on at a fifth of the step size.
        lr_end: the step size at the end of that decay.
        lr_decay_start: the env step the decay begins at (``lr`` until then).
        advantage: advantage learning's ``alpha`` (Bellemare et al. 2016; 0.9 there): each
            target less ``alpha`` times the target network's gap between the best action and
            the one taken, which widens the gaps between actions (``0``: off).
    """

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
    grad_clip: float = 10.0
    target_update_every: int = 10
    target_update_unit: str = "episodes"
    replay_ratio: float = 0.0
    weight_sync_every: int = 25
    value_rescaling: float = 0.0
    average: float = 0.0
    lr_decay_steps: int = 0
    lr_end: float = 0.0
    lr_decay_start: int = 0
    advantage: float = 0.0


@dataclass
class ExploreConfig:
    """Epsilon-greedy exploration: linear from ``eps_start`` to ``eps_end`` (then kept, or
    falling again late in the run), or Ape-X's fixed rate per env; a random action is held for
    one decision, or for several (εz-greedy, :class:`kartrl.train.policy.HeldExploration`).

    Attributes:
        eps_start: initial exploration rate.
        eps_end: exploration rate after the decay.
        eps_decay_steps: env steps over which epsilon decays linearly.
        eps_late_steps: a second decay (``0``: none, ``eps_end`` is kept): from env step
            ``eps_late_start`` epsilon falls linearly to ``eps_late_end`` over this many steps.
        eps_late_start: the env step the second decay begins at.
        eps_late_end: the rate it falls to (then kept).
        per_env: instead of the schedule, env ``i`` of ``M`` (over all actors) explores at
            ``apex_base ** (1 + apex_alpha * i / (M - 1))`` throughout (Ape-X; 0.4 and 7 there),
            so some envs explore a lot and others act almost greedily.
        apex_base: the base of those rates.
        apex_alpha: their spread.
        hold_longest: εz-greedy (Dabney et al. 2021): a random action is held for ``n``
            decisions, ``n`` from 1 to this many with probability proportional to
            ``n ** -hold_exponent`` (``1``: plain epsilon-greedy, a new choice every decision).
        hold_exponent: that distribution's exponent (2 in the paper).
    """

    eps_start: float = 1.0
    eps_end: float = 0.1
    eps_decay_steps: int = 150_000
    eps_late_steps: int = 0
    eps_late_start: int = 0
    eps_late_end: float = 0.01
    per_env: bool = False
    apex_base: float = 0.4
    apex_alpha: float = 7.0
    hold_longest: int = 1
    hold_exponent: float = 2.0


@dataclass
class RunConfig:
    """The run around the learning: its length, checkpoints, evaluations and machine.

    Attributes:
        total_steps: environment steps to train for.
        checkpoint_every: env steps between checkpoints (``0``: only at the end).
        keep_checkpoints: the newest this many checkpoints keep their replay snapshot, so a
            resume can pass over a damaged newest pair; older checkpoints stay without one.
        eval_episodes: greedy episodes raced at every checkpoint (``0``: none); the results go
            to the run's ``evaluations`` table and ``checkpoints/best`` names the best
            checkpoint (see :mod:`kartrl.train.validation`).
        eval_seed: those episodes start from seeds ``eval_seed``, ``eval_seed + 1``, ...
        end_average: at the end of a run (``total_steps`` reached, not on a stop), write
            ``checkpoints/mean_last_K.h5``, the mean of the last ``K`` checkpoints' networks
            (``mean_last_N.h5`` of all ``N`` in a run that wrote fewer; none with one), race it
            as one more checkpoint and point ``checkpoints/best`` at it where it ranks above
            the best evaluated one (more races finished, or as many and a higher mean reward),
            so ``kartrl race`` and ``latest-run`` take it (``0``: off; ``best`` stays the best
            evaluated checkpoint). See :meth:`kartrl.train.keeper.RunKeeper.end`.
        init_from: a checkpoint file whose online network starts this run (``""``: random
            weights); the target network starts as its copy. Replay, optimiser, exploration
            schedule and counters start fresh. The network sections must match.
        init_optimizer: with ``init_from``, also take the checkpoint's optimiser moments (same
            ``learner.optimizer``; this config's step size and other settings). A fresh
            RMSProp's first steps are several times ``learner.lr`` on every weight.
        device: ``cpu``, ``cuda`` or ``auto``.
        seed: seed for torch, numpy and the env (0 or more).
        num_envs: envs each actor steps together, with one batched forward of the network;
            each feeds its own replay stream (``kartrl train --envs``).
        actors: actor processes on Ray, each with ``num_envs`` envs (``0``: act in the
            learner's process; ``kartrl train --actors``; :mod:`kartrl.train.distributed`).
        chunk_steps: with actor processes, steps of its envs an actor takes per call before it
            hands the frames to the learner.
        torch_threads: torch intra-op threads (``0``: torch's default; see
            :mod:`kartrl.machine` for why the default is one).
    """

    total_steps: int = 500_000
    checkpoint_every: int = 50_000
    keep_checkpoints: int = 2
    eval_episodes: int = 0
    eval_seed: int = 1000
    end_average: int = 0
    init_from: str = ""
    init_optimizer: bool = False
    device: str = "auto"
    seed: int = 0
    num_envs: int = 1
    actors: int = 0
    chunk_steps: int = 16
    torch_threads: int = 1


_MOVED = {
    "env": ("stall_is_terminal", "finish_is_terminal", "reward_clip", "stall_seconds"),
    "learner": tuple(LearnerConfig.__dataclass_fields__),
    "explore": tuple(ExploreConfig.__dataclass_fields__),
    "run": tuple(RunConfig.__dataclass_fields__),
}
LEGACY = {
    f"train.{name}": f"{section}.{name}" for section, names in _MOVED.items() for name in names
}
"""kartrl 0.1's ``train.<field>`` names and where each field lives now."""


@dataclass
class Config(SectionedConfig):
    """The full configuration of a run; ``preset`` records where it started from."""

    preset: str = "cpu"
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    run: RunConfig = field(default_factory=RunConfig)

    LEGACY = LEGACY
    TRACK_SETTINGS: ClassVar[dict[str, dict[str, tuple[str, ...]]]] = {}

    @classmethod
    def build(cls, preset_name: str, overrides: Iterable[str] = ()) -> Config:
        """The named preset with ``"key=value"`` overrides applied (what the CLI calls).

        When the preset has settings for the chosen track of the built-in simulator
        (:data:`kartrl.config.presets.TRACK_SETTINGS`), they go in first and the overrides
        after them, so that anything given by hand wins.
        """
        overrides = list(overrides)
        cfg = super().build(preset_name, overrides)
        if cfg.env.kind == "kart":
            track_sets = cls.TRACK_SETTINGS.get(preset_name, {}).get(cfg.env.track, ())
            if track_sets:
                cfg = super().build(preset_name, [*track_sets, *overrides])
        return cfg

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ValueError` for an out-of-range or inconsistent setting."""
        check_rules(self, RULES)
        check_sections(self)

    @property
    def obs_shape(self) -> tuple[int, int]:
        """``(H, W)`` of the network input."""
        return (self.env.obs_height, self.env.obs_width)
