"""Config presets, overrides and JSON round trips."""

from __future__ import annotations

import json

import pytest

from kartrl.config import PRESETS, Config, build_config, preset, short_keys, value_text


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip_through_json(name):
    cfg = preset(name)
    back = Config.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg


def test_paper_preset_has_the_papers_numbers():
    cfg = preset("paper")
    assert cfg.obs_shape == (240, 320)
    assert cfg.model.channels == (32, 64, 128, 256) and cfg.model.lstm_hidden == 900
    assert (cfg.learner.batch_size, cfg.replay.seq_len, cfg.replay.burn_in) == (40, 8, 4)
    assert cfg.replay.capacity == 10_000 and cfg.replay.priority == "reward"
    assert cfg.learner.gamma == 0.9 and cfg.learner.optimizer == "rmsprop"
    assert (cfg.explore.eps_start, cfg.explore.eps_end) == (1.0, 0.1)
    assert cfg.learner.target_update_unit == "episodes"


def test_overrides_convert_types():
    cfg = build_config(
        "cpu",
        [
            "learner.lr=1e-3",
            "batch_size=8",
            "model.channels=8,8,16,16",
            "model.batch_norm=false",
            "env.max_episode_steps=none",
            "run.total_steps=2e5",
            "head=dueling",
        ],
    )
    assert cfg.learner.lr == 1e-3 and cfg.learner.batch_size == 8
    assert cfg.model.channels == (8, 8, 16, 16) and cfg.model.batch_norm is False
    assert cfg.env.max_episode_steps is None and cfg.run.total_steps == 200_000
    assert cfg.model.head == "dueling" and cfg.preset == "cpu"
    assert preset("cpu").learner.lr != 1e-3  # presets are fresh copies


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["nosuchfield=1"], "unknown config field 'nosuchfield'"),
        (["learner.nosuch=1"], "unknown config field 'learner.nosuch'"),
        (["bogus.lr=1"], "unknown config section 'bogus'"),
        (["learner.lr"], "key=value"),
        (["learner.batch_size=big"], "learner.batch_size: cannot read 'big' as int"),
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
    data["learner"]["warp"] = 9
    with pytest.raises(ValueError, match="learner.warp"):
        Config.from_dict(data)


def test_the_old_train_section_still_reads():
    """kartrl 0.1 had one ``train`` section: its names work on the command line and in files."""
    cfg = build_config("cpu", ["train.gamma=0.97", "train.torch_threads=1", "train.reward_clip=2"])
    assert (cfg.learner.gamma, cfg.run.torch_threads, cfg.env.reward_clip) == (0.97, 1, 2.0)
    old = {k: v for k, v in cfg.to_dict().items() if k not in ("learner", "explore", "run")}
    old["env"] = {k: v for k, v in old["env"].items() if k != "reward_clip"}
    old["train"] = {**cfg.to_dict()["learner"], **cfg.to_dict()["explore"],
                    **cfg.to_dict()["run"], "reward_clip": 2.0}  # fmt: skip
    assert Config.from_dict(old) == cfg


@pytest.mark.parametrize(
    "override",
    [
        "learner.gamma=5",
        "learner.gamma=0",
        "learner.lr=-1",
        "learner.lr=0",
        "run.seed=-1",
        "explore.eps_end=1.5",
        "replay.priority_eps=0",
        "run.total_steps=0",
        "env.frame_skip=0",
        "run.keep_checkpoints=0",
        "learner.rmsprop_alpha=1",
        "env.kind=nosuchenv",
    ],
)
def test_out_of_range_values_are_refused_naming_the_field(override):
    key = override.partition("=")[0]
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        build_config("cpu", [override])


def test_short_keys_are_bare_field_names_unless_two_share_one():
    assert short_keys(["model.head", "learner.lr"]) == ["head", "lr"]
    assert short_keys(["a.x", "b.x", "c.y"]) == ["a.x", "b.x", "y"]
    assert short_keys([]) == []


def test_value_text_reads_back_as_the_same_value():
    cfg = build_config("cpu", ["model.recurrent=false", "model.channels=8,16,16,16"])
    assert value_text(cfg.model.recurrent) == "false"
    assert value_text(cfg.model.channels) == "8,16,16,16"
    assert value_text(None) == "none"
    again = build_config("cpu", [f"model.{f}={value_text(getattr(cfg.model, f))}"
                                 for f in ("recurrent", "channels", "head")])  # fmt: skip
    assert again.model == cfg.model
