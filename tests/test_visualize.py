"""kartrl visualize: the deconvolution's maths, the plots (also of a live run) and the CLI."""

from __future__ import annotations

import subprocess
import sys
import time

import cv2
import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import ModelConfig, build_config, preset
from kartrl.errors import KartrlError
from kartrl.model import DRQN
from kartrl.runs import RunStore
from kartrl.visualize import frames as frames_mod
from kartrl.visualize.curves import moving_average, plot_curves, read_run
from kartrl.visualize.deconv import (
    activation_signal,
    project,
    record,
    strongest_channels,
    top_reconstructions,
)
from kartrl.visualize.streams import key_moments

runner = CliRunner()


pytestmark = pytest.mark.usefixtures("one_thread")


# --- deconvolution -------------------------------------------------------------------------
@pytest.mark.parametrize("size", [(36, 36), (72, 136), (61, 83), (241, 323)])
@pytest.mark.parametrize("bn", ["skip", "scale"])
def test_reconstructions_have_the_input_shape(size, bn):
    torch.manual_seed(0)
    model = DRQN(size, 5, ModelConfig(channels=(4, 6, 6, 8), lstm_hidden=4))
    frames = torch.randint(0, 256, (2, *size), dtype=torch.uint8)
    trace = record(model, frames)
    assert torch.allclose(trace.output("conv4").flatten(1), model.eval().features(frames))
    for layer in ("conv1", "conv2", "conv3", "conv4"):
        signal = activation_signal(trace, layer, 0, "map")
        assert project(model, trace, layer, signal, bn=bn).shape == (2, 1, *size)
    channels, values, images = top_reconstructions(model, trace, "conv2", k=3, bn=bn)
    assert channels.shape == values.shape == (2, 3) and images.shape == (2, 3, *size)


SEVEN = np.array(  # an asymmetric "7": the reconstruction must reproduce it, not a flip of it
    [
        [0, 1, 1, 1, 1, 1, 1, 0],
        [0, 0, 0, 0, 0, 1, 1, 0],
        [0, 0, 0, 0, 1, 1, 0, 0],
        [0, 0, 0, 1, 1, 0, 0, 0],
        [0, 0, 0, 1, 0, 0, 0, 0],
        [0, 0, 1, 1, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0, 0, 0],
    ],
    np.float32,
)


def seven_model() -> tuple[DRQN, torch.Tensor]:
    """conv1 with one channel whose filter is the "7" (strokes 1, background -0.25), the rest 0."""
    model = DRQN((36, 36), 5, ModelConfig(channels=(2, 2, 2, 2), batch_norm=False, lstm_hidden=4))
    pattern = torch.from_numpy(np.where(SEVEN > 0, 1.0, -0.25).astype(np.float32))
    with torch.no_grad():
        model.conv1.conv.weight.zero_()
        model.conv1.conv.bias.zero_()
        model.conv1.conv.weight[0, 0] = pattern
    return model.eval(), pattern


def frame_with_seven(row: int, col: int) -> torch.Tensor:
    """A black 36x36 frame with the "7" drawn (value 1) at pixel (row, col)."""
    frame = torch.zeros(1, 36, 36)
    frame[0, row : row + 8, col : col + 8] = torch.from_numpy(SEVEN)
    return frame


def test_one_activation_reconstructs_the_filter_where_it_fired():
    model, pattern = seven_model()
    frame = frame_with_seven(8, 20)  # exactly under conv1 output (2, 5): stride 4
    trace = record(model, frame, upto="conv1")
    strength = float(SEVEN.sum())  # the aligned response: every stroke pixel times 1
    pooled = trace.output("conv1")[0, 0]
    assert float(pooled.max()) == pytest.approx(strength)
    assert int(trace["conv1"].switches[0, 0].flatten()[pooled.argmax()]) == 2 * 8 + 5
    recon = project(model, trace, "conv1", activation_signal(trace, "conv1", 0, "max"))[0, 0]
    expected = torch.zeros(36, 36)
    expected[8:16, 20:28] = strength * pattern
    assert torch.allclose(recon, expected, atol=1e-5)


def test_the_switches_of_the_forward_pass_place_the_reconstruction():
    model, pattern = seven_model()
    # conv1 outputs (2, 5) and (3, 4) share the 2x2 pool window (1, 2): only the switch differs
    trace_a = record(model, frame_with_seven(8, 20), upto="conv1")
    trace_b = record(model, frame_with_seven(12, 16), upto="conv1")
    sig_a = activation_signal(trace_a, "conv1", 0, "max")
    sig_b = activation_signal(trace_b, "conv1", 0, "max")
    assert torch.equal(sig_a.nonzero(), sig_b.nonzero())  # the same pooled activation
    assert not torch.equal(trace_a["conv1"].switches, trace_b["conv1"].switches)
    recon_a = project(model, trace_a, "conv1", sig_a)[0, 0]
    recon_b = project(model, trace_b, "conv1", sig_b)[0, 0]
    assert torch.allclose(recon_b[12:20, 16:24], recon_a[8:16, 20:28], atol=1e-5)
    assert float(recon_b[8:12].abs().sum()) == 0.0  # nothing left at the old place's top rows
    # the same signal through the other frame's switches lands where that frame's max was
    trace_b.layers[0].switches = trace_a["conv1"].switches
    assert torch.allclose(project(model, trace_b, "conv1", sig_b)[0, 0], recon_a, atol=1e-5)


