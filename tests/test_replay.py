"""Sequence replay: episode boundaries, wrap-around, masks, priorities, save/restore."""

from __future__ import annotations

import numpy as np
import pytest

from kartrl.config import ReplayConfig, build_config
from kartrl.progress import RecordingProgress
from kartrl.replay import FrameStore, SequenceReplay, SequenceSampler, SumTree
from kartrl.replay.buffer import replay_bytes
from kartrl.replay.priorities import PRIORITIES, PriorityRule, TDPriority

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


# Draws of the sampler before the priority modes became classes: fill(replay, 150) into a
# 64-frame replay (L = 6, B = 2, eps 0.1), a batch of 8 at beta 0.5 from default_rng(0), its
# exponential(size=(8, 6)) TD errors fed back, then the batch below from the same generator.
SAMPLES = {
    "uniform": ([1, 5, 18, 22, 26, 42, 49, 62], [1.0] * 8),
    "reward": ([0, 5, 18, 20, 24, 35, 41, 61], [1.0] * 8),
    "td": (
        [1, 4, 17, 21, 26, 42, 49, 62],
        [0.9462766647338867] * 3 + [0.8030720353126526] + [0.9462766647338867] * 3 + [1.0],
    ),
}


@pytest.mark.parametrize("mode", sorted(SAMPLES))
def test_each_priority_mode_samples_what_it_always_sampled(mode):
    cfg = ReplayConfig(capacity=64, seq_len=6, burn_in=2, priority=mode, priority_eps=0.1)
    replay = SequenceReplay(cfg, OBS)
    fill(replay, 150)
    rng = np.random.default_rng(0)
    first = replay.sample(8, rng, beta=0.5)
    replay.update_priorities(first, rng.exponential(size=(8, 6)))
    batch = replay.sample(8, rng, beta=0.5)
    starts, weights = SAMPLES[mode]
    assert batch.starts.tolist() == starts
    assert np.allclose(batch.weights.numpy(), weights, rtol=1e-6, atol=0)


# Every 8th update loss of the tiny preset per priority mode (62 updates), from before the modes
# became classes. On the development machine they were equal bit for bit (all 62 compared with
# ==). On another CPU (an AMD EPYC) td's last three differ by up to 8.1e-5 of their value: its
# priorities are the TD errors, so rounding compounds there. A change in what is sampled moves
# the losses by far more (at the third value the three modes differ by a quarter or more), so
# 1e-3 still catches it.
TINY_LOSSES = {  # run.torch_threads=1 (the default), so no thread count changes the sums
    "uniform": [0.09504126757383347, 0.09375642985105515, 0.0008613946847617626,
                0.00035001171636395156, 0.0005100113921798766, 0.0006575047154910862,
                0.0007014835136942565, 0.0003856495313812047],
    "reward": [0.09494519978761673, 0.09350686520338058, 0.001145218382589519,
                0.0007020949269644916, 0.09126407653093338, 0.07998856902122498,
                0.18583554029464722, 0.0004152274050284177],
    "td": [0.09504126757383347, 0.0818476676940918, 0.0006518932059407234,
                0.0006650272407568991, 0.00027471204521134496, 0.00041006618994288146,
                0.0002886381989810616, 0.0003329752944409847],
}  # fmt: skip


@pytest.mark.parametrize("mode", sorted(TINY_LOSSES))
def test_tiny_training_losses_per_priority_mode_are_unchanged(mode):
    from kartrl.envs.factory import make_env_factory
    from kartrl.train import train

    cfg = build_config("tiny", [f"replay.priority={mode}"])
    progress = RecordingProgress()
    train(cfg, make_env_factory(cfg), progress=progress)
    losses = [row["loss"] for row in progress.updates]
    assert len(losses) == 62
    assert losses[::8] == pytest.approx(TINY_LOSSES[mode], rel=1e-3, abs=0)


def test_the_state_holds_the_stores_arrays_so_a_snapshot_copies_no_frames():
    replay = SequenceReplay(ReplayConfig(capacity=64, seq_len=8, burn_in=4), OBS)
    fill(replay, 80)
    state = replay.state_dict()
    assert np.shares_memory(state["store/obs"], replay.store.obs)
    for name in ("obs", "hidden", "action", "reward", "episode_id", "step_id"):
        assert state[f"store/{name}"] is getattr(replay.store, name), name


