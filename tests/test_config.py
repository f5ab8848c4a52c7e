"""Config presets, overrides and JSON round trips."""

from __future__ import annotations

import json

import pytest

from kartrl.config import PRESETS, Config, build_config, preset


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip_through_json(name):
    cfg = preset(name)
    back = Config.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg


def test_paper_preset_has_the_papers_numbers():
    cfg = preset("paper")
    assert cfg.obs_shape == (240, 320)
    assert cfg.model.channels == (32, 64, 128, 256) and cfg.model.lstm_hidden == 900
    assert (cfg.train.batch_size, cfg.replay.seq_len, cfg.replay.burn_in) == (40, 8, 4)
    assert cfg.replay.capacity == 10_000 and cfg.replay.priority == "reward"
    assert cfg.train.gamma == 0.9 and cfg.train.optimizer == "rmsprop"
    assert (cfg.train.eps_start, cfg.train.eps_end) == (1.0, 0.1)
    assert cfg.train.target_update_unit == "episodes"


def test_overrides_convert_types():
    cfg = build_config(
        "cpu",
        [
            "train.lr=1e-3",
            "batch_size=8",
            "model.channels=8,8,16,16",
            "model.batch_norm=false",
            "env.max_episode_steps=none",
            "train.total_steps=2e5",
            "head=dueling",
        ],
    )
    assert cfg.train.lr == 1e-3 and cfg.train.batch_size == 8
    assert cfg.model.channels == (8, 8, 16, 16) and cfg.model.batch_norm is False
    assert cfg.env.max_episode_steps is None and cfg.train.total_steps == 200_000
    assert cfg.model.head == "dueling" and cfg.preset == "cpu"
    assert preset("cpu").train.lr != 1e-3  # presets are fresh copies


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["nosuchfield=1"], "unknown config field 'nosuchfield'"),
        (["train.nosuch=1"], "unknown config field 'train.nosuch'"),
        (["bogus.lr=1"], "unknown config section 'bogus'"),
        (["train.lr"], "key=value"),
        (["train.batch_size=big"], "train.batch_size: cannot read 'big' as int"),
        (["model.batch_norm=maybe"], "as a bool"),
        (["model.head=fancy"], "model.head='fancy'"),
        (["replay.burn_in=7"], "burn_in"),
    ],
)
def test_override_errors_name_the_problem(overrides, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        build_config("cpu", overrides)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        build_config("huge")


def test_from_dict_rejects_unknown_keys():
    data = preset("tiny").to_dict()
    data["train"]["warp"] = 9
    with pytest.raises(ValueError, match="train.warp"):
        Config.from_dict(data)