def test_conv1_projection_with_bn_scale_is_the_gradient_of_the_activation():
    torch.manual_seed(1)
    model = DRQN((36, 36), 5, preset("tiny").model)
    bn = model.conv1.bn
    with torch.no_grad():
        bn.weight.uniform_(0.5, 2.0)
        bn.running_var.uniform_(0.2, 3.0)
        bn.running_mean.normal_(0.0, 0.1)
    model.eval()
    x = torch.rand(1, 1, 36, 36, requires_grad=True)
    trace = record(model, x.detach()[:, 0])
    channel = int(strongest_channels(trace, "conv1", 1)[0][0, 0])
    signal = activation_signal(trace, "conv1", channel, "max")
    unit = (signal > 0).float()  # the activation's place, with value 1
    assert float(signal.sum()) > 0 and int(unit.sum()) == 1
    (model.conv1(x) * unit).sum().backward()
    assert torch.allclose(project(model, trace, "conv1", unit, bn="scale"), x.grad, atol=1e-6)
    recon = project(model, trace, "conv1", signal, bn="scale")  # scaled by the activation
    assert torch.allclose(recon, float(signal.sum()) * x.grad, atol=1e-5)


def test_a_frame_stack_projects_onto_each_frame_of_its_stack_and_is_the_gradient_at_conv1():
    """frame_stack = 3: the trace is of (N, 3, H, W) stacks, a projection has one picture per
    frame of the stack (the gradient at conv1 with bn="scale"), and the pictures shown are the
    newest frame's."""
    torch.manual_seed(2)
    model = DRQN((36, 36), 5, ModelConfig(channels=(4, 6, 6, 8), lstm_hidden=4, frame_stack=3))
    model.eval()
    x = torch.rand(2, 3, 36, 36, requires_grad=True)
    trace = record(model, x.detach())
    assert torch.allclose(trace.output("conv4").flatten(1), model.features(x.detach()))
    for layer in ("conv1", "conv4"):
        signal = activation_signal(trace, layer, 0, "map")
        assert project(model, trace, layer, signal).shape == (2, 3, 36, 36)
    channel = int(strongest_channels(trace, "conv1", 1)[0][0, 0])
    unit = (activation_signal(trace, "conv1", channel, "max") > 0).float()
    (model.conv1(x) * unit).sum().backward()
    assert torch.allclose(project(model, trace, "conv1", unit, bn="scale"), x.grad, atol=1e-6)
    channels, _, images = top_reconstructions(model, trace, "conv2", k=2)
    newest = project(model, trace, "conv2", activation_signal(trace, "conv2", channels[:, 1]))
    assert images.shape == (2, 2, 36, 36) and torch.equal(images[:, 1], newest[:, -1])
    with pytest.raises(ValueError, match="takes 3 frame"):
        record(model, x.detach()[:, 0])  # one frame a step for a network that stacks three


def test_a_drives_inputs_are_the_stacks_the_network_saw_with_zeros_before_each_race():
    frames = np.arange(1, 8, dtype=np.uint8)[:, None, None] * np.ones((1, 36, 36), np.uint8)
    drove = frames_mod.Drive(frames, np.zeros(7), "farm", "policy", np.array([0, 4]))
    assert np.array_equal(drove.inputs([1, 5]), frames[[1, 5]])
    stacks = drove.inputs([0, 3, 4, 6], stack=3)
    assert stacks.shape == (4, 3, 36, 36)
    assert [list(s[:, 0, 0]) for s in stacks] == [[0, 0, 1], [2, 3, 4], [0, 0, 5], [5, 6, 7]]
    # the same stacks as the network builds from the race's frames with its zero start
    model = DRQN((36, 36), 5, ModelConfig(channels=(2, 2, 2, 2), lstm_hidden=2, frame_stack=3))
    built, _ = model._stacked(torch.from_numpy(frames[4:])[None], None)
    assert np.array_equal(built[0, [0, 2]].numpy(), stacks[2:])


