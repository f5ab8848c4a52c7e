"""What the actor stores: terminal flags for finishes and stalls, clipped rewards."""

import gymnasium as gym
import numpy as np
import pytest

from kartrl.config import build_config
from kartrl.model import build_model
from kartrl.train.actor import Actor


class Finishes(gym.Env):
    """Three steps paying 1, 2 and then ``last``; the episode ends with ``end`` and ``info``."""

    def __init__(self, last=100.0, end="terminated", info=None):
        self.observation_space = gym.spaces.Box(0, 255, (36, 36), np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self.last, self.end, self.info, self.t = last, end, info or {}, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros((36, 36), np.uint8), {}

    def step(self, action):
        self.t += 1
        done = self.t == 3
        reward = float(self.t) if not done else self.last
        info = dict(self.info) if done else {}
        terminated = done and self.end == "terminated"
        truncated = done and self.end == "truncated"
        return np.full((36, 36), self.t, np.uint8), reward, terminated, truncated, info


class Recorder:
    """Stands in for the replay: keeps what the actor hands it."""

    stores_state = False

    def __init__(self):
        self.steps, self.last = [], 0

    def add(self, obs, action, reward, terminated, truncated, episode_start, hidden=None, stream=0):
        self.steps.append((reward, terminated, truncated, episode_start))

    def add_last(self, obs, hidden=None, stream=0):
        self.last += 1


def run_episode(env, **kwargs):
    cfg = build_config("tiny")
    replay = Recorder()
    model = build_model(cfg.obs_shape, 3, cfg.model)
    actor = Actor(env, model, replay, np.random.default_rng(0), cfg.obs_shape, **kwargs)
    result = actor.step(0.0)
    while not result.done:
        result = actor.step(0.0)
    return replay, result.episodes[0]


def test_a_finish_is_terminal_by_default_and_a_cut_off_when_asked():
    replay, _ = run_episode(Finishes(info={"finished": True}))
    assert replay.steps[-1][1:3] == (True, False) and replay.last == 1
    replay, _ = run_episode(Finishes(info={"finished": True}), finish_is_terminal=False)
    assert replay.steps[-1][1:3] == (False, True) and replay.last == 1
    # a termination that is not a finish (CarRacing leaving the playfield) stays terminal
    replay, _ = run_episode(Finishes(info={"finished": False}), finish_is_terminal=False)
    assert replay.steps[-1][1:3] == (True, False)


@pytest.mark.parametrize("stalled, expect", [(True, (True, False)), (False, (False, True))])
def test_a_stall_is_terminal_and_a_time_limit_is_not(stalled, expect):
    env = Finishes(end="truncated", info={"stalled": stalled})
    replay, _ = run_episode(env, stall_is_terminal=True)
    assert replay.steps[-1][1:3] == expect


def test_rewards_are_clipped_in_the_replay_but_not_in_the_episode_row():
    replay, row = run_episode(Finishes(last=-7.0), reward_clip=1.5)
    assert [s[0] for s in replay.steps] == [1.0, 1.5, -1.5]
    assert row["reward"] == pytest.approx(1.0 + 2.0 - 7.0)
    replay, _ = run_episode(Finishes(last=-7.0))
    assert [s[0] for s in replay.steps] == [1.0, 2.0, -7.0]


def test_n_vectorized_envs_store_exactly_what_n_single_actors_store():
    """One actor with N envs and one batched forward writes, stream by stream, the frames,
    actions, rewards and flags that N one-env actors write on the same seeds."""
    from kartrl.envs.factory import make_env_factory
    from kartrl.replay import SequenceReplay
    from kartrl.train.actor import make_vector_env

    cfg = build_config("tiny", ["replay.capacity=1200", "replay.initial_state=stored"])
    factory = make_env_factory(cfg)
    model = build_model(cfg.obs_shape, 5, cfg.model)
    n, steps, seeds = 3, 130, [5, 6, 7]
    schedule = np.linspace(1.0, 0.2, steps)

    vector = SequenceReplay(cfg.replay, cfg.obs_shape, model.hidden, streams=n)
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    actor = Actor(make_vector_env(factory, n), model, vector, rngs, cfg.obs_shape)
    actor.reset(seeds=seeds)
    rows = [row for eps in schedule for row in actor.step(eps).episodes]

    singles, single_rows = [], []
    for i in range(n):
        replay = SequenceReplay(cfg.replay, cfg.obs_shape, model.hidden)
        one = Actor(factory(), model, replay, np.random.default_rng(100 + i), cfg.obs_shape)
        one.reset(seeds=[seeds[i]])
        single_rows.append([row for eps in schedule for row in one.step(eps).episodes])
        singles.append(replay.store)

    store, ring = vector.store, vector.store.ring
    for i, single in enumerate(singles):
        assert store.writes[i] == single.writes[0] > steps  # every step and the final frames
        for name in ("obs", "action", "reward", "terminated", "truncated", "episode_start",
                     "episode_id", "step_id", "hidden"):  # fmt: skip
            mine = getattr(store, name)[i * ring : i * ring + single.writes[0]]
            theirs = getattr(single, name)[: single.writes[0]]
            if name == "hidden":  # one LSTM step on a batch of 3 against a batch of 1: the CPU
                # kernels' sums can differ in the last bit from one run to the next, and the
                # recurrence carries it on (seen: up to 4.8e-7 in 40 runs here, over 1e-6 once
                # in CI, the actions the same); a stream mixed up would differ by far more
                assert np.allclose(mine, theirs, rtol=0, atol=1e-4), (i, name)
            else:
                assert np.array_equal(mine, theirs), (i, name)
    for i in range(n):  # the episode rows too, env by env
        mine = [(r["reward"], r["length"], r["landmarks"]) for r in rows if r["env"] == i]
        theirs = [(r["reward"], r["length"], r["landmarks"]) for r in single_rows[i]]
        assert mine == theirs and len(mine) >= 2
