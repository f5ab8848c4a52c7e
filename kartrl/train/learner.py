"""The learner: sequence TD targets, masked loss, optimiser step, target network.

For a sampled sequence of ``L`` steps (``B`` burn-in), the online network is unrolled over all
``L`` frames from the sequence's initial state (zero, or the stored actor state) with the
burn-in steps run without gradient; the target network (eval mode, no gradient) is unrolled over
the same frames from the same state. For each loss step ``k`` (``B <= k <= L-2``)::

    y_k = r_k + gamma * (1 - terminated_k) * Q'(o_{k+1}, a*)
    a*  = argmax_a Q'(o_{k+1}, a)        (or argmax_a Q(o_{k+1}, a) with double DQN)

With ``learner.advantage > 0`` (advantage learning, Bellemare et al. 2016, "Increasing the
action gap") the target also takes ``alpha * (max_a Q'(o_k, a) - Q'(o_k, a_k))`` off, so that
an action worse than the greedy one is learnt as worse by more than it costs; the greedy action's
target is unchanged.

The loss is the mean over loss steps of ``w * (y_k - Q(o_k, a_k))**2`` (``huber``: the
smooth-L1 of the difference), ``w`` the importance weight of the sequence. Steps outside the
loss mask carry exactly zero loss and gradient.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from kartrl.config import Config
from kartrl.machine import resolve_device
from kartrl.model import DRQN, build_model
from kartrl.replay.batch import SequenceBatch

__all__ = [
    "Learner",
    "UpdateResult",
    "sequence_targets",
    "sequence_loss",
    "value_rescale",
    "value_unscale",
]


def value_rescale(x: torch.Tensor, eps: float) -> torch.Tensor:
    """R2D2's ``h(x) = sign(x) (sqrt(|x| + 1) - 1) + eps x``: the network learns ``h(Q)``, so
    long horizons and large returns stay in a small range."""
    return torch.sign(x) * (torch.sqrt(x.abs() + 1.0) - 1.0) + eps * x


def value_unscale(x: torch.Tensor, eps: float) -> torch.Tensor:
    """The inverse of :func:`value_rescale`."""
    root = (torch.sqrt(1.0 + 4.0 * eps * (x.abs() + 1.0 + eps)) - 1.0) / (2.0 * eps)
    return torch.sign(x) * (root.pow(2) - 1.0)


def sequence_targets(
    q_online: torch.Tensor,
    q_target: torch.Tensor,
    batch: SequenceBatch,
    gamma: float,
    double_dqn: bool = False,
    n_step: int = 1,
    rescale: float = 0.0,
    advantage: float = 0.0,
) -> torch.Tensor:
    """TD targets ``y`` of shape ``(N, L)``; column ``L-1`` is zero (it has no successor).

    With ``n_step > 1`` the target of step ``t`` sums the rewards of up to ``n_step`` steps
    ``t .. t+n-1`` that lie inside the sequence and the episode, then bootstraps from the frame
    after the last of them: ``y_t = sum_k gamma^k r_{t+k} + gamma^m max_a Q'(s_{t+m}, a)``
    (``m`` the steps used; no bootstrap after a termination). Near the sequence's end fewer
    steps fit, so the last loss step is always a one-step target, as in the paper.

    Args:
        q_online: ``(N, L, A)`` online Q values (only used for double DQN; detached).
        q_target: ``(N, L, A)`` target-network Q values.
        batch: the sequences.
        gamma: discount.
        double_dqn: choose the bootstrap action with the online network.
        n_step: most reward steps per target (1: the paper's one-step Q-learning).
        rescale: with ``eps > 0`` the networks hold ``h(Q)`` (:func:`value_rescale`): the
            bootstrap values are unscaled, the return is summed, and the target is ``h`` of it.
        advantage: advantage learning's ``alpha`` (``0``: off): the target of step ``t`` less
            ``alpha * (max_a Q'(s_t, a) - Q'(s_t, a_t))``, in the networks' own values (after
            ``h`` where rescaled).
    """
    with torch.no_grad():
        nxt = q_target[:, 1:]
        if double_dqn:
            best = q_online[:, 1:].detach().argmax(dim=-1, keepdim=True)
            boot = nxt.gather(-1, best).squeeze(-1)
        else:
            boot = nxt.max(dim=-1).values  # boot[:, j]: value of the frame after step j
        if rescale > 0:
            boot = value_unscale(boot, rescale)
        rewards, done = batch.rewards[:, :-1], batch.terminated[:, :-1]
        valid = batch.loss_mask[:, :-1]  # step j is a real transition inside the episode
        steps = rewards.shape[1]
        y = torch.zeros_like(rewards)
        for t in range(steps):
            acc = rewards[:, t].clone()
            disc = torch.full_like(acc, gamma)
            alive = 1.0 - done[:, t]
            target = acc + disc * alive * boot[:, t]
            for j in range(t + 1, min(t + n_step, steps)):
                extend = alive * valid[:, j]
                acc = acc + extend * disc * rewards[:, j]
                disc = torch.where(extend > 0, disc * gamma, disc)
                alive = extend * (1.0 - done[:, j])
                target = torch.where(extend > 0, acc + disc * alive * boot[:, j], target)
            y[:, t] = target
        if rescale > 0:
            y = value_rescale(y, rescale)
        if advantage > 0:
            here = q_target[:, :-1]
            taken = here.gather(-1, batch.actions[:, :-1].unsqueeze(-1)).squeeze(-1)
            y = y - advantage * (here.max(dim=-1).values - taken)
        return F.pad(y, (0, 1))


def sequence_loss(
    q_online: torch.Tensor, targets: torch.Tensor, batch: SequenceBatch, kind: str = "squared"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Masked, importance-weighted TD loss and the per-step TD errors ``(N, L)`` (detached).

    Only steps with ``batch.loss_mask == 1`` contribute; the loss is their weighted mean.
    """
    q_taken = q_online.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    delta = targets - q_taken
    if kind == "squared":
        per_step = delta.pow(2)
    elif kind == "huber":
        per_step = F.smooth_l1_loss(q_taken, targets, reduction="none")
    else:
        raise ValueError(f"unknown loss {kind!r}")
    mask = batch.loss_mask
    weighted = per_step * mask * batch.weights.unsqueeze(1)
    loss = weighted.sum() / mask.sum().clamp(min=1.0)
    return loss, (delta * mask).detach()