@pytest.mark.parametrize("initial_state", ["zero", "stored"])
def test_replay_bytes_are_what_a_replay_allocates(initial_state):
    cfg = ReplayConfig(capacity=300, seq_len=8, burn_in=4, initial_state=initial_state)
    replay = SequenceReplay(cfg, (6, 10), hidden_size=16, streams=3)
    store, sampler = replay.store, replay.sampler
    held = sum(a.nbytes for a in vars(store).values() if isinstance(a, np.ndarray)
               and a.shape[:1] == (store.capacity,))  # fmt: skip
    held += sampler.valid.nbytes + sampler.tree._tree.nbytes
    assert replay_bytes(cfg, (6, 10), hidden_size=16) == held


def test_snapshot_keys_are_the_same_for_every_mode_and_old_ones_load():
    for mode in ("uniform", "reward", "td"):
        replay = SequenceReplay(ReplayConfig(capacity=32, priority=mode), OBS)
        fill(replay, 40)
        state = replay.state_dict()
        assert {k for k in state if k.startswith("sampler/")} == {
            "sampler/leaves", "sampler/valid", "sampler/max_priority",
        }  # fmt: skip
        if mode != "td":
            assert state["sampler/max_priority"] == 1.0
    # td's own state goes to the same key, in and out
    state["sampler/max_priority"] = 2.5
    copy = SequenceReplay(ReplayConfig(capacity=32, priority="td"), OBS)
    copy.load_state_dict(state)
    assert isinstance(copy.sampler.rule, TDPriority) and copy.sampler.rule.max_priority == 2.5
    assert copy.state_dict()["sampler/max_priority"] == 2.5
    assert np.array_equal(copy.sampler.probabilities(), replay.sampler.probabilities())


class FirstActionZero(PriorityRule):
    """Throw-away rule: priority 1 for starts whose first action is 0, none for the others."""

    def refresh(self, store, slots, mask, new, current):
        return (store.action[slots[:, 0]] == 0).astype(np.float64)


def test_a_registered_priority_rule_is_used_by_the_replay(monkeypatch):
    monkeypatch.setitem(PRIORITIES, "first-action-0", FirstActionZero)
    cfg = ReplayConfig(capacity=128, seq_len=6, burn_in=2, priority="first-action-0")
    replay = SequenceReplay(cfg, OBS)  # the config does not check names itself
    assert isinstance(replay.sampler.rule, FirstActionZero)
    fill(replay, 400)
    valid = np.flatnonzero(replay.sampler.valid)
    zero = valid[replay.store.action[valid] == 0]
    assert 0 < len(zero) < len(valid)
    expected = np.zeros(cfg.capacity)
    expected[zero] = 1 / len(zero)
    assert np.allclose(replay.sampler.probabilities(), expected)
    batch = replay.sample(256, np.random.default_rng(0))
    assert (batch.actions[:, 0] == 0).all() and set(batch.starts.tolist()) <= set(zero)
    assert (batch.weights == 1).all()  # the default: no importance weights
    before = replay.sampler.probabilities()
    replay.update_priorities(batch, np.ones((256, cfg.seq_len)))  # the default: no feedback
    assert np.array_equal(replay.sampler.probabilities(), before)


def test_unknown_priority_mode_is_rejected():
    with pytest.raises(ValueError, match="unknown priority mode 'fancy'"):
        SequenceReplay(ReplayConfig(priority="fancy"), OBS)


def test_a_chunk_added_at_once_leaves_the_replay_as_frame_by_frame_adds():
    """The learner takes actor chunks with one sampler refresh; the store and every priority
    end up as with one add per frame (here with two streams and td priorities)."""
    from kartrl.train.chunks import ChunkRecorder

    cfg = ReplayConfig(capacity=120, seq_len=6, burn_in=2, priority="td")
    one, many = (SequenceReplay(cfg, (8, 8), streams=2) for _ in range(2))
    recorder = ChunkRecorder((8, 8))
    for sink in (one, recorder):
        local = np.random.default_rng(4)
        for t in range(70):
            for s in range(2):
                end = t % 23 == 22
                frame = local.integers(0, 256, (8, 8), dtype=np.uint8)
                sink.add(frame, int(local.integers(3)), float(local.normal()), end, False,
                         t % 23 == 0, stream=s)  # fmt: skip
                if end:
                    sink.add_last(frame, stream=s)
    many.add_chunk(recorder.take())
    for name in ("obs", "action", "reward", "step_id", "episode_id"):
        assert np.array_equal(getattr(one.store, name), getattr(many.store, name)), name
    assert np.array_equal(one.sampler.tree.leaves, many.sampler.tree.leaves)
    assert np.array_equal(one.sample(8, np.random.default_rng(1)).obs,
                          many.sample(8, np.random.default_rng(1)).obs)  # fmt: skip
