"""DRQN shapes, heads, gradients, the one-frame actor step, and checkpoints from before heads
were modules."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from kartrl.config import ModelConfig, preset
from kartrl.model import DRQN, HEADS, Head, build_model, conv_shapes
from kartrl.runs import load_checkpoint

PAPER = (32, 64, 128, 256)
MODELS = Path(__file__).resolve().parents[1] / "models"


def seeded_frames(shape: tuple[int, int], steps: int) -> torch.Tensor:
    """``(1, steps, H, W)`` uint8 frames from a fixed torch generator."""
    g = torch.Generator().manual_seed(0)
    return torch.randint(0, 256, (1, steps, *shape), dtype=torch.uint8, generator=g)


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
    assert torch.allclose(q.mean(-1, keepdim=True), model.head.value(out), atol=1e-5)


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


# Q of the shipped models on seeded_frames(obs shape, 6), computed before heads were modules.
# The files store the head at the top level (value.weight, ...); every shipped DRQN has the plain
# head, the only head kind in models/ (paper and dueling are covered by the tests below).
SHIPPED_Q = {
    "drqn-farm-two-stage.h5": (
        [0.6878862977027893, 0.5703878998756409, 0.501223623752594, 0.5666019320487976,
         0.6039978861808777],
        [1.1159508228302002, 0.9402650594711304, 0.9816935658454895, 0.8833941221237183,
         0.9782402515411377],
    ),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(SHIPPED_Q))
def test_shipped_model_with_legacy_keys_gives_the_q_values_it_always_gave(name):
    ckpt = load_checkpoint(MODELS / name)  # loads strictly
    assert ckpt.config.model.head == "plain"
    q, _ = ckpt.model(seeded_frames(ckpt.config.obs_shape, 6))
    first, last = SHIPPED_Q[name]
    assert torch.allclose(q[0, 0], torch.tensor(first), rtol=0, atol=1e-6)
    assert torch.allclose(q[0, 5], torch.tensor(last), rtol=0, atol=1e-6)


# Q at the last of seeded_frames((36, 36), 4) of a tiny-preset DRQN with 5 actions built right
# after torch.manual_seed(0), in eval mode, computed before heads were modules: the layers are
# created in the same order (so the same initial weights) and compute the same Q.
FRESH_Q = {
    "paper": [-0.02802932634949684, 0.030935024842619896, 0.018452225252985954,
              0.04639367386698723, -0.024410849437117577],
    "plain": [-0.119407519698143, 0.18354913592338562, 0.0729694813489914, 0.21494822204113007,
              -0.1906907707452774],
    "dueling": [-0.29414859414100647, -0.2831606864929199, -0.28951573371887207,
                -0.0490742065012455, -0.22210566699504852],
}  # fmt: skip


def tiny_model(head: str, seed: int = 0) -> DRQN:
    cfg = preset("tiny").model
    cfg.head = head
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return DRQN((36, 36), 5, cfg).eval()


@pytest.mark.parametrize("head", sorted(FRESH_Q))
def test_heads_initialise_and_compute_as_they_always_did(head):
    q, _ = tiny_model(head)(seeded_frames((36, 36), 4))
    assert torch.allclose(q[0, -1], torch.tensor(FRESH_Q[head]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("head", sorted(FRESH_Q))
def test_state_dicts_with_the_head_at_the_top_level_still_load(head):
    model = tiny_model(head, seed=1)
    legacy = {k.removeprefix("head."): v for k, v in model.state_dict().items()}
    assert "value.weight" in legacy and not any(k.startswith("head.") for k in legacy)
    obs = seeded_frames((36, 36), 4)
    for other in (tiny_model(head, seed=2), copy.deepcopy(tiny_model(head, seed=2))):
        other.load_state_dict(legacy)  # strict: every key found a place
        assert torch.equal(other(obs)[0], model(obs)[0])
    assert "value.weight" in legacy  # the caller's dict is left as it was
    # optimiser moments are stored by parameter position: the head's parameters still come
    # last, in the order they had as attributes of the DRQN
    names = [name for name, _ in model.named_parameters()]
    layers = {
        "paper": ("value", "attention"),
        "plain": ("value",),
        "dueling": ("value", "advantage"),
    }
    expected = [f"head.{layer}.{p}" for layer in layers[head] for p in ("weight", "bias")]
    assert names[-len(expected) :] == expected and names[0].startswith("conv1.")


class SumHead(Head):
    """Throw-away head: Q = Linear(LSTM output) + Linear(conv features)."""

    def __init__(self, hidden: int, feature_dim: int, n_actions: int):
        super().__init__(hidden, feature_dim, n_actions)
        self.memory = nn.Linear(hidden, n_actions)
        self.sight = nn.Linear(feature_dim, n_actions)

    def parts(self, out, feats):
        memory, sight = self.memory(out), self.sight(feats)
        return {"q": memory + sight, "memory": memory, "sight": sight}


def test_a_registered_head_is_built_and_trained_through_the_drqn(monkeypatch):
    monkeypatch.setitem(HEADS, "sum", SumHead)
    cfg = preset("tiny").model
    cfg.head = "sum"  # ModelConfig does not check names itself
    model = DRQN((36, 36), 5, cfg)
    assert isinstance(model.head, SumHead)
    obs = torch.randint(0, 256, (3, 6, 36, 36), dtype=torch.uint8)
    q, _ = model(obs, burn_in=2)
    assert q.shape == (3, 6, 5)
    (q * torch.randn_like(q)).sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    model.eval()
    parts, _ = model.streams(obs)
    assert list(parts) == ["q", "memory", "sight"]
    assert torch.allclose(parts["q"], parts["memory"] + parts["sight"])
    with pytest.raises(ValueError, match="Q = V \\* A"):
        model.head_parts(obs)


def test_unknown_head_is_rejected():
    cfg = preset("tiny").model
    cfg.head = "fancy"
    with pytest.raises(ValueError, match="unknown head 'fancy'"):
        DRQN((36, 36), 5, cfg)


def test_model_and_replay_import_without_the_config():
    # kartrl.config will import kartrl.model.heads.HEADS and kartrl.replay.priorities.PRIORITIES
    # to check names, so neither package may import it at run time
    code = (
        "import sys, kartrl.model, kartrl.replay\n"
        "print(sorted(m for m in sys.modules if m.startswith('kartrl.config')))"
    )
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root
    )
    assert out.stdout.strip() == "[]"


def test_a_frame_stack_sees_the_frames_before_each_step_and_carries_them_on():
    """frame_stack = 3: conv1 takes 3 channels; a sequence stepped one frame at a time with the
    state gives the Q values of the whole sequence at once, and the frames before the first
    come from the state."""
    from kartrl.config import build_config

    cfg = build_config("tiny", ["model.frame_stack=3", "model.recurrent=false"])
    model = build_model(cfg.obs_shape, 4, cfg.model).eval()
    assert model.conv1.conv.in_channels == 3
    gen = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 256, (2, 7, *cfg.obs_shape), dtype=torch.uint8, generator=gen)
    whole, after = model(obs)
    state, steps = model.initial_state(2), []
    for t in range(7):
        q, state = model.step(obs[:, t], state)
        steps.append(q)
    assert torch.allclose(torch.stack(steps, 1), whole, atol=1e-6)
    assert torch.equal(state[2], obs[:, -2:].unsqueeze(0)) and torch.equal(after[2], state[2])
    # the stack matters: the same last frame after other frames gives other Q values
    other = obs.clone()
    other[:, :-1] = 0
    assert not torch.allclose(model(other)[0][:, -1], whole[:, -1])
    loss = model(obs)[0].sum()
    loss.backward()
    assert model.conv1.conv.weight.grad is not None
