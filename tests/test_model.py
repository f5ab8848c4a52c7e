"""DRQN shapes, heads, gradients and the one-frame actor step."""

from __future__ import annotations

import pytest
import torch

from kartrl.config import ModelConfig, preset
from kartrl.model import DRQN, conv_shapes

PAPER = (32, 64, 128, 256)


@pytest.mark.parametrize(
    ("size", "outs", "feature_dim"),
    [
        ((240, 320), [(32, 29, 39), (64, 3, 4), (128, 1, 2), (256, 1, 2)], 512),
        ((120, 160), [(32, 14, 19), (64, 1, 2), (128, 1, 2), (256, 1, 2)], 512),
        ((72, 136), [(32, 8, 16), (64, 1, 2), (128, 1, 2), (256, 1, 2)], 512),
        ((84, 84), [(32, 10, 10), (64, 1, 1), (128, 1, 1), (256, 1, 1)], 256),
        ((36, 36), [(32, 4, 4), (64, 1, 1), (128, 1, 1), (256, 1, 1)], 256),
    ],
)
def test_conv_output_shapes(size, outs, feature_dim):
    shapes = conv_shapes(size, PAPER)
    assert [s.out for s in shapes] == outs
    model = DRQN(size, 5, ModelConfig(channels=PAPER, lstm_hidden=8))
    assert model.feature_dim == feature_dim
    x = torch.zeros(2, *size, dtype=torch.uint8)
    assert model.features(x).shape == (2, feature_dim)


def test_paper_size_pools_only_while_at_least_2x2():
    shapes = conv_shapes((240, 320), PAPER)
    assert [s.conv for s in shapes] == [(32, 59, 79), (64, 7, 9), (128, 3, 4), (256, 1, 2)]
    assert [s.pooled for s in shapes] == [True, True, True, False]


def test_too_small_input_is_rejected():
    with pytest.raises(ValueError, match="too small"):
        conv_shapes((20, 20), PAPER)


def test_pool_switches_are_recorded_for_deconvolution():
    model = DRQN((72, 136), 5, ModelConfig())
    x = torch.rand(1, 1, 72, 136)
    y, switches, size = model.conv1.forward_with_switches(x)
    assert switches is not None and switches.shape == y.shape and tuple(size) == (1, 16, 17, 33)
    unpooled = torch.nn.MaxUnpool2d(2)(y, switches, output_size=size)
    assert unpooled.shape == size
    assert model.conv3.forward_with_switches(model.conv2(y))[1] is None  # 1x2 map: no pool


@pytest.mark.parametrize("head", ["paper", "plain", "dueling"])
def test_forward_shapes_and_gradients_reach_every_parameter(head):
    cfg = preset("tiny").model
    cfg.head = head
    model = DRQN((36, 36), 5, cfg)
    obs = torch.randint(0, 256, (3, 6, 36, 36), dtype=torch.uint8)
    q, (h, c) = model(obs)
    assert q.shape == (3, 6, 5) and h.shape == c.shape == (1, 3, cfg.lstm_hidden)
    (q * torch.randn_like(q)).sum().backward()  # a plain sum would cancel dueling advantages
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_q_is_v_times_softmax_a():
    model = DRQN((36, 36), 5, preset("tiny").model)
    obs = torch.randint(0, 256, (2, 4, 36, 36), dtype=torch.uint8)
    q, _ = model(obs)
    v, a = model.head_parts(obs)
    assert torch.allclose(q, v * a, atol=1e-6)
    assert torch.allclose(a.sum(-1), torch.ones(2, 4), atol=1e-6) and (a > 0).all()


def test_dueling_head_subtracts_the_mean_advantage():
    cfg = preset("tiny").model
    cfg.head = "dueling"
    model = DRQN((36, 36), 4, cfg)
    obs = torch.randint(0, 256, (2, 3, 36, 36), dtype=torch.uint8)
    q, _ = model(obs)
    feats = model.features(obs.flatten(0, 1)).view(2, 3, -1)
    out, _ = model.lstm(feats)
    assert torch.allclose(q.mean(-1, keepdim=True), model.value(out), atol=1e-5)


def test_stepping_frame_by_frame_matches_the_sequence_forward():
    model = DRQN((36, 36), 5, preset("tiny").model).eval()
    obs = torch.randint(0, 256, (1, 5, 36, 36), dtype=torch.uint8)
    q_seq, state_seq = model(obs)
    state = model.initial_state(1)
    for t in range(5):
        q_t, state = model.step(obs[0, t], state)
        assert torch.allclose(q_t, q_seq[:, t], atol=1e-5)
    assert torch.allclose(state[0], state_seq[0], atol=1e-5)


def test_burn_in_steps_get_no_gradient_but_same_values():
    # eval mode, so batch norm does not couple the frames of the batch
    model = DRQN((36, 36), 5, preset("tiny").model).eval()
    obs = torch.rand(2, 6, 36, 36, requires_grad=True)
    q_all, _ = model(obs)
    q_burn, _ = model(obs, burn_in=2)
    assert torch.allclose(q_all, q_burn, atol=1e-6)
    q_burn[:, 2:].sum().backward()
    assert obs.grad[:, :2].abs().sum() == 0  # warm-up frames: state detached, no gradient
    assert obs.grad[:, 2:].abs().sum() > 0


def test_memoryless_variant_ignores_the_past():
    cfg = preset("tiny").model
    cfg.recurrent = False
    model = DRQN((36, 36), 3, cfg).eval()
    a = torch.randint(0, 256, (1, 4, 36, 36), dtype=torch.uint8)
    b = a.clone()
    b[:, :3] = 0  # different history, same last frame
    assert torch.allclose(model(a)[0][:, -1], model(b)[0][:, -1], atol=1e-6)