def test_strongest_channels_rank_by_peak_activation():
    torch.manual_seed(2)
    model = DRQN((72, 136), 5, ModelConfig())
    trace = record(model, torch.randint(0, 256, (3, 72, 136), dtype=torch.uint8))
    channels, values = strongest_channels(trace, "conv2", 5)
    peaks = trace.output("conv2").flatten(2).amax(2)
    assert (values[:, :-1] >= values[:, 1:]).all()
    assert torch.allclose(values, peaks.gather(1, channels))
    assert torch.allclose(values[:, 0], peaks.max(1).values)
    assert strongest_channels(trace, "conv2", 999)[0].shape == (3, 32)  # capped at C


def test_bad_layer_and_position_are_value_errors():
    model = DRQN((36, 36), 5, preset("tiny").model)
    trace = record(model, torch.zeros(1, 36, 36), upto="conv2")
    with pytest.raises(ValueError, match="unknown layer"):
        activation_signal(trace, "conv7", 0)
    with pytest.raises(ValueError, match="outside"):
        activation_signal(trace, "conv1", 0, (9, 9))
    with pytest.raises(ValueError, match="stops before conv3"):
        project(model, trace, "conv3", torch.zeros(1, 8, 1, 1))


@pytest.mark.parametrize("head", ["paper", "plain", "dueling"])
def test_model_streams_match_forward_and_step(head):
    cfg = preset("tiny").model
    cfg.head = head
    model = DRQN((36, 36), 5, cfg).eval()
    obs = torch.randint(0, 256, (1, 6, 36, 36), dtype=torch.uint8)
    q, _ = model(obs)
    parts, _ = model.streams(obs)
    assert torch.allclose(parts["q"], q, atol=1e-6)
    if head == "paper":
        assert torch.allclose(parts["v"] * parts["a"], q, atol=1e-6)
        assert torch.allclose(parts["a"].sum(-1), torch.ones(1, 6), atol=1e-6)
    state, stepped = None, []
    for t in range(6):  # one frame at a time with the state carried = the whole sequence
        step_parts, state = model.streams(obs[:, t : t + 1], state)
        stepped.append(step_parts["q"])
    assert torch.allclose(torch.cat(stepped, 1), q, atol=1e-5)


def test_key_moments_pick_changes_of_the_leading_action():
    a = np.full((60, 3), 0.2)
    a[:, 0] = 0.6
    a[20:40] = [0.1, 0.8, 0.1]  # action 1 leads from step 20, action 0 again from step 40
    moments = key_moments({"a": a, "q": a}, count=3)
    assert 20 in moments and 40 in moments and moments == sorted(moments)


# --- training curves -----------------------------------------------------------------------
def fill_run(folder, episodes: int, finish_at: int | None, flush_every: float = 0.0) -> RunStore:
    store = RunStore.create(folder, build_config("tiny"), flush_every=flush_every)
    for i in range(episodes):
        store.append_episode(
            {
                "step": 50 * (i + 1),
                "reward": float(i),
                "length": 50,
                "landmarks": i % 7,
                "laps": int(finish_at is not None and i >= finish_at) * 3,
                "finished": finish_at is not None and i >= finish_at,
                "epsilon": max(0.1, 1.0 - i / 20),
                "wall_time": time.time(),
            }
        )
        store.append_update({"step": 50 * i + 25, "loss": 1.0 / (i + 1), "mean_q": 0.1 * i})
    return store


def test_curves_from_finished_runs(tmp_path):
    fill_run(tmp_path / "farm-a", 30, finish_at=12).close()
    fill_run(tmp_path / "farm-b", 20, finish_at=None).close()
    runs = [read_run(tmp_path / "farm-a"), read_run(tmp_path / "farm-b")]
    summaries = plot_curves(runs, tmp_path / "curves.png")
    assert [(s.label, s.episodes, s.first_finish) for s in summaries] == [
        ("farm-a", 30, 12),
        ("farm-b", 20, None),
    ]
    image = cv2.imread(str(tmp_path / "curves.png"))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 600


def test_a_snapshot_cut_between_two_columns_is_made_consistent(tmp_path):
    fill_run(tmp_path / "run", 10, finish_at=None).close()
    with h5py.File(tmp_path / "run" / "run.h5", "a") as f:  # a flush stopped after one column
        f["episodes/reward"].resize((12,))
    tables = read_run(tmp_path / "run")
    assert {len(c) for c in tables.episodes.values()} == {10}


