"""The training loop end to end: a pixel memory task, run files, stop flag, progress calls."""

from __future__ import annotations

import threading

import gymnasium as gym
import numpy as np
import pytest
import torch

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.model import build_model
from kartrl.progress import RecordingProgress
from kartrl.runs import RunStore, load_checkpoint
from kartrl.runs.summary import summarize_run
from kartrl.train import RecurrentPolicy, train
from kartrl.train.validation import best_row, greedy_evaluation


class CueEnv(gym.Env):
    """A cue shown only on the first frame decides which action pays at the last step.

    Frame 0 has its left or right half bright (the cue); frames 1..length-1 are plain grey. The
    last action earns +1 if it matches the cue and -1 otherwise; no other step is rewarded. At the
    last step the frame says nothing, so only an agent with memory can beat chance.
    """

    def __init__(self, size=(36, 36), length=4, seed=0):
        self.observation_space = gym.spaces.Box(0, 255, size, np.uint8)
        self.action_space = gym.spaces.Discrete(2)
        self.size, self.length = size, length
        self._rng = np.random.default_rng(seed)
        self.cue, self.t = 0, 0

    def _frame(self) -> np.ndarray:
        frame = np.full(self.size, 60, np.uint8)
        if self.t == 0:
            half = self.size[1] // 2
            if self.cue == 0:
                frame[:, :half] = 220
            else:
                frame[:, half:] = 220
        return frame

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.cue, self.t = int(self._rng.integers(2)), 0
        return self._frame(), {}

    def step(self, action):
        self.t += 1
        done = self.t >= self.length
        reward = (1.0 if action == self.cue else -1.0) if done else 0.0
        return self._frame(), reward, done, False, {}


def success_rate(model, episodes: int = 200) -> float:
    env, policy, wins = CueEnv(seed=123), RecurrentPolicy(model, epsilon=0.0), 0
    for _ in range(episodes):
        obs, _ = env.reset()
        policy.reset()
        done = False
        while not done:
            obs, reward, done, _, _ = env.step(policy.act(obs))
        wins += reward > 0
    return wins / episodes


MEMORY_TASK = [
    "run.total_steps=2000",
    "learner.learning_starts=200",
    "learner.train_every=1",
    "explore.eps_decay_steps=1000",
    "learner.optimizer=adam",
    "learner.lr=3e-3",
    "run.torch_threads=1",
]


def test_recurrent_agent_solves_a_memory_task_a_memoryless_one_cannot():
    """~25 s: 1800 updates for each of the two agents on the tiny preset."""
    recurrent = train(build_config("tiny", MEMORY_TASK), CueEnv)
    memoryless = train(build_config("tiny", [*MEMORY_TASK, "model.recurrent=false"]), CueEnv)
    assert success_rate(recurrent.learner.online) >= 0.9
    assert 0.3 <= success_rate(memoryless.learner.online) <= 0.7  # chance is 0.5


