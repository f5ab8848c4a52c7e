"""``benchmarks/end_rerace.py`` and ``end_window.py``: the loop's end pick made other ways, the
loop's top checkpoints re-raced on held-out seeds, or each ranked with its neighbours."""

from __future__ import annotations

import argparse
import json
import sys

import pytest
from run_files import load_benchmark

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore, load_checkpoint
from kartrl.train import train
from kartrl.train.validation import greedy_evaluation

end_rerace = load_benchmark("end_rerace")
end_window = load_benchmark("end_window")
MEAN = end_rerace.MEAN


def raced(finished, reward, races=5):
    return {"finished": finished, "races": races, "reward": reward}


def test_the_shortlist_is_the_top_k_in_rank_order_and_the_mean_after_its_equals():
    loop = {"a.h5": raced(4, 9.0), "b.h5": raced(5, 1.0), "c.h5": raced(5, 2.0),
            "d.h5": raced(5, 1.0)}  # fmt: skip
    assert end_rerace.shortlist(loop, raced(3, 0.0), 2) == ["c.h5", "b.h5", MEAN]
    assert end_rerace.shortlist(loop, raced(5, 1.0), 3) == ["c.h5", "b.h5", "d.h5", MEAN]
    assert end_rerace.shortlist(loop, raced(5, 1.5), 3) == ["c.h5", MEAN, "b.h5", "d.h5"]
    assert end_rerace.shortlist(loop, raced(5, 9.0), 1) == [MEAN, "c.h5"]


def test_the_pick_ranks_first_on_the_held_out_races_the_earlier_of_equals():
    order = ["c.h5", MEAN, "b.h5"]
    held = {"c.h5": raced(18, 5.0, 20), MEAN: raced(20, 1.0, 20), "b.h5": raced(20, 1.0, 20)}
    assert end_rerace.first(order, held) == MEAN
    held["b.h5"] = raced(20, 1.5, 20)
    assert end_rerace.first(order, held) == "b.h5"


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    """A tiny run with a report and an eval-length file beside it, as the study reads them."""
    root = tmp_path_factory.mktemp("rerace")
    cfg = build_config("tiny", ["run.total_steps=300", "run.checkpoint_every=100",
                                "run.eval_episodes=2", "run.end_average=2"])  # fmt: skip
    train(cfg, make_env_factory(cfg), run=RunStore.create(root / "r", cfg))
    final = {"checkpoint": "step_00000300.h5", "finished": 1, "mean_race_time": 9.5}
    report = [{"run": "r", "track": cfg.env.track, "final": final,
               "tail_average": {"checkpoint": "mean of 2", "finished": 0,
                                "mean_race_time": None}}]  # fmt: skip
    (root / "r-recipe.json").write_text(json.dumps(report))
    picks = {"2": {"model": "step_00000100.h5", "finished": 1, "mean_race_time": 8.0}}
    path = root / "el.json"
    path.write_text(json.dumps([{"report": "r-recipe", "run": "r", "track": cfg.env.track,
                                 "picks": picks}]))  # fmt: skip
    return root, path


def options(**kw):
    base = {"candidates": 2, "rerace": 3, "seed": 2000, "last": 2, "races": 1, "match": "*",
            "json": None}  # fmt: skip
    return argparse.Namespace(**{**base, **kw})


def test_a_run_is_shortlisted_reraced_from_the_held_out_seed_and_scored(replays):
    root, path = replays
    [run] = end_rerace.study([path], root, [], options())
    names = [c["model"] for c in run["shortlist"]]
    assert len(names) == 3 and MEAN in names  # two checkpoints and the mean
    assert all(c["held_out"]["races"] == 3 and c["evaluation"]["races"] == 2
               for c in run["shortlist"])  # fmt: skip
    pick = run["picks"][end_rerace.RERACE]
    assert pick["model"] in names and set(run["picks"]) == {"2", end_rerace.RERACE}
    assert pick["finished"] in (0, 1)  # from the report, the replay, or raced here
    chosen = next(c for c in run["shortlist"] if c["model"] == pick["model"])
    if pick["model"] != MEAN:  # the same races again: the held-out figures are reproducible
        store = RunStore.open(root / "r")
        model = load_checkpoint(store.checkpoint_dir / pick["model"]).model
        env = make_env_factory(store.config)()
        again = end_rerace.figures(greedy_evaluation(model, env, 3, 2000, 0))
        env.close()
        assert again == pytest.approx(chosen["held_out"])
    assert [row[0] for row in end_rerace.summary([run], races=1)] == ["2", end_rerace.RERACE]


def test_runs_already_in_the_json_are_kept_not_raced_again(replays, tmp_path, monkeypatch):
    root, path = replays
    out = tmp_path / "out.json"
    first = end_rerace.study([path], root, [], options(json=out))
    assert json.loads(out.read_text()) == first

    def no_racing(*a, **k):
        raise AssertionError("raced a run already done")

    monkeypatch.setattr(end_rerace, "replay", no_racing)
    assert end_rerace.study([path], root, first, options(json=out)) == first
    assert end_rerace.study([path], root, [], options(match="other*")) == []


def test_the_window_pick_pools_each_checkpoints_neighbours_and_the_mean_only_above():
    loop = {"a.h5": raced(5, 9.0), "b.h5": raced(2, 1.0), "c.h5": raced(5, 1.0),
            "d.h5": raced(5, 1.0), "e.h5": raced(4, 1.0)}  # fmt: skip
    # alone, a.h5 ranks first (5 of 5, the highest reward); with neighbours, c.h5 and d.h5
    # (12 and 14 of 15) beat a.h5 (7 of 10): d.h5, whose neighbours finish most
    assert end_window.window_pick(loop, raced(0, 0.0), 1) == "a.h5"
    assert end_window.window_pick(loop, raced(0, 0.0), 3) == "d.h5"
    assert end_window.window_pick(loop, raced(5, 1.0), 3) == "d.h5"  # a tie keeps the checkpoint
    assert end_window.window_pick(loop, raced(5, 1.5), 3) == MEAN
    even = {"a.h5": raced(5, 1.0), "b.h5": raced(5, 1.0), "c.h5": raced(5, 1.0)}
    assert end_window.window_pick(even, raced(0, 0.0), 5) == "a.h5"  # the earlier of equals


def test_the_window_replay_picks_scores_and_resumes(replays, tmp_path, monkeypatch, capsys):
    root, path = replays
    out = tmp_path / "window.json"
    argv = ["end_window.py", str(path), "--root", str(root), "--races", "1", "--last", "2",
            "--json", str(out)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    end_window.main()
    [run] = json.loads(out.read_text())
    pick = run["picks"][end_window.WINDOW]
    assert set(run["picks"]) == {"2", end_window.WINDOW} and pick["finished"] in (0, 1)
    assert run["mean"]["races"] == 2  # the mean's own loop races, E = 2
    assert pick["model"] == MEAN or (root / "r" / "checkpoints" / pick["model"]).exists()
    monkeypatch.setattr(end_window, "mean_evaluation", lambda *a: 1 / 0)  # resumed: no racing
    end_window.main()
    assert json.loads(out.read_text()) == [run]
    assert "1 runs | picked by" in capsys.readouterr().out
    monkeypatch.setattr(sys, "argv", [*argv, "--width", "2"])
    with pytest.raises(SystemExit):
        end_window.main()
