"""Sequence replay: episode boundaries, wrap-around, masks, priorities, save/restore."""

from __future__ import annotations

import numpy as np
import pytest

from kartrl.config import ReplayConfig
from kartrl.replay import FrameStore, SequenceReplay, SequenceSampler, SumTree

OBS = (4, 4)


def encode(episode: int, t: int, write: int) -> np.ndarray:
    """A frame that says which episode, which step of it and which global write it is."""
    frame = np.zeros(OBS, dtype=np.uint8)
    frame[0, 0] = episode % 251 + 1
    frame[0, 1] = t % 251
    frame[1, 0], frame[1, 1] = divmod(write, 256)
    return frame


def fill(replay: SequenceReplay, steps: int, seed: int = 0, reward=None) -> list[tuple]:
    """Write episodes of random lengths (some shorter than a sequence) into ``replay``."""
    rng = np.random.default_rng(seed)
    writes, episode, log = 0, 0, []
    while writes < steps:
        length = int(rng.integers(1, 15))
        end_kind = "terminated" if rng.random() < 0.5 else "truncated"
        for t in range(length):
            last = t == length - 1
            r = float(rng.normal()) if reward is None else reward(episode, t)
            replay.add(
                encode(episode, t, writes), int(rng.integers(5)), r,
                terminated=last and end_kind == "terminated",
                truncated=last and end_kind == "truncated",
                episode_start=t == 0,
            )  # fmt: skip
            log.append((episode, t, r))
            writes += 1
        replay.add_last(encode(episode, length, writes))
        writes += 1
        episode += 1
    return log


def test_sum_tree_sets_totals_and_finds_leaves():
    tree = SumTree(5)
    tree.set(np.arange(5), np.array([1.0, 0.0, 2.0, 3.0, 4.0]))
    assert tree.total == 10.0
    assert list(tree.find(np.array([0.0, 0.99, 1.0, 2.99, 3.0, 6.0, 9.99]))) == [
        0,
        0,
        2,
        2,
        3,
        4,
        4,
    ]
    tree.set([4, 4], [1.0, 0.5])  # last write wins
    assert tree.total == 6.5


def test_sequences_never_cross_episodes_or_read_overwritten_frames():
    cfg = ReplayConfig(capacity=64, seq_len=8, burn_in=4, priority="uniform")
    replay = SequenceReplay(cfg, OBS)
    fill(replay, 1000)  # wraps the 64-frame ring many times
    writes = replay.store.writes
    rng = np.random.default_rng(1)
    for _ in range(50):
        batch = replay.sample(32, rng)
        obs = batch.obs.numpy()
        mask = batch.loss_mask.numpy()
        assert mask[:, : cfg.burn_in].sum() == 0 and mask[:, -1].sum() == 0
        for seq, m in zip(obs, mask, strict=True):
            present = seq[:, 0, 0] > 0
            # frames are a prefix of one episode, consecutive, then zero padding
            n = int(present.sum())
            assert present[:n].all() and not present[n:].any()
            assert len(set(seq[:n, 0, 0])) == 1
            assert np.array_equal(np.diff(seq[:n, 0, 1].astype(int)), np.ones(n - 1))
            ids = seq[:n, 1, 0].astype(int) * 256 + seq[:n, 1, 1]
            assert (ids >= writes - cfg.capacity).all()  # never an overwritten frame
            assert np.array_equal(np.diff(ids), np.ones(n - 1))
            # every loss step has its next frame in the same episode (fill() stores final frames)
            assert all(present[k] and present[k + 1] for k in np.flatnonzero(m))


def test_loss_mask_and_targets_at_episode_end():
    store = FrameStore(32, OBS)
    sampler = SequenceSampler(store, seq_len=6, burn_in=2)
    for t in range(4):
        store.add(encode(0, t, t), 1, 1.0, terminated=t == 3, truncated=False, episode_start=t == 0)
        sampler.on_add(t)
    sampler.on_add(store.add_last(encode(0, 4, 4)))
    slots, present = store.windows(np.array([0, 1, 2]), 6)
    mask = sampler.loss_mask(slots, present)
    # start 0: loss on steps 2, 3 (3 terminated; its final frame is step 4); 4 has no action
    assert mask[0].tolist() == [False, False, True, True, False, False]
    assert mask[1].tolist() == [False, False, True, False, False, False]
    assert not mask[2].any()  # step 2 of this window is the final frame: no action
    assert sampler.valid[:3].tolist() == [True, True, False]


def test_add_requires_episode_start_after_an_end():
    store = FrameStore(8, OBS)
    with pytest.raises(ValueError, match="episode_start"):
        store.add(encode(0, 0, 0), 0, 0.0, False, False, episode_start=False)


def chi_square_ok(counts: np.ndarray, probs: np.ndarray) -> bool:
    """Pearson chi-square below df + 5 sqrt(2 df) (about 5 sigma over the expectation)."""
    keep = probs > 0
    assert counts[~keep].sum() == 0, "sampled a start with zero priority"
    expected = probs[keep] * counts.sum()
    stat = float((((counts[keep] - expected) ** 2) / expected).sum())
    df = int(keep.sum()) - 1
    return stat < df + 5 * np.sqrt(2 * df)


