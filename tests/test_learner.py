"""Learner: targets, masked loss, burn-in, optimisation, target copies, state."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from kartrl.config import build_config
from kartrl.replay import SequenceBatch
from kartrl.train.learner import Learner, sequence_loss, sequence_targets
from kartrl.train.schedules import Exploration, LinearSchedule, epsilon_schedule

N, L, B, A = 4, 6, 2, 3


def make_batch(seed: int = 0) -> SequenceBatch:
    g = torch.Generator().manual_seed(seed)
    mask = torch.zeros(N, L)
    mask[:, B : L - 1] = 1
    mask[1, 4:] = 0  # sequence 1 ends early: terminated at step 3
    terminated = torch.zeros(N, L)
    terminated[1, 3] = 1
    return SequenceBatch(
        obs=torch.randint(0, 256, (N, L, 36, 36), dtype=torch.uint8, generator=g),
        actions=torch.randint(0, A, (N, L), generator=g),
        rewards=torch.randn(N, L, generator=g),
        terminated=terminated,
        loss_mask=mask,
        weights=torch.ones(N),
        starts=torch.arange(N),
        start_ids=torch.arange(N),
        initial_state=None,
        burn_in=B,
    )


def test_targets_bootstrap_from_the_next_step_unless_terminated():
    batch = make_batch()
    q_target = torch.randn(N, L, A)
    y = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=0.9)
    expected = batch.rewards[0, 2] + 0.9 * q_target[0, 3].max()
    assert torch.isclose(y[0, 2], expected)
    assert torch.isclose(y[1, 3], batch.rewards[1, 3])  # terminated: no bootstrap
    assert (y[:, -1] == 0).all()


def test_double_dqn_picks_the_action_with_the_online_net():
    batch = make_batch()
    q_online, q_target = torch.randn(N, L, A), torch.randn(N, L, A)
    y = sequence_targets(q_online, q_target, batch, gamma=0.5, double_dqn=True)
    a = q_online[2, 4].argmax()
    assert torch.isclose(y[2, 3], batch.rewards[2, 3] + 0.5 * q_target[2, 4, a])


def test_burn_in_and_target_steps_carry_no_loss():
    batch = make_batch()
    q = torch.randn(N, L, A, requires_grad=True)
    y = sequence_targets(q, torch.randn(N, L, A), batch, gamma=0.9)
    for kind in ("squared", "huber"):
        q.grad = None
        loss, _ = sequence_loss(q, y, batch, kind)
        loss.backward()
        assert (q.grad[:, :B] == 0).all()  # burn-in steps
        assert (q.grad[:, L - 1] == 0).all()  # the last step only gives a target
        assert (q.grad[1, 4:] == 0).all()  # after the episode ended
        assert (q.grad[:, B : L - 1].abs().sum(-1)[batch.loss_mask[:, B : L - 1] > 0] > 0).all()


def test_loss_is_the_mean_squared_td_error_over_loss_steps():
    batch = make_batch()
    q = torch.randn(N, L, A)
    y = torch.randn(N, L)
    loss, delta = sequence_loss(q, y, batch)
    taken = q.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    m = batch.loss_mask > 0
    assert torch.isclose(loss, ((y - taken)[m] ** 2).mean())
    assert (delta[~m] == 0).all()


def test_learner_drives_its_loss_down_on_a_fixed_batch():
    torch.manual_seed(0)
    cfg = build_config(
        "tiny",
        ["target_update_every=1000000", "lr=1e-3", "optimizer=adam", "channels=8,16,16,16"],
    )
    learner = Learner(cfg, A)
    batch = make_batch()
    first = learner.update(batch).loss
    for _ in range(200):
        last = learner.update(batch).loss
    assert last < 0.1 * first


def test_target_copies_every_n_updates_or_episodes():
    cfg = build_config("tiny", ["target_update_unit=updates", "target_update_every=3"])
    learner = Learner(cfg, A)
    batch = make_batch()
    for _ in range(7):
        learner.update(batch)
    assert learner.target_syncs == 2
    cfg = build_config("tiny", ["target_update_unit=episodes", "target_update_every=2"])
    learner = Learner(cfg, A)
    learner.update(batch)
    assert learner.target_syncs == 0
    learner.on_episode_end()
    learner.on_episode_end()
    assert learner.target_syncs == 1
    sd_online, sd_target = learner.online.state_dict(), learner.target.state_dict()
    assert all(torch.equal(sd_online[k], sd_target[k]) for k in sd_online)


def test_state_dict_round_trip():
    cfg = build_config("tiny", ["learner.optimizer=adam"])
    a = Learner(cfg, A)
    batch = make_batch()
    for _ in range(3):
        a.update(batch)
    b = Learner(cfg, A)
    b.load_state_dict(a.state_dict())
    assert b.updates == 3
    ra, rb = a.update(batch), b.update(batch)
    assert abs(ra.loss - rb.loss) < 1e-6


def test_linear_epsilon_schedule():
    eps = LinearSchedule(1.0, 0.1, 100)
    assert eps(0) == 1.0 and abs(eps(50) - 0.55) < 1e-9 and eps(100) == 0.1 and eps(10**6) == 0.1


def test_epsilon_falls_again_late_in_the_run_from_where_it_stands():
    late = ["explore.eps_late_start=300", "explore.eps_late_steps=200", "explore.eps_late_end=0.02"]
    cfg = build_config("tiny", ["explore.eps_decay_steps=100", *late])
    eps = Exploration(cfg.explore, n=2)
    assert eps(100) == eps(299) == cfg.explore.eps_end == 0.1
    assert abs(eps(400) - 0.06) < 1e-9 and eps(500) == eps(10**6) == 0.02
    # a second decay that starts before the first ends takes over from the first's value
    early = epsilon_schedule(replace(cfg.explore, eps_late_start=50))
    assert abs(early(50) - 0.55) < 1e-9 and early(49) > early(50) > early(100) > early(250)
    assert early(250) == 0.02
    # off by default: the first decay's end is kept
    assert epsilon_schedule(build_config("tiny").explore)(10**7) == 0.1
    with pytest.raises(ValueError, match="eps_late_end"):
        build_config("tiny", ["explore.eps_late_end=1.5"])


def test_n_step_targets_sum_rewards_up_to_the_sequence_end_or_termination():
    batch = make_batch()
    q_target = torch.randn(N, L, A)
    g = 0.9
    y = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=g, n_step=3)
    r, v = batch.rewards, q_target.max(dim=-1).values
    # sequence 0 runs to the end: three rewards then the bootstrap
    t = B
    expected = r[0, t] + g * r[0, t + 1] + g**2 * r[0, t + 2] + g**3 * v[0, t + 3]
    assert torch.isclose(y[0, t], expected)
    # near the end fewer steps fit: the last loss step is one-step
    assert torch.isclose(y[0, L - 2], r[0, L - 2] + g * v[0, L - 1])
    # sequence 1 terminates at step 3: no reward or bootstrap past it
    assert torch.isclose(y[1, 2], r[1, 2] + g * r[1, 3])
    one = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=g, n_step=1)
    assert torch.equal(one, sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=g))


def test_advantage_learning_lowers_the_targets_of_worse_actions_by_alpha_times_their_gap():
    batch = make_batch()
    q_target = torch.randn(N, L, A)
    plain = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=0.9, n_step=3)
    al = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=0.9, n_step=3,
                          advantage=0.6)  # fmt: skip
    here = q_target[:, :-1]
    taken = here.gather(-1, batch.actions[:, :-1, None])[..., 0]
    gap = here.max(dim=-1).values - taken
    assert torch.allclose(plain[:, :-1] - al[:, :-1], 0.6 * gap)
    assert (gap >= 0).all() and (gap > 0).any() and (gap == 0).any()  # greedy steps unchanged
    assert (al[:, -1] == 0).all()
    # in the networks' own values where they hold h(Q): the same gap, after h
    scaled = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=0.9, rescale=1e-3)
    both = sequence_targets(torch.zeros(N, L, A), q_target, batch, gamma=0.9, rescale=1e-3,
                            advantage=0.6)  # fmt: skip
    assert torch.allclose(scaled[:, :-1] - both[:, :-1], 0.6 * gap)


def test_a_learner_with_advantage_learning_updates_and_refuses_alpha_1():
    cfg = build_config("tiny", ["learner.advantage=0.9"])
    learner = Learner(cfg, A)
    result = learner.update(make_batch())
    assert np.isfinite(result.loss) and result.grad_norm > 0
    with pytest.raises(ValueError, match=r"learner\.advantage"):
        build_config("tiny", ["learner.advantage=1"])


def test_value_rescaling_is_inverted_exactly_and_shrinks_large_returns():
    from kartrl.train.learner import value_rescale, value_unscale

    x = torch.tensor([-500.0, -3.0, -0.1, 0.0, 0.2, 7.0, 1200.0], dtype=torch.float64)
    assert torch.allclose(value_unscale(value_rescale(x, 1e-3), 1e-3), x, rtol=1e-9, atol=1e-9)
    assert value_rescale(torch.tensor(1200.0), 1e-3) < 40


def test_a_moving_average_acts_and_is_what_the_checkpoint_races(tmp_path):
    """With learner.average the policy is an EMA of the online network: it moves toward it by
    (1 - decay) per update, and the checkpoint's model is the average, its online kept too."""
    from kartrl.replay import SequenceReplay
    from kartrl.runs import RunStore, load_checkpoint

    cfg = build_config("tiny", ["learner.average=0.9"])
    learner = Learner(cfg, 5)
    before = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    replay = SequenceReplay(cfg.replay, cfg.obs_shape)
    rng = np.random.default_rng(0)
    for t in range(40):
        replay.add(rng.integers(0, 256, cfg.obs_shape, dtype=np.uint8), t % 5, 1.0, False,
                   t == 39, t == 0)  # fmt: skip
    replay.add_last(np.zeros(cfg.obs_shape, np.uint8))
    learner.update(replay.sample(4, rng))
    online, average = learner.online.state_dict(), learner.policy.state_dict()
    key = "lstm.weight_ih_l0"
    assert learner.policy is not learner.online
    assert torch.allclose(average[key], 0.9 * before[key] + 0.1 * online[key], atol=1e-6)
    run = RunStore.create(tmp_path / "r", cfg)
    path = run.save_checkpoint(1, config=cfg, n_actions=5, learner=learner.state_dict(),
                               epsilon=0.1)  # fmt: skip
    ckpt = load_checkpoint(path)
    assert torch.equal(ckpt.model.state_dict()[key], average[key])
    assert torch.equal(ckpt.learner_state["online"][key], online[key])
