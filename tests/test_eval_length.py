"""``benchmarks/eval_length.py``: the loop's end rule replayed with more evaluation races."""

from __future__ import annotations

import argparse

import pytest
from run_files import load_benchmark

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore, load_checkpoint
from kartrl.train import train
from kartrl.train.validation import greedy_evaluation

eval_length = load_benchmark("eval_length")


def test_races_from_seed_e_on_are_the_rest_of_a_longer_evaluation(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=100", "run.checkpoint_every=100"])
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "r", cfg))
    model = load_checkpoint(RunStore.open(tmp_path / "r").checkpoints()[-1]).model
    env = make_env_factory(cfg)()
    whole = greedy_evaluation(model, env, 4, 1000, 0)
    first = greedy_evaluation(model, env, 2, 1000, 0)
    rest = greedy_evaluation(model, env, 2, 1002, 0)
    env.close()
    joined = eval_length.join(eval_length.figures(first), eval_length.figures(rest))
    assert (joined["finished"], joined["races"]) == (4 - whole["dnf"], 4)
    assert joined["reward"] == pytest.approx(whole["reward_mean"])


def test_the_pick_is_the_loops_rule_the_first_of_equals_and_the_mean_only_above():
    raced = lambda finished, reward: {"finished": finished, "races": 5, "reward": reward}  # noqa: E731
    checkpoints = {"a.h5": raced(4, 9.0), "b.h5": raced(5, 1.0), "c.h5": raced(5, 1.0)}
    assert eval_length.pick(checkpoints, None) == "b.h5"  # more races first; the earlier of two
    assert eval_length.pick(checkpoints, raced(5, 1.0)) == "b.h5"  # a tie keeps the checkpoint
    assert eval_length.pick(checkpoints, raced(5, 1.5)) == eval_length.MEAN
    assert eval_length.pick(checkpoints, raced(4, 99.0)) == "b.h5"


def test_replayed_with_the_runs_own_races_it_picks_what_the_loop_picked(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=300", "run.checkpoint_every=100",
                                "run.eval_episodes=2", "run.end_average=2"])  # fmt: skip
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "r", cfg))
    store = RunStore.open(tmp_path / "r")
    unraced = {"finished": 0, "mean_race_time": None}
    report = {"run": "r", "track": cfg.env.track,
              "tail_average": {"checkpoint": "mean of 2", **unraced},
              "final": {"checkpoint": "step_00000300.h5", **unraced}}  # fmt: skip
    run = eval_length.replay(tmp_path / "r", report, episodes=(2, 3, 5), last=2, races=1)
    loop = store.best_checkpoint().name  # what RunKeeper.end named
    short = run["picks"]["2"]
    assert short["model"] == (eval_length.MEAN if loop.startswith("mean_last_") else loop)
    assert [p["evaluation"]["races"] for p in run["picks"].values()] == [2, 3, 5]
    for p in run["picks"].values():  # raced from seeds 0-9 here where the report had not
        assert {"finished", "mean_race_time"} <= set(p) and p["finished"] in (0, 1)
    with pytest.raises(ValueError, match="raced 2 already"):
        eval_length.replay(tmp_path / "r", report, episodes=(1, 3), last=2, races=1)
    with pytest.raises(ValueError, match="raced 2 already"):
        eval_length.replay(tmp_path / "r", report, episodes=2, last=2, races=1)
    rows = eval_length.summary([run], races=1)
    assert [n for n, *_ in rows] == [2, 3, 5]


def test_several_lengths_take_the_first_n_of_the_same_races(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=200", "run.checkpoint_every=100",
                                "run.eval_episodes=1", "run.end_average=2"])  # fmt: skip
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "r", cfg))
    report = {"run": "r", "track": cfg.env.track, "tail_average": {"checkpoint": "mean of 2"}}
    both = eval_length.replay(tmp_path / "r", report, episodes=(2, 4), last=2, races=1)
    alone = eval_length.replay(tmp_path / "r", report, episodes=4, last=2, races=1)
    two_parts, one = both["picks"]["4"], alone["picks"]["4"]  # races 1-3 raced in two parts
    assert two_parts["model"] == one["model"] and two_parts["finished"] == one["finished"]
    assert two_parts["evaluation"] == pytest.approx(one["evaluation"])
    assert both["picks"]["2"]["evaluation"]["races"] == 2


def test_lengths_parse_from_a_comma_list():
    assert eval_length.episode_lengths("10,20") == (10, 20)
    with pytest.raises(argparse.ArgumentTypeError):
        eval_length.episode_lengths("10,x")
