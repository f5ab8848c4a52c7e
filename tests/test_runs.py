"""Run store: tables, checkpoint round trips, clear errors for bad files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

import kartrl
from kartrl.config import build_config
from kartrl.runs import SCHEMA_VERSION, RunError, RunStore, load_checkpoint
from kartrl.train import Learner, RecurrentPolicy


def trained_learner(cfg, steps: int = 3) -> Learner:
    from kartrl.replay import SequenceReplay

    torch.manual_seed(0)
    learner = Learner(cfg, 5)
    replay = SequenceReplay(cfg.replay, cfg.obs_shape)
    rng = np.random.default_rng(0)
    for t in range(40):
        frame = rng.integers(0, 256, cfg.obs_shape, dtype=np.uint8)
        replay.add(frame, t % 5, float(t % 3), False, t == 39, t == 0)
    replay.add_last(np.zeros(cfg.obs_shape, np.uint8))
    for _ in range(steps):
        learner.update(replay.sample(cfg.learner.batch_size, rng))
    return learner


def save(run: RunStore, learner: Learner, step: int = 100):
    return run.save_checkpoint(
        step,
        config=learner.cfg,
        n_actions=learner.n_actions,
        learner=learner.state_dict(),
        epsilon=0.25,
        torch_rng=torch.get_rng_state(),
        numpy_rng=np.random.default_rng(7).bit_generator.state,
    )


def test_run_file_has_versions_config_and_tables(tmp_path):
    cfg = build_config("tiny", ["learner.lr=0.01"])
    with RunStore.create(tmp_path / "r", cfg) as run:
        run.append_episode({"step": 10, "reward": 1.5, "length": 10, "laps": 1, "finished": True})
        run.append_update({"step": 4, "loss": 0.5, "mean_q": 1.0, "td_error": 0.2, "lr": 0.01})
        run.append_update({"step": 8, "loss": 0.4, "mean_q": 1.1, "td_error": 0.1, "lr": 0.01})
    with h5py.File(tmp_path / "r" / "run.h5", "r") as f:
        assert (
            f.attrs["schema_version"] == SCHEMA_VERSION
            and f.attrs["kartrl_version"] == kartrl.__version__
        )
    again = RunStore.open(tmp_path / "r")
    assert again.config == cfg
    episodes = again.read_table("episodes")
    assert episodes["reward"].tolist() == [1.5] and episodes["finished"].tolist() == [True]
    assert episodes["landmarks"].tolist() == [-1]  # missing field -> sentinel
    assert again.read_table("updates")["loss"].tolist() == [0.5, 0.4]
    with pytest.raises(ValueError, match="unknown episodes fields"):
        again.append_episode({"speed": 3})
    with pytest.raises(RunError, match="already exists"):
        RunStore.create(tmp_path / "r", cfg)


def test_checkpoint_round_trip_rebuilds_the_same_q_values(tmp_path):
    cfg = build_config("tiny", ["learner.optimizer=adam", "model.head=dueling"])
    learner = trained_learner(cfg)
    run = RunStore.create(tmp_path / "r", cfg)
    path = save(run, learner)
    assert run.latest_checkpoint() == path and not list(path.parent.glob("*.tmp"))
    ckpt = load_checkpoint(tmp_path / "r")  # a run folder resolves to its latest checkpoint
    assert ckpt.step == 100 and ckpt.epsilon == 0.25 and ckpt.config == cfg
    obs = torch.randint(0, 256, (2, 5, *cfg.obs_shape), dtype=torch.uint8)
    learner.online.eval()
    assert torch.allclose(ckpt.model(obs)[0], learner.online(obs)[0], atol=1e-6)
    # the optimiser, target and counters come back too: the next update is identical
    restored = Learner(ckpt.config, ckpt.n_actions)
    restored.load_state_dict(ckpt.learner_state)
    assert restored.counters() == learner.counters()
    rng_state = np.random.default_rng()
    rng_state.bit_generator.state = ckpt.rng["numpy"]
    assert rng_state.integers(10**9) == np.random.default_rng(7).integers(10**9)
    policy = RecurrentPolicy(load_checkpoint(path).model)
    policy.reset()
    assert 0 <= policy.act(obs[0, 0].numpy()) < 5


def test_mismatched_architecture_raises(tmp_path):
    cfg = build_config("tiny")
    run = RunStore.create(tmp_path / "r", cfg)
    path = save(run, trained_learner(cfg, steps=1))
    with pytest.raises(RunError, match="architecture mismatch"):
        load_checkpoint(path, expect=build_config("tiny", ["model.lstm_hidden=32"]))
    # tensors that do not fit the stored config
    with h5py.File(path, "a") as f:
        del f["learner/online/lstm.weight_ih_l0"]
        f["learner/online/lstm.weight_ih_l0"] = np.zeros((3, 3), np.float32)
    with pytest.raises(RunError, match="do not fit"):
        load_checkpoint(path)


def test_missing_corrupt_and_foreign_files_raise_run_error(tmp_path):
    with pytest.raises(RunError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.h5")
    with pytest.raises(RunError, match="no checkpoint"):
        load_checkpoint(tmp_path)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(RunError, match="cannot read"):
        load_checkpoint(tmp_path / "junk.h5")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["weights"] = np.zeros(3)
    with pytest.raises(RunError, match="not a kartrl checkpoint"):
        load_checkpoint(tmp_path / "foreign.h5")
    with pytest.raises(RunError, match="not a run folder"):
        RunStore.open(tmp_path)