def test_loop_writes_rows_and_checkpoints_and_reports_progress(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=240", "run.checkpoint_every=100"])
    run = RunStore.create(tmp_path / "run", cfg)
    progress = RecordingProgress()
    result = train(cfg, CueEnv, progress=progress, run=run)
    assert result.steps == 240 and not result.stopped
    assert progress.total_steps == 240 and progress.finished
    assert len(progress.episodes) == result.episodes == 60
    assert len(progress.updates) == result.updates > 0
    episodes = run.read_table("episodes")
    assert len(episodes["reward"]) == 60 and episodes["step"][-1] == 240
    assert np.isnan(episodes["race_time"]).all() and (episodes["landmarks"] == -1).all()
    updates = run.read_table("updates")
    assert len(updates["loss"]) == result.updates and np.isfinite(updates["loss"]).all()
    names = sorted(p.name for p in (tmp_path / "run" / "checkpoints").glob("*.h5"))
    assert names == ["step_00000100.h5", "step_00000200.h5", "step_00000240.h5"]
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt.step == 240 and ckpt.counters["updates"] == result.updates


def test_stop_flag_ends_the_loop_with_a_checkpoint(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=100000"])
    run = RunStore.create(tmp_path / "run", cfg)
    stop = threading.Event()

    class StopAfterThreeEpisodes(RecordingProgress):
        def episode(self, row):
            super().episode(row)
            if len(self.episodes) == 3:
                stop.set()

    progress = StopAfterThreeEpisodes()
    result = train(cfg, CueEnv, progress=progress, run=run, stop=stop)
    assert result.stopped and result.steps == 12 and progress.finished
    assert result.checkpoint is not None and result.checkpoint.name == "step_00000012.h5"
    assert any("stop" in m for m in progress.messages)


def test_wrong_observation_size_is_a_clear_error():
    cfg = build_config("tiny", ["run.total_steps=10"])
    with pytest.raises(ValueError, match="does not match the network input"):
        train(cfg, lambda: CueEnv(size=(40, 40)))


def test_trains_on_the_built_in_simulator():
    pytest.importorskip("kartrl.envs.sim.kart_env")
    cfg = build_config("tiny", ["run.total_steps=120", "env.max_episode_steps=40"])
    result = train(cfg, make_env_factory(cfg))
    assert result.steps == 120 and result.episodes >= 3 and result.updates > 0


def test_a_training_stall_cut_off_reaches_the_training_env_only(tmp_path):
    pytest.importorskip("kartrl.envs.sim.kart_env")
    sets = ["run.total_steps=150", "run.checkpoint_every=150", "run.eval_episodes=1",
            "env.stall_seconds=0.5", "env.wall_seconds=0.2",
            "env.max_episode_steps=400"]  # fmt: skip
    cfg = build_config("tiny", sets)
    base = make_env_factory(cfg)
    made = []

    def factory(**extra):
        env = base(**extra)
        made.append((extra, env.unwrapped.stall_frames, env.unwrapped.wall_frames))
        return env

    result = train(cfg, factory, run=RunStore.create(tmp_path / "run", cfg))
    # training env: 0.5 s = 15 frames = 4 agent steps without a landmark ends an episode;
    # the evaluation env keeps the simulator's 10 s and no wall rule
    assert made == [({"stall_seconds": 0.5, "wall_seconds": 0.2}, 15, 6), ({}, 300, 0)]
    lengths = RunStore.open(tmp_path / "run").read_table("episodes")["length"]
    assert result.episodes >= 10 and lengths.max() < 150
    with pytest.raises(ValueError, match="built-in simulator"):
        build_config("tiny", ["env.stall_seconds=3", "env.kind=carracing"])
    with pytest.raises(ValueError, match="env.wall_seconds .*built-in simulator"):
        build_config("tiny", ["env.wall_seconds=1", "env.kind=carracing"])


def test_checkpoints_are_raced_greedily_and_the_best_is_named(tmp_path):
    base = ["run.total_steps=240", "run.checkpoint_every=100"]
    plain = build_config("tiny", base)
    evaluated = build_config("tiny", [*base, "run.eval_episodes=6", "run.eval_seed=50"])
    result = train(evaluated, CueEnv, run=RunStore.create(tmp_path / "a", evaluated))
    reference = train(plain, CueEnv, run=RunStore.create(tmp_path / "b", plain))
    # evaluating uses its own env and no random numbers of the training: same weights
    wa, wb = result.learner.online.state_dict(), reference.learner.online.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)

    store = RunStore.open(tmp_path / "a")
    table = store.read_table("evaluations")
    assert list(table["step"]) == [100, 200, 240]
    assert (table["episodes"] == 6).all() and (table["seed"] == 50).all()
    assert (table["epsilon"] == 0).all() and (table["finish_rate"] == 0).all()
    assert set(np.round(table["reward_mean"] * 6).astype(int)) <= set(range(-6, 7, 2))
    best_step = int(table["step"][np.argmax(table["reward_mean"])])  # first of equals wins
    assert store.best_checkpoint() == store.checkpoint_path(best_step)
    pointer = tmp_path / "a" / "checkpoints" / "best"
    assert load_checkpoint(pointer).step == best_step
    assert summarize_run(tmp_path / "a")["best_checkpoint"] == f"step_{best_step:08d}.h5"
    assert RunStore.open(tmp_path / "b").best_checkpoint() is None


def test_greedy_evaluation_matches_a_policy_driven_by_hand():
    cfg = build_config("tiny")
    model = build_model(cfg.obs_shape, 2, cfg.model)
    row = greedy_evaluation(model, CueEnv(), episodes=8, seed=3, step=7)
    policy, env, total = RecurrentPolicy(model), CueEnv(), 0.0
    for i in range(8):
        obs, _ = env.reset(seed=3 + i)
        policy.reset()
        done = False
        while not done:
            obs, reward, done, _, _ = env.step(policy.act(obs))
            total += reward
    assert row["reward_mean"] == pytest.approx(total / 8)
    assert row["step"] == 7 and row["dnf"] == 8 and np.isnan(row["race_time_mean"])


def test_best_row_ranks_finishes_before_reward_and_keeps_to_its_own_rows():
    table = {
        "step": np.array([10, 20, 30, 40, 50]),
        "episodes": np.array([10, 10, 10, 10, 5]),
        "seed": np.array([1000, 1000, 1000, 0, 1000]),
        "epsilon": np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
        "finish_rate": np.array([0.2, 0.9, 0.9, 1.0, 1.0]),
        "reward_mean": np.array([500.0, 100.0, 120.0, 900.0, 900.0]),
    }
    assert best_row(table, episodes=10, seed=1000)["step"] == 30  # 40: other seed, 50: 5 races
    assert best_row(table, episodes=10, seed=1000, up_to=25)["step"] == 20
    assert best_row(table, episodes=10, seed=1000, up_to=5) is None


def straight_and_resumed(tmp_path, cfg, total: int, stop: int):
    """``cfg(total)`` trained straight, and ``cfg(stop)`` trained then resumed to ``total``: both
    results and both run stores."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    a = train(cfg(total), make_env_factory(cfg(total)), run=RunStore.create(straight, cfg(total)))
    train(cfg(stop), make_env_factory(cfg(stop)), run=RunStore.create(resumed, cfg(stop)))
    store = RunStore.open(resumed)
    store.update_config(cfg(total))
    b = train(cfg(total), make_env_factory(cfg(total)), run=store, resume=True)
    return a, b, RunStore.open(straight), RunStore.open(resumed)


def test_three_envs_resume_exactly_from_a_checkpoint(tmp_path):
    """The vectorized single-process loop: 3 envs, a checkpoint mid-episode, resumed, equals a
    straight run (tables, weights, the replay's streams)."""

    def cfg(total):
        return build_config("tiny", [f"run.total_steps={total}", "run.checkpoint_every=90",
                                     "run.num_envs=3", "learner.replay_ratio=4"])  # fmt: skip

    a, b, ta, tb = straight_and_resumed(tmp_path, cfg, 270, 90)
    assert a.steps == b.steps == 270 and a.updates == b.updates > 0
    sa, sb = a.learner.state_dict()["online"], b.learner.state_dict()["online"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    for table, column in (("episodes", "reward"), ("episodes", "env"), ("updates", "loss")):
        assert np.array_equal(ta.read_table(table)[column], tb.read_table(table)[column])


def test_a_frame_stack_network_trains_and_resumes_exactly(tmp_path):
    """4 stacked frames and no memory (the study's middle arm): the loop trains it and a
    resume mid-episode carries the past frames on."""

    def cfg(total):
        return build_config("tiny", [f"run.total_steps={total}", "run.checkpoint_every=70",
                                     "model.frame_stack=3", "model.recurrent=false"])  # fmt: skip

    a, b, _, _ = straight_and_resumed(tmp_path, cfg, 140, 70)
    assert a.updates == b.updates > 0
    sa, sb = a.learner.state_dict()["online"], b.learner.state_dict()["online"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_step_size_schedule_follows_env_steps_and_resumes_exactly(tmp_path):
    """learner.lr_decay_steps: each update's step size is the linear schedule's at the env step
    it was made at (lr until lr_decay_start), the last ones are lr_end, and a run resumed
    mid-decay matches a straight one."""

    def cfg(total):
        sets = ["run.checkpoint_every=90", "run.num_envs=3", "learner.replay_ratio=4",
                "learner.lr_decay_steps=120", "learner.lr_end=1e-5",
                "learner.lr_decay_start=60"]  # fmt: skip
        return build_config("tiny", [f"run.total_steps={total}", *sets])

    a, b, straight, resumed = straight_and_resumed(tmp_path, cfg, 240, 90)
    updates = straight.read_table("updates")
    lr = cfg(240).learner.lr
    steps = updates["step"] - 3  # a row follows the 3 envs' step
    expected = np.where(steps <= 60, lr, lr + (1e-5 - lr) * np.minimum(steps - 60, 120) / 120)
    assert np.allclose(updates["lr"], expected, rtol=1e-5)
    assert np.isclose(updates["lr"][0], lr) and np.isclose(updates["lr"][-1], 1e-5)
    assert np.array_equal(updates["lr"], resumed.read_table("updates")["lr"])
    sa, sb = a.learner.state_dict()["online"], b.learner.state_dict()["online"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
