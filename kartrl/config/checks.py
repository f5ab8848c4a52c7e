"""The checks every DRQN config passes (:class:`kartrl.config.Config` runs them on creation, so a
bad value fails before anything is built): the range and choice of each field (:data:`RULES`),
then the settings that must agree across sections (:func:`check_sections`). The choices of
``model.head``, ``replay.priority`` and ``env.kind`` are their registries', read when checked."""

from __future__ import annotations

import math

from kartrl.config.engine import Rule, choice
from kartrl.envs.registry import ENV_KINDS, env_kind
from kartrl.model.heads import HEADS
from kartrl.replay.priorities import PRIORITIES

__all__ = ["RULES", "check_sections"]


def _positive(x) -> bool:
    return x > 0


def _non_negative(x) -> bool:
    return x >= 0


def _unit(x) -> bool:
    return 0 <= x <= 1


def _known_kind(kind: str) -> bool:
    return kind.split(":", 1)[0].lower() in ENV_KINDS


RULES: tuple[Rule, ...] = (
    Rule("env.kind", _known_kind, f"expected one of {tuple(ENV_KINDS)} (gym:<id>)"),
    Rule("env.obs_height", lambda x: 8 <= x <= 2048, "need 8 to 2048 pixels (conv1 is 8x8)"),
    Rule("env.obs_width", lambda x: 8 <= x <= 2048, "need 8 to 2048 pixels (conv1 is 8x8)"),
    Rule("env.frame_skip", _positive, "need at least 1"),
    Rule("env.max_episode_steps", lambda x: x is None or x >= 1, "need None or at least 1"),
    Rule("env.reward_clip", _non_negative, "need >= 0 (0: no clipping)"),
    Rule("env.stall_seconds", _non_negative, "need >= 0 (0: the env's own rule)"),
    Rule("env.wall_seconds", _non_negative, "need >= 0 (0: off)"),
    Rule("model.channels", lambda c: len(c) == 4 and min(c) >= 1, "need 4 positive widths"),
    Rule("model.lstm_hidden", _positive, "need at least 1"),
    Rule("model.frame_stack", lambda x: 1 <= x <= 8, "need 1 to 8 frames"),
    choice("model.head", HEADS),
    Rule("replay.seq_len", lambda x: x >= 2, "need at least 2 (a loss step and its target)"),
    choice("replay.priority", PRIORITIES),
    Rule("replay.priority_eps", _positive, "need > 0 (every sequence must stay sampleable)"),
    Rule("replay.alpha", _non_negative, "need >= 0"),
    Rule("replay.beta_start", _unit, "need 0 to 1"),
    Rule("replay.beta_end", _unit, "need 0 to 1"),
    Rule("replay.td_eta", _unit, "need 0 to 1"),
    choice("replay.initial_state", ("zero", "stored")),
    Rule("learner.learning_starts", _non_negative, "need >= 0"),
    Rule("learner.train_every", _positive, "need at least 1"),
    Rule("learner.batch_size", _positive, "need at least 1"),
    Rule("learner.gamma", lambda x: 0 < x <= 1, "need 0 < gamma <= 1"),
    choice("learner.optimizer", ("rmsprop", "adam")),
    Rule("learner.lr", lambda x: 0 < x < math.inf, "need a positive step size"),
    Rule("learner.rmsprop_alpha", lambda x: 0 < x < 1, "need 0 < alpha < 1"),
    Rule("learner.optim_eps", _positive, "need > 0"),
    choice("learner.loss", ("squared", "huber")),
    Rule("learner.n_step", _positive, "need at least 1"),
    Rule("learner.grad_clip", _non_negative, "need >= 0 (0: no clipping)"),
    Rule("learner.target_update_every", _positive, "need at least 1"),
    choice("learner.target_update_unit", ("episodes", "updates")),
    Rule("learner.replay_ratio", _non_negative, "need >= 0 (0: from learner.train_every)"),
    Rule("learner.weight_sync_every", _positive, "need at least 1"),
    Rule("learner.value_rescaling", _non_negative, "need >= 0 (0: off)"),
    Rule("learner.average", lambda x: 0 <= x < 1, "need 0 (off) <= average < 1"),
    Rule("learner.lr_decay_steps", _non_negative, "need >= 0 (0: a constant step size)"),
    Rule("learner.lr_end", lambda x: 0 <= x < math.inf, "need a step size >= 0"),
    Rule("learner.lr_decay_start", _non_negative, "need >= 0 (0: decay from the start)"),
    Rule("learner.advantage", lambda x: 0 <= x < 1, "need 0 (off) <= alpha < 1"),
    Rule("explore.eps_start", _unit, "need 0 to 1"),
    Rule("explore.eps_end", _unit, "need 0 to 1"),
    Rule("explore.eps_decay_steps", _non_negative, "need >= 0"),
    Rule("explore.eps_late_steps", _non_negative, "need >= 0 (0: no second decay)"),
    Rule("explore.eps_late_start", _non_negative, "need >= 0"),
    Rule("explore.eps_late_end", _unit, "need 0 to 1"),
    Rule("explore.apex_base", _unit, "need 0 to 1"),
    Rule("explore.apex_alpha", _non_negative, "need >= 0"),
    Rule("explore.hold_longest", lambda x: x >= 1, "need at least 1 (1: no holds)"),
    Rule("explore.hold_exponent", _non_negative, "need >= 0"),
    Rule("run.total_steps", _positive, "need at least 1"),
    Rule("run.checkpoint_every", _non_negative, "need >= 0 (0: only at the end)"),
    Rule("run.keep_checkpoints", _positive, "need at least 1"),
    Rule("run.eval_episodes", _non_negative, "need >= 0 (0: none)"),
    Rule("run.eval_seed", _non_negative, "need >= 0"),
    Rule("run.end_average", _non_negative, "need >= 0 (0: off)"),
    choice("run.device", ("cpu", "cuda", "auto")),
    Rule("run.seed", lambda x: 0 <= x < 2**63, "need 0 or more"),
    Rule("run.num_envs", lambda x: 1 <= x <= 1024, "need 1 to 1024"),
    Rule("run.actors", lambda x: 0 <= x <= 1024, "need 0 (act in the learner) to 1024"),
    Rule("run.chunk_steps", _positive, "need at least 1"),
    Rule("run.torch_threads", _non_negative, "need >= 0 (0: torch's default)"),
)
"""Every check a :class:`Config` passes on creation (see :func:`kartrl.config.check_rules`)."""


def check_sections(cfg) -> None:
    """Raise :class:`ValueError` where settings of different sections of ``cfg`` disagree."""
    r = cfg.replay
    if cfg.model.frame_stack - 1 > r.burn_in:
        raise ValueError(
            f"model.frame_stack={cfg.model.frame_stack} needs replay.burn_in >= "
            f"{cfg.model.frame_stack - 1}, so every loss step's stack is inside its sequence"
        )
    if not 0 <= r.burn_in <= r.seq_len - 2:
        raise ValueError(
            f"replay.seq_len={r.seq_len}, replay.burn_in={r.burn_in}: need "
            "0 <= burn_in <= seq_len - 2 (at least one loss step and one target step)"
        )
    streams = cfg.run.num_envs * max(1, cfg.run.actors)
    if r.capacity < 2 * r.seq_len * streams:
        raise ValueError(
            f"replay.capacity={r.capacity} must be at least 2 * seq_len per env stream "
            f"({streams} streams)"
        )
    for name in cfg.env.training_env_kwargs():
        if not env_kind(cfg.env.kind).stall_rule:
            raise ValueError(
                f"env.{name} is for envs with a stall rule (the built-in simulator), "
                f"not {cfg.env.kind!r}"
            )
