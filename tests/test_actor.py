"""What the actor stores: terminal flags for finishes and stalls, clipped rewards; how it
explores: held random actions (εz-greedy), their lengths, their end and their resume."""

import gymnasium as gym
import numpy as np
import pytest

from kartrl.config import build_config
from kartrl.model import build_model
from kartrl.train.actor import Actor
from kartrl.train.policy import HeldExploration, hold_lengths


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


def test_hold_lengths_follow_the_cut_zeta_distribution():
    p = hold_lengths(2.0, 4)
    assert p == pytest.approx(np.array([1, 1 / 4, 1 / 9, 1 / 16]) / (1 + 1 / 4 + 1 / 9 + 1 / 16))
    assert hold_lengths(0.0, 5) == pytest.approx(np.full(5, 0.2))
    # drawn: the decisions between two fresh draws, at epsilon 1 (every fresh choice random)
    hold, rng, q = (
        HeldExploration(1, exponent=2.0, longest=10),
        np.random.default_rng(3),
        np.zeros(5),
    )
    lengths, actions, run = [], [], 0
    for _ in range(40_000):
        fresh = hold.left[0] == 0
        actions.append(hold.choose(0, q, 1.0, rng))
        if fresh and run:
            lengths.append(run)
        run = 1 if fresh else run + 1
        if not fresh:
            assert actions[-1] == actions[-2]  # a held decision takes the same action again
    seen = np.bincount(lengths, minlength=11)[1:] / len(lengths)
    assert np.abs(seen - hold_lengths(2.0, 10)).max() < 0.01, seen
    assert np.bincount(actions, minlength=5) / len(actions) == pytest.approx(
        np.full(5, 0.2), abs=0.02
    )


def test_a_hold_is_greedy_at_epsilon_0_and_one_decision_at_longest_1():
    rng, q = np.random.default_rng(0), np.array([0.0, 3.0, 1.0])
    assert HeldExploration(1, longest=8).choose(0, q, 0.0, rng) == 1
    one = HeldExploration(1, longest=1)
    for _ in range(50):
        one.choose(0, q, 1.0, rng)
        assert one.left[0] == 0


def test_an_episode_end_drops_the_hold():
    cfg = build_config("tiny")
    model = build_model(cfg.obs_shape, 3, cfg.model)
    actor = Actor(Finishes(), model, Recorder(), np.random.default_rng(0), cfg.obs_shape,
                  hold_longest=50, hold_exponent=0.0)  # fmt: skip
    holds = []
    for _ in range(3):
        actor.step(1.0)
        holds.append(int(actor.hold.left[0]))
    assert holds[0] > 0 and holds[-1] == 0  # held while the episode ran, dropped at its end


class ActionRecorder(Recorder):
    def add(self, obs, action, reward, terminated, truncated, episode_start, hidden=None, stream=0):
        self.steps.append(action)


def test_a_resumed_actor_goes_on_with_the_action_it_held():
    """An actor frozen halfway through a hold and loaded into a fresh one takes the same actions
    from there as the one that went on: the hold is part of the acting state."""
    from kartrl.envs.factory import make_env_factory
    from kartrl.train.actor import make_vector_env

    cfg = build_config("tiny")
    factory, model = make_env_factory(cfg), build_model(cfg.obs_shape, 5, cfg.model)

    def actor(replay):
        rngs = [np.random.default_rng(7 + i) for i in range(2)]
        return Actor(make_vector_env(factory, 2), model, replay, rngs, cfg.obs_shape,
                     hold_longest=30, hold_exponent=0.0)  # fmt: skip

    first = actor(ActionRecorder())
    first.reset(seeds=[1, 2])
    for _ in range(9):
        first.step(0.5)
    state = first.state_dict()
    assert state["in_episode"] == [True, True] and max(state["hold_left"]) > 0
    second = actor(ActionRecorder())
    second.load_state_dict(state)
    before = len(first.replay.steps)
    for _ in range(25):
        first.step(0.5)
        second.step(0.5)
    assert first.replay.steps[before:] == second.replay.steps
    assert len(set(second.replay.steps)) > 1
