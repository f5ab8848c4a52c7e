"""Config presets, overrides and JSON round trips."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from kartrl.config import (
    DEFAULT_PRESET,
    PRESETS,
    TRACK_SETTINGS,
    Config,
    build_config,
    default_preset,
    preset,
    short_keys,
    value_text,
)
from kartrl.runs import RunStore, load_checkpoint
from kartrl.train.start import new_run

MODELS = Path(__file__).resolve().parents[1] / "models"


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
        "explore.hold_longest=0",
        "explore.hold_exponent=-1",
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


def test_the_fast_preset_is_the_default_and_adds_its_track_settings_under_the_overrides():
    farm = build_config(overrides=["env.track=farm"])
    assert farm.preset == "fast" and farm.obs_shape == (36, 68) and farm.run.num_envs == 8
    assert farm.env.finish_is_terminal and farm.learner.replay_ratio == 2
    assert farm.learner.gamma == 0.9 and farm.run.total_steps == 800_000
    assert (farm.learner.lr_decay_start, farm.learner.lr_decay_steps) == (400_000, 400_000)
    for track, sets in TRACK_SETTINGS["fast"].items():
        cfg = build_config("fast", [f"env.track={track}"])
        assert cfg == farm.with_overrides([f"env.track={track}", *sets]), track
    mountain = build_config("fast", ["env.track=mountain"])
    assert mountain.learner.gamma == 0.97 and mountain.run.total_steps == 4_000_000
    assert (mountain.replay.seq_len, mountain.replay.burn_in, mountain.learner.n_step) == (16, 4, 5)
    assert mountain.model.frame_stack == 4
    assert (mountain.learner.lr_end, mountain.run.end_average) == (1e-5, 4)
    assert (mountain.run.eval_episodes, farm.run.eval_episodes) == (20, 5)
    assert (mountain.replay.capacity, farm.replay.capacity) == (300_000, 30_000)
    assert (farm.replay.seq_len, farm.learner.n_step, farm.model.frame_stack) == (8, 3, 1)
    raceway = build_config("fast", ["env.track=raceway"])
    assert raceway.learner.gamma == 0.97 and raceway.run.total_steps == 1_600_000
    assert (raceway.learner.lr_end, raceway.run.end_average) == (1e-5, 4)
    assert raceway.learner.advantage == mountain.learner.advantage == 0.9
    assert farm.learner.advantage == 0
    assert raceway.env.kwargs == mountain.env.kwargs == "offroad_cost=0.02"
    # what the user gives wins over the track's settings, whatever the order on the line
    mine = build_config("fast", ["learner.gamma=0.95", "env.track=mountain", "run.total_steps=9"])
    assert mine.learner.gamma == 0.95 and mine.run.total_steps == 9
    assert mine.learner.lr_decay_start == 1_600_000  # not given: the track's
    # the settings are for the simulator's tracks, not for another env that takes a track name
    other = build_config("fast", ["env.kind=mk64", "env.track=mountain"])
    assert other.learner.gamma == 0.9 and other.run.total_steps == 800_000
    # other presets have none
    assert build_config("cpu", ["env.track=mountain"]).learner.gamma == 0.9


def test_a_new_run_without_a_preset_records_the_fast_preset_and_its_track_settings(tmp_path):
    start = new_run(track="mountain", run_dir=tmp_path / "run")
    start.close()
    recorded = RunStore.open(tmp_path / "run").config
    assert recorded == start.cfg and recorded.preset == "fast"
    assert recorded.env.track == "mountain" and recorded.learner.gamma == 0.97


# The shipped DRQNs that came from one command, and that command's options (models/README.md).
# Their runs were started before their settings were the preset's (as --preset cpu with the fast
# preset's values given by --set, or as a sweep's --arm); the test holds the preset to them.
ONE_COMMAND_MODELS = {
    "drqn-farm.h5": ["env.track=farm", "run.seed=2"],
    "drqn-fine-farm.h5": ["env.track=farm", "run.seed=0", "env.action_set=fine"],
    "drqn-mountain.h5": ["env.track=mountain", "run.seed=31"],
    # trained before mountain's track settings took sequences of 16, 5-step returns, 4M env
    # steps, four stacked frames, a step size falling to 1e-5, the mean of the last four, 20
    # evaluation races, a replay of 300k frames, the off-road cost and advantage learning
    "drqn-fine-mountain.h5": [
        "env.track=mountain",
        "run.seed=2",
        "env.action_set=fine",
        "replay.seq_len=8",
        "learner.n_step=3",
        "run.total_steps=2400000",
        "model.frame_stack=1",
        "learner.lr_end=5e-5",
        "run.end_average=0",
        "run.eval_episodes=5",
        "replay.capacity=30000",
        "env.kwargs=",
        "learner.advantage=0",
    ],
    # trained before raceway's settings took a step size falling to 1e-5, the off-road cost,
    # the mean of the last four and advantage learning; its mean was exported after the run
    # (kartrl runs export --average 4)
    "drqn-fine-raceway.h5": [
        "env.track=raceway",
        "run.seed=2",
        "env.action_set=fine",
        "learner.lr_end=5e-5",
        "env.kwargs=",
        "run.end_average=0",
        "learner.advantage=0",
    ],
    "drqn-raceway.h5": ["env.track=raceway", "run.seed=36"],
}


@pytest.mark.parametrize("name", sorted(ONE_COMMAND_MODELS))
def test_the_shipped_one_command_model_is_what_kartrl_train_builds_today(name):
    shipped = load_checkpoint(MODELS / name).config.to_dict()
    today = build_config(overrides=ONE_COMMAND_MODELS[name]).to_dict()
    assert {**shipped, "preset": "fast"} == today


def test_the_default_preset_is_fast_on_the_simulator_and_cpu_on_other_envs(tmp_path):
    assert default_preset("kart") == DEFAULT_PRESET == "fast"
    assert {default_preset(kind) for kind in ("mk64", "carracing", "gym")} == {"cpu"}
    pytest.importorskip("Box2D")
    start = new_run(env="carracing", run_dir=tmp_path / "run")
    start.close()
    recorded = RunStore.open(tmp_path / "run").config
    assert recorded.preset == "cpu" and recorded.run.num_envs == 1
