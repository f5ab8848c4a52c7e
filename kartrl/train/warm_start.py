"""Starting a run from a trained network (``run.init_from``, ``kartrl train --init-from``)."""

from __future__ import annotations

from kartrl.config import Config
from kartrl.runs import Checkpoint, load_checkpoint

__all__ = ["load_warm_start"]


def load_warm_start(cfg: Config, n_actions: int) -> Checkpoint:
    """The checkpoint named by ``run.init_from``, checked against the config's network, the
    env's ``n_actions`` and, with ``run.init_optimizer``, its optimiser.

    Raises:
        ValueError: the action count or the optimiser does not fit.
        RunError: a bad file, or an architecture that does not match.
    """
    r = cfg.run
    warm = load_checkpoint(r.init_from, expect=cfg)
    if warm.n_actions != n_actions:
        raise ValueError(
            f"run.init_from={r.init_from}: {warm.n_actions} actions, the env has {n_actions}"
        )
    moments = (warm.optimizer_state or {}).get("state")
    if r.init_optimizer and (not moments or warm.config.learner.optimizer != cfg.learner.optimizer):
        raise ValueError(
            f"run.init_optimizer: {r.init_from} has no {cfg.learner.optimizer} moments"
        )
    return warm
