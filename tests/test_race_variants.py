"""benchmarks/race_variants.py: the zero-state window driver and the averaged checkpoints."""

from __future__ import annotations

import numpy as np
import torch
from run_files import load_benchmark, tiny_config

from kartrl.config import preset
from kartrl.envs.factory import make_env_factory
from kartrl.evaluate.agents import DRQNAgent
from kartrl.model import DRQN
from kartrl.runs import RunStore, load_checkpoint
from kartrl.train import train

race_variants = load_benchmark("race_variants")


def test_window_driver_sees_only_its_last_frames_from_the_zero_state():
    cfg = preset("tiny")
    model = DRQN((36, 36), 5, cfg.model).eval()
    frames = torch.randint(0, 256, (9, 36, 36), dtype=torch.uint8)
    carried = DRQNAgent(model, cfg)
    window = race_variants.WindowAgent(model, cfg, window=4)
    carried.reset()
    window.reset()
    for t in range(len(frames)):
        carried.act(frames[t].numpy())
        window.act(frames[t].numpy())
        if t < 4:  # the window still holds every frame: the same Q as the carried state
            np.testing.assert_allclose(window.last_q, carried.last_q, atol=1e-5)
        else:
            with torch.no_grad():
                q, _ = model(frames[t - 3 : t + 1][None])
            np.testing.assert_allclose(window.last_q, q[0, -1].numpy(), atol=1e-5)
    window.reset()  # a new race forgets the last one's frames
    window.act(frames[0].numpy())
    carried.reset()
    carried.act(frames[0].numpy())
    np.testing.assert_allclose(window.last_q, carried.last_q, atol=1e-5)


def test_averaged_agent_races_the_mean_of_the_weights(tmp_path):
    cfg = tiny_config(200, 100)
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "run", cfg))
    paths = sorted((tmp_path / "run" / "checkpoints").glob("step_*.h5"))
    assert len(paths) == 2
    a, b = (load_checkpoint(p).model.state_dict() for p in paths)
    mean = race_variants.averaged_agent(paths).model.state_dict()
    for key, value in mean.items():
        if value.is_floating_point():
            torch.testing.assert_close(value, (a[key] + b[key]) / 2)
    assert any(not torch.equal(a[k], b[k]) for k in a)  # the two checkpoints differ