def test_curves_from_a_live_run(tmp_path):
    store = fill_run(tmp_path / "live", 15, finish_at=5)  # flushed row by row, still open
    store.flush_every = 3600.0
    store.append_episode({"step": 10_000, "reward": 1.0})  # buffered, not on disk yet
    holder = subprocess.Popen(  # another process holds run.h5 open for writing, as mid-flush
        [
            sys.executable,
            "-c",
            "import sys, time, h5py\n"
            f"f = h5py.File({str(store.path)!r}, 'a')\n"
            "print('open', flush=True)\n"
            "sys.stdin.read()\n",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "open"
        tables = read_run(tmp_path / "live")
        summaries = plot_curves([tables], tmp_path / "live.png")
    finally:
        holder.communicate("", timeout=30)
    assert tables.n_episodes == 15 and summaries[0].first_finish == 5
    assert (tmp_path / "live.png").stat().st_size > 10_000
    store.close()  # the writer still works after the reader
    assert read_run(tmp_path / "live").n_episodes == 16


def test_reading_a_folder_without_a_run_fails_clearly(tmp_path):
    with pytest.raises(KartrlError, match="not a run folder"):
        read_run(tmp_path)
    RunStore.create(tmp_path / "empty", build_config("tiny"))
    with pytest.raises(KartrlError, match="no episodes"):
        plot_curves([read_run(tmp_path / "empty")], tmp_path / "x.png")


def test_moving_average_skips_nans_and_trails():
    values = np.array([1.0, 3.0, np.nan, 5.0, 7.0])
    assert np.allclose(moving_average(values, 2), [1.0, 2.0, 3.0, 5.0, 6.0])


# --- the command ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A run folder with episodes, updates and a checkpoint: the tiny preset, 60 steps."""
    from kartrl.envs.factory import make_env_factory
    from kartrl.train import train

    folder = tmp_path_factory.mktemp("tiny") / "run"
    cfg = build_config("tiny", ["run.total_steps=60", "run.torch_threads=1"])
    store = RunStore.create(folder, cfg)
    try:
        train(cfg, make_env_factory(cfg), run=store)
    finally:
        store.close()
    return folder


def assert_one_error_line(result):
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, tiny_run):
    RunStore.create(tmp_path / "empty", build_config("tiny"))
    for args in (
        ["--layer", "conv9", "--checkpoint", str(tiny_run)],
        ["--checkpoint", str(tmp_path / "missing.h5")],
        ["--checkpoint", str(tmp_path)],  # a folder without checkpoints
        ["--run", str(tmp_path / "empty")],
        ["--run", str(tmp_path / "nothing-here")],
        ["--frames", "0", "--checkpoint", str(tiny_run)],
        ["--track", "moon", "--checkpoint", str(tiny_run)],
        ["--driver", "ghost", "--checkpoint", str(tiny_run)],
    ):
        assert_one_error_line(runner.invoke(app, ["visualize", *args, "--out", str(tmp_path)]))
    monkeypatch.setattr(frames_mod, "DEFAULT_CHECKPOINTS", (tmp_path / "models/drqn-farm.h5",))
    result = runner.invoke(app, ["visualize", "--out", str(tmp_path / "out")])
    assert_one_error_line(result)
    assert "models/drqn-farm.h5" in result.output
    assert not (tmp_path / "out").exists()  # nothing written before the inputs are checked


def test_cli_draws_the_deconvolution_of_a_frame_stack_network(tmp_path):
    """A network that stacks 3 frames (mountain's default stacks 4): the sheet and the frame
    pictures come, and the page says which frame the pictures are on."""
    from kartrl.envs.factory import make_env_factory
    from kartrl.train import train

    cfg = build_config("tiny", ["run.total_steps=60", "run.torch_threads=1", "model.frame_stack=3"])
    store = RunStore.create(tmp_path / "run", cfg)
    try:
        train(cfg, make_env_factory(cfg), run=store)
    finally:
        store.close()
    out = tmp_path / "pictures"
    result = runner.invoke(app, ["visualize", "--checkpoint", str(tmp_path / "run"), "--layer",
                                 "conv2", "--frames", "2", "--top", "2", "--steps", "30",
                                 "--out", str(out)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.glob("*.png")) == [
        "conv2_frame00.png", "conv2_frame01.png", "conv2_sheet.png"
    ]  # fmt: skip
    assert "the newest of the 3 it stacks" in (out / "index.html").read_text()


def test_cli_on_a_tiny_checkpoint_writes_pictures_and_the_index(tmp_path, tiny_run):
    out = tmp_path / "pictures"
    result = runner.invoke(
        app,
        ["visualize", "--checkpoint", str(tiny_run), "--layer", "conv1,conv4", "--frames", "2",
         "--top", "2", "--steps", "30", "--run", str(tiny_run), "--streams", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(
        ["conv1_sheet.png", "conv1_frame00.png", "conv1_frame01.png", "conv4_sheet.png",
         "conv4_frame00.png", "conv4_frame01.png", "streams.png", "curves.png"]
    )  # fmt: skip
    page = (out / "index.html").read_text()
    for name in pngs:
        assert f'src="{name}"' in page
        assert cv2.imread(str(out / name)) is not None
    assert "index.html" in result.output
