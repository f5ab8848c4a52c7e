"""The supervised (NeuralKart-style, DAgger) baseline on the tiny preset."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from kartrl.baselines.expert import ExpertDriver
from kartrl.baselines.steering import SteeringNet, conv_output_shape
from kartrl.baselines.supervised.collect import collect, collect_dagger_data, collect_expert_data
from kartrl.baselines.supervised.config import (
    SupervisedConfig,
    build_supervised_config,
    supervised_preset,
)
from kartrl.baselines.supervised.dagger import train_supervised
from kartrl.baselines.supervised.env import make_supervised_env
from kartrl.baselines.supervised.files import (
    ROUND_FIELDS,
    SteeringData,
    SupervisedRun,
    load_model,
    save_model,
)
from kartrl.errors import KartrlError
from kartrl.evaluate.agents import SupervisedAgent
from kartrl.evaluate.protocol import race
from kartrl.progress import RecordingProgress
from kartrl.runs import RunError


@pytest.fixture(scope="module")
def tiny() -> SupervisedConfig:
    return supervised_preset("tiny")


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny):
    """One tiny DAgger run (2 rounds after the demonstrations), shared by several tests."""
    run_dir = tmp_path_factory.mktemp("sup") / "run"
    progress = RecordingProgress()
    result = train_supervised(tiny, run_dir, progress=progress)
    return run_dir, result, progress


# --- config -----------------------------------------------------------------------------------
def test_config_overrides_and_json_round_trip():
    cfg = build_supervised_config("cpu", ["env.track=mountain", "rounds=3", "model.hidden=32,16"])
    assert (cfg.env.track, cfg.dagger.rounds, cfg.model.hidden) == ("mountain", 3, (32, 16))
    assert cfg.obs_shape == (72, 136) and cfg.env.frame_skip == 4
    assert SupervisedConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="ambiguous"):
        build_supervised_config("cpu", ["seed=3"])
    with pytest.raises(ValueError, match="unknown config field"):
        build_supervised_config("cpu", ["train.nope=1"])
    with pytest.raises(ValueError, match="unknown supervised preset"):
        build_supervised_config("paper")
    with pytest.raises(ValueError, match="select"):
        build_supervised_config("cpu", ["dagger.select=worst"])


def test_net_shapes_and_range():
    cfg = supervised_preset("cpu")
    assert conv_output_shape(cfg.obs_shape, cfg.model) == (32, 5, 13)
    net = SteeringNet(cfg.obs_shape, cfg.model).eval()
    out = net(torch.randint(0, 256, (3, *cfg.obs_shape), dtype=torch.uint8))
    assert out.shape == (3,) and bool((out.abs() <= 1).all())
    with pytest.raises(ValueError, match="too small"):
        SteeringNet((16, 16), cfg.model)


# --- data collection --------------------------------------------------------------------------
def test_expert_data_shapes_and_labels(tiny):
    data, stats = collect_expert_data(tiny)
    n = sum(s.steps for s in stats)
    assert len(stats) == tiny.data.expert_episodes and len(data) == n > 0
    assert data.frames.shape == (n, *tiny.obs_shape) and data.frames.dtype == np.uint8
    assert data.labels.dtype == np.float32 and np.all(np.abs(data.labels) <= 80)
    assert np.all(np.abs(data.driven) <= 80)
    assert not np.allclose(data.labels, data.driven)  # the noise is on the executed stick only
    assert set(data.round) == {0} and len(set(data.episode)) == tiny.data.expert_episodes


def test_labels_are_the_experts_on_the_states_reached(tiny):
    """Replaying the executed sticks reaches the same states; the expert labels them."""

    def policy(obs):
        return 50.0  # a bad driver: the expert's labels must disagree with it

    env = make_supervised_env(tiny, laps=1)
    arrays, stats = collect(
        env, 7, policy=policy, beta=0.0, max_steps=20, rng=np.random.default_rng(0)
    )
    assert np.all(arrays["driven"] == 50.0)
    obs, info = env.reset(seed=7)
    expert = ExpertDriver(env.unwrapped.track, env.unwrapped.params)
    for t in range(stats.steps):
        assert np.array_equal(obs, arrays["frames"][t])
        assert expert.act(info["pose"])[0] == pytest.approx(arrays["labels"][t])
        obs, *_, info = env.step(np.array([arrays["driven"][t], 0, 1, 0, 0], np.float32))
    env.close()


def test_dagger_data_comes_from_model_driving(tiny):
    net = SteeringNet(tiny.obs_shape, tiny.model)
    data, stats = collect_dagger_data(tiny, net, round_index=5, rng=np.random.default_rng(1))
    assert tiny.beta_at(5) < 0.05 and len(data) == sum(s.steps for s in stats) > 0
    assert set(data.round) == {5}
    assert np.mean(data.driven != data.labels) > 0.9  # nearly all steps driven by the model


# --- the DAgger loop --------------------------------------------------------------------------
def test_dagger_loop_aggregates(trained, tiny):
    run_dir, result, progress = trained
    rows = result.rounds
    assert [r["round"] for r in rows] == [0, 1, 2]
    samples = [r["samples"] for r in rows]
    assert samples == sorted(samples) and samples[0] < samples[1] < samples[2]
    assert all(r["samples"] == sum(q["new_samples"] for q in rows[: i + 1])
               for i, r in enumerate(rows))  # fmt: skip
    assert [r["beta"] for r in rows] == [1.0, tiny.beta_at(1), tiny.beta_at(2)]
    assert all(r["race_finished"] + r["race_dnf"] == tiny.dagger.race_episodes for r in rows)
    assert result.samples == samples[-1] and not result.stopped
    # the stored datasets: round 1 and 2 samples are model-driven states with expert labels
    parts = [SteeringData.load(run_dir / "data" / f"round_{i:02d}.h5") for i in range(3)]
    assert [len(p) for p in parts] == [r["new_samples"] for r in rows]
    assert all(set(p.round) == {i} for i, p in enumerate(parts))
    assert np.all(np.abs(parts[2].labels) <= 80)
    # the run file
    run = SupervisedRun(run_dir)
    assert run.config() == tiny
    table = run.read_rounds()
    assert set(table) == set(ROUND_FIELDS) and list(table["samples"]) == samples
    with h5py.File(run.path) as f:
        assert f.attrs["schema_version"] == 1 and "kartrl_version" in f.attrs
    # progress: start, episodes, epoch losses, one message per round, finish
    assert progress.total_steps == 3 and progress.finished
    assert len(progress.episodes) == sum(
        tiny.data.expert_episodes if i == 0 else tiny.dagger.episodes for i in range(3)
    )
    assert len(progress.updates) == tiny.train.epochs + 2 * tiny.train.epochs_per_round
    assert len(progress.messages) == 3
    with pytest.raises(RunError, match="already exists"):
        train_supervised(tiny, run_dir)


def test_stop_before_anything_leaves_no_model(tmp_path, tiny):
    result = train_supervised(tiny, tmp_path / "run", stop=lambda: True)
    assert result.stopped and result.model_path is None and result.rounds == []


# --- model files and the race agent -----------------------------------------------------------
def test_checkpoint_round_trip_identical_predictions(tmp_path, tiny):
    torch.manual_seed(0)
    net = SteeringNet(tiny.obs_shape, tiny.model)
    with torch.no_grad():  # non-default batch-norm statistics must survive too
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    net.eval()
    frames = torch.randint(0, 256, (5, *tiny.obs_shape), dtype=torch.uint8)
    path = save_model(tmp_path / "m.h5", net, tiny, round_index=3, samples=42, metrics={"a": 1})
    assert not (tmp_path / "m.h5.tmp").exists()
    loaded = load_model(path)
    assert (loaded.round, loaded.samples, loaded.metrics, loaded.config) == (3, 42, {"a": 1}, tiny)
    assert torch.equal(net(frames), loaded.net(frames))


def test_agent_races(trained):
    run_dir, result, _ = trained
    agent = SupervisedAgent(run_dir)  # a run folder means its model.h5
    assert agent.name == "supervised"
    summary = race(agent, "farm", episodes=2, seed=0)
    assert len(summary.races) == 2 and summary.agent == "supervised"
    assert all(r.steps > 0 for r in summary.races)
    env = agent.make_env("farm", None)
    obs, info = env.reset(seed=0)
    assert obs.shape == agent.config.obs_shape
    action = agent.act(obs, info)
    assert action.shape == (5,) and list(action[1:]) == [0, 1, 0, 0] and abs(action[0]) <= 80
    env.close()


def test_bad_files_raise(tmp_path, trained):
    run_dir, _, _ = trained
    with pytest.raises(RunError, match="does not exist"):
        SupervisedAgent(tmp_path / "missing.h5")
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not hdf5 at all")
    with pytest.raises(RunError, match="cannot read"):
        SupervisedAgent(garbage)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.attrs["kind"] = "kartrl.checkpoint"
    with pytest.raises(RunError, match="not a kartrl supervised model"):
        SupervisedAgent(foreign)
    with pytest.raises(RunError, match="not a kartrl supervised model"):
        SupervisedAgent(run_dir / "run.h5")
    with pytest.raises(RunError, match="steering dataset"):
        SteeringData.load(run_dir / "model.h5")
    with pytest.raises(KartrlError, match="nowhere"):
        make_supervised_env(supervised_preset("tiny"), "nowhere")
    assert issubclass(RunError, KartrlError)