@dataclass
class UpdateResult:
    """What one update measured; ``abs_td`` ``(N, L)`` feeds ``td`` priorities."""

    loss: float
    mean_q: float
    td_error: float
    grad_norm: float
    lr: float
    abs_td: np.ndarray


class Learner:
    """Owns the online and target networks, the optimiser and their counters.

    Its whole state is one nested dict, :meth:`state_dict` (after Acme's ``TrainingState``):
    checkpoints save and restore it as one group, and nothing outside reaches into its parts.
    The network to act with is :attr:`policy`: the online network, or with
    ``learner.average > 0`` an exponential moving average of it (Polyak averaging, updated
    after every step), which actors act with, evaluations race and checkpoints ship.

    Args:
        cfg: the full config (its model and learner sections are used).
        n_actions: size of the discrete action space.
        device: overrides ``cfg.run.device``.
    """

    def __init__(self, cfg: Config, n_actions: int, device: torch.device | str | None = None):
        self.cfg = cfg
        self.n_actions = n_actions
        self.device = torch.device(device) if device is not None else resolve_device(cfg.run.device)
        self.online: DRQN = build_model(cfg.obs_shape, n_actions, cfg.model).to(self.device)
        self.target: DRQN = copy.deepcopy(self.online)
        self.target.eval().requires_grad_(False)
        self.average: DRQN | None = None
        if cfg.learner.average > 0:
            self.average = copy.deepcopy(self.online).eval().requires_grad_(False)
        self.optimizer = self._make_optimizer()
        self.updates = 0
        self.episodes = 0
        self.target_syncs = 0
        self._last_sync = 0  # value of the sync unit's counter at the last copy

    @property
    def policy(self) -> DRQN:
        """The network actors act with and evaluations race: the online network itself, or its
        moving average (``learner.average``)."""
        return self.average if self.average is not None else self.online

    @torch.no_grad()
    def _update_average(self) -> None:
        decay = self.cfg.learner.average
        for avg, new in zip(self.average.parameters(), self.online.parameters(), strict=True):
            avg.lerp_(new, 1.0 - decay)
        for avg, new in zip(self.average.buffers(), self.online.buffers(), strict=True):
            avg.copy_(new)

    def _make_optimizer(self) -> torch.optim.Optimizer:
        t = self.cfg.learner
        params = self.online.parameters()
        if t.optimizer == "rmsprop":
            return torch.optim.RMSprop(params, lr=t.lr, alpha=t.rmsprop_alpha, eps=t.optim_eps)
        if t.optimizer == "adam":
            return torch.optim.Adam(params, lr=t.lr, eps=t.optim_eps)
        raise ValueError(f"unknown optimizer {t.optimizer!r}")

    def set_lr(self, value: float) -> None:
        """The optimiser's step size from the next update on (a schedule's)."""
        for group in self.optimizer.param_groups:
            group["lr"] = value

    def sync_target(self) -> None:
        """Copy Q into Q'."""
        self.target.load_state_dict(self.online.state_dict())
        self.target_syncs += 1

    def _maybe_sync(self, unit: str) -> None:
        t = self.cfg.learner
        if t.target_update_unit != unit:
            return
        count = self.updates if unit == "updates" else self.episodes
        if count - self._last_sync >= t.target_update_every:
            self.sync_target()
            self._last_sync = count

    def on_episode_end(self) -> None:
        """Tell the learner an actor episode ended (target copies every N episodes)."""
        self.episodes += 1
        self._maybe_sync("episodes")

    def q_values(self, batch: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """``(Q, Q')`` over the batch's sequences, both ``(N, L, A)``; the frames are scaled
        to [0, 1] once for both networks."""
        state = batch.initial_state
        obs = batch.obs.to(torch.float32).div_(255.0) if batch.obs.dtype == torch.uint8 \
            else batch.obs  # fmt: skip
        q, _ = self.online(obs, state, burn_in=batch.burn_in)
        with torch.no_grad():
            q_next, _ = self.target(obs, state)
        return q, q_next

    def update(self, batch: SequenceBatch) -> UpdateResult:
        """One gradient step on ``batch``."""
        t = self.cfg.learner
        batch = batch.to(self.device)
        self.online.train()
        q, q_target = self.q_values(batch)
        targets = sequence_targets(q, q_target, batch, t.gamma, t.double_dqn, t.n_step,
                                   t.value_rescaling, t.advantage)  # fmt: skip
        loss, delta = sequence_loss(q, targets, batch, t.loss)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        max_norm = t.grad_clip if t.grad_clip > 0 else float("inf")
        grad_norm = float(torch.nn.utils.clip_grad_norm_(self.online.parameters(), max_norm))
        self.optimizer.step()
        if self.average is not None:
            self._update_average()
        self.updates += 1
        self._maybe_sync("updates")
        mask = batch.loss_mask
        n = mask.sum().clamp(min=1.0)
        q_taken = q.detach().gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
        return UpdateResult(
            loss=float(loss.detach()),
            mean_q=float((q_taken * mask).sum() / n),
            td_error=float(delta.abs().sum() / n),
            grad_norm=grad_norm,
            lr=float(self.optimizer.param_groups[0]["lr"]),
            abs_td=delta.abs().cpu().numpy(),
        )

    def start_from(self, model_state: dict, optimizer_state: dict | None = None) -> None:
        """Begin from a trained network: Q gets ``model_state`` and Q' a copy of it. With
        ``optimizer_state``, the optimiser takes its per-weight moments but keeps its own
        hyperparameters (step size included)."""
        self.online.load_state_dict(model_state)
        self.sync_target()
        if self.average is not None:
            self.average.load_state_dict(model_state)
        if optimizer_state is not None:
            groups = self.optimizer.state_dict()["param_groups"]
            self.optimizer.load_state_dict(
                {"state": optimizer_state["state"], "param_groups": groups}
            )

    def counters(self) -> dict[str, int]:
        """The learner's counters (part of :meth:`state_dict`)."""
        return {
            "updates": self.updates,
            "episodes": self.episodes,
            "target_syncs": self.target_syncs,
            "last_sync": self._last_sync,
        }

    def state_dict(self) -> dict:
        """Online, target, (averaged) and optimiser state plus counters (a nested dict)."""
        state = {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "counters": self.counters(),
        }
        if self.average is not None:
            state["average"] = self.average.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict` (a checkpoint's ``learner_state``)."""
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        if self.average is not None:
            self.average.load_state_dict(state.get("average") or state["online"])
        if state.get("optimizer") is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        counters = state.get("counters", {})
        self.updates = int(counters.get("updates", 0))
        self.episodes = int(counters.get("episodes", 0))
        self.target_syncs = int(counters.get("target_syncs", 0))
        self._last_sync = int(counters.get("last_sync", 0))