def test_reward_priority_frequencies_match():
    cfg = ReplayConfig(capacity=200, seq_len=8, burn_in=4, priority="reward", priority_eps=0.5)
    replay = SequenceReplay(cfg, OBS)
    fill(replay, 400, reward=lambda e, t: 3.0 if (e % 3 == 0 and t % 4 == 0) else 0.0)
    # the expected distribution, recomputed independently of the sampler's code
    store, probs = replay.store, np.zeros(cfg.capacity)
    for s in range(cfg.capacity):
        total, usable = 0.0, False
        for k in range(cfg.burn_in, cfg.seq_len - 1):
            j, nxt = (s + k) % cfg.capacity, (s + k + 1) % cfg.capacity
            same = store.step_id[j] == store.step_id[s] + k and (
                store.episode_id[j] == store.episode_id[s]
            )
            same_next = store.step_id[nxt] == store.step_id[s] + k + 1 and (
                store.episode_id[nxt] == store.episode_id[s]
            )
            if same and store.action[j] >= 0 and (store.terminated[j] or same_next):
                total += store.reward[j]
                usable = True
        probs[s] = 0.5 + abs(total) if usable else 0.0
    probs /= probs.sum()
    assert np.allclose(replay.sampler.probabilities(), probs)
    rng = np.random.default_rng(0)
    counts = np.zeros(cfg.capacity)
    for _ in range(100):
        np.add.at(counts, replay.sample(1000, rng).starts.numpy(), 1)
    assert chi_square_ok(counts, probs)
    assert np.abs(counts / counts.sum() - probs).max() < 0.005


def test_td_priority_frequencies_and_importance_weights():
    cfg = ReplayConfig(capacity=128, seq_len=6, burn_in=2, priority="td", alpha=0.6,
                       priority_eps=0.01, td_eta=0.9)  # fmt: skip
    replay = SequenceReplay(cfg, OBS)
    fill(replay, 300)
    rng = np.random.default_rng(3)
    # new sequences enter with the same (max) priority: uniform over valid starts
    valid = replay.sampler.valid
    assert np.allclose(replay.sampler.probabilities()[valid], 1 / valid.sum())
    # feed back TD errors for every valid start
    starts = np.flatnonzero(valid)
    slots, present = replay.store.windows(starts, cfg.seq_len)
    mask = replay.sampler.loss_mask(slots, present).astype(np.float32)
    td = rng.exponential(1.0, size=mask.shape)
    replay.sampler.update_priorities(starts, replay.store.step_id[starts], td, mask)
    m = mask > 0
    p = 0.01 + 0.9 * np.where(m, td, 0).max(1) + 0.1 * np.where(m, td, 0).sum(1) / m.sum(1)
    expected = np.zeros(cfg.capacity)
    expected[starts] = p**0.6
    expected /= expected.sum()
    assert np.allclose(replay.sampler.probabilities(), expected)
    counts = np.zeros(cfg.capacity)
    for _ in range(100):
        batch = replay.sample(1000, rng, beta=0.5)
        np.add.at(counts, batch.starts.numpy(), 1)
    assert chi_square_ok(counts, expected)
    w = (len(starts) * expected[batch.starts.numpy()]) ** -0.5
    assert np.allclose(batch.weights.numpy(), w / w.max(), rtol=1e-5)


def test_stored_state_comes_back_at_the_start():
    cfg = ReplayConfig(capacity=64, seq_len=4, burn_in=1, priority="uniform",
                       initial_state="stored")  # fmt: skip
    replay = SequenceReplay(cfg, OBS, hidden_size=3)
    for t in range(20):
        hidden = np.full((2, 3), t, dtype=np.float32)
        hidden[1] *= -1
        replay.add(encode(0, t, t), 0, 0.0, False, t == 19, t == 0, hidden=hidden)
    batch = replay.sample(16, np.random.default_rng(0))
    h, c = batch.initial_state
    assert h.shape == (1, 16, 3)
    t0 = batch.obs[:, 0, 0, 1].float()
    assert np.allclose(h[0, :, 0], t0) and np.allclose(c[0, :, 0], -t0)


def test_state_dict_round_trip_gives_identical_samples():
    cfg = ReplayConfig(capacity=100, seq_len=8, burn_in=4, priority="td")
    replay = SequenceReplay(cfg, OBS)
    fill(replay, 250)
    state = replay.state_dict()
    assert all(isinstance(v, (np.ndarray, int, float, bool)) for v in state.values())
    copy = SequenceReplay(cfg, OBS)
    copy.load_state_dict({k: (np.array(v) if isinstance(v, np.ndarray) else v)
                          for k, v in state.items()})  # fmt: skip
    a = replay.sample(20, np.random.default_rng(5))
    b = copy.sample(20, np.random.default_rng(5))
    assert np.array_equal(a.starts, b.starts) and np.array_equal(a.obs, b.obs)
    # and it keeps working identically afterwards
    fill(replay, 30, seed=9)
    fill(copy, 30, seed=9)
    assert np.array_equal(replay.sampler.probabilities(), copy.sampler.probabilities())
