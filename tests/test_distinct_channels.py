"""The deconvolution pictures of a row show different things (kartrl.visualize.channels)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from run_files import ROOT
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import ModelConfig
from kartrl.model import DRQN
from kartrl.runs import load_checkpoint
from kartrl.visualize.channels import distinct_reconstructions, picture_correlations
from kartrl.visualize.deconv import record, top_reconstructions
from kartrl.visualize.frames import drive, spread
from kartrl.visualize.sheet import analyse_layer

runner = CliRunner()


pytestmark = pytest.mark.usefixtures("one_thread")


def pairs(correlations: np.ndarray) -> np.ndarray:
    """The r of every pair of pictures of every frame."""
    k = correlations.shape[1]
    return np.stack([c[np.triu_indices(k, 1)] for c in correlations])


def test_the_shipped_farm_models_conv4_pictures_differ():
    """``kartrl visualize --layer conv4`` on models/drqn-farm-two-stage.h5 (72x136 input): the 6
    frames of a 300-step greedy drive from seed 0, 4 pictures each. (On the one-command farm
    model, which sees 36x68, the 4 pictures chosen for a frame still correlate up to r = 0.92.)"""
    ckpt = load_checkpoint(ROOT / "models" / "drqn-farm-two-stage.h5")
    drove = drive(ckpt.model, ckpt.config, steps=300, driver="policy", seed=0)
    picks = spread(len(drove.frames), 6)
    strongest = analyse_layer(ckpt.model, drove.frames[picks], picks, "conv4", 4, distinct=1.0)
    alike = pairs(strongest.correlations())
    assert alike.min() > 0.8 and alike.max() > 0.97  # the 4 strongest: one picture four times
    shown = analyse_layer(ckpt.model, drove.frames[picks], picks, "conv4", 4)
    r = pairs(shown.correlations())
    assert r.max() < 0.8, r.max()
    assert (shown.ranks[:, 0] == 0).all()  # each row still starts with the strongest channel
    assert all(len(set(row)) == 4 for row in shown.channels.tolist())
    top = shown.values[:, :1]
    assert (shown.values >= 0.03 * top).all()  # no channel that barely fires


def tiny_trace(seed: int = 0):
    torch.manual_seed(seed)
    model = DRQN((72, 136), 5, ModelConfig(channels=(6, 8, 8, 16), lstm_hidden=4))
    frames = torch.randint(0, 256, (3, 72, 136), dtype=torch.uint8)
    return model, record(model, frames)


def test_threshold_1_is_the_strongest_channels():
    model, trace = tiny_trace()
    channels, values, images = top_reconstructions(model, trace, "conv3", 4)
    got = distinct_reconstructions(model, trace, "conv3", 4, threshold=1.0)
    assert torch.equal(got[0], channels) and torch.equal(got[1], values)
    assert torch.allclose(got[2], images) and got[3].tolist() == [[0, 1, 2, 3]] * 3


@pytest.mark.parametrize("threshold", [0.5, 0.05])
def test_kept_pictures_are_the_strongest_below_the_threshold_else_the_least_alike(threshold):
    model, trace = tiny_trace(1)
    channels, values, images, ranks = distinct_reconstructions(
        model, trace, "conv2", 3, threshold=threshold
    )
    assert images.shape == (3, 3, 72, 136)
    peaks = trace.output("conv2").flatten(2).amax(2)
    for f in range(3):
        assert ranks[f].tolist() == sorted(ranks[f].tolist()) and ranks[f, 0] == 0
        assert torch.equal(values[f], peaks[f, channels[f]])
        assert len(set(channels[f].tolist())) == 3
    r = picture_correlations(images)
    if threshold == 0.5:  # enough differ: every pair is at most the threshold
        assert (pairs(r.numpy()) <= threshold + 1e-9).all()
    full = distinct_reconstructions(model, trace, "conv2", 3, threshold=threshold, pool=8)
    assert full[2].shape == images.shape  # a small pool still gives 3 pictures


def test_the_cli_takes_distinct_and_refuses_a_bad_one(tmp_path):
    result = runner.invoke(app, ["visualize", "--distinct", "0", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "distinct must be above 0" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
