"""The mean of a run's last checkpoints: the core averaging, `kartrl runs export --average`, and
benchmarks/recipe_report.py's column for it."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from run_files import load_benchmark, tiny_config
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunError, RunStore, average_checkpoints, load_checkpoint, mean_weights
from kartrl.train import train

runner = CliRunner()


@pytest.fixture(scope="module")
def three_checkpoints(tmp_path_factory):
    run = tmp_path_factory.mktemp("avg") / "run"
    cfg = tiny_config(300, 100)
    train(cfg, make_env_factory(cfg), run=RunStore.create(run, cfg))
    paths = RunStore.open(run).checkpoints()
    assert [load_checkpoint(p).step for p in paths] == [100, 200, 300]
    return run


def test_the_average_checkpoint_holds_the_mean_weights_and_the_last_ones_step(
    three_checkpoints, tmp_path
):
    paths = RunStore.open(three_checkpoints).checkpoints()[-2:]
    a, b = (load_checkpoint(p) for p in paths)
    out = average_checkpoints(paths, tmp_path / "mean.h5")
    mean = load_checkpoint(out)
    assert mean.step == b.step == 300 and mean.config == b.config
    assert mean.optimizer_state is None and mean.actor is None
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert any(not torch.equal(sa[k], sb[k]) for k in sa)  # the two checkpoints differ
    for key, value in mean.model.state_dict().items():
        if value.is_floating_point():
            torch.testing.assert_close(value, (sa[key] + sb[key]) / 2)
            torch.testing.assert_close(mean.target_state[key], value)


def test_checkpoints_of_different_networks_are_not_averaged(three_checkpoints, tmp_path):
    other = build_config("tiny", ["model.lstm_hidden=8", "run.total_steps=100",
                                  "run.checkpoint_every=100"])  # fmt: skip
    train(other, make_env_factory(other), run=RunStore.create(tmp_path / "other", other))
    ckpts = [load_checkpoint(three_checkpoints), load_checkpoint(tmp_path / "other")]
    with pytest.raises(RunError, match="different networks"):
        mean_weights(ckpts)
    with pytest.raises(RunError, match="no checkpoints"):
        mean_weights([])


def test_runs_export_average_ships_the_mean_of_the_last_k(three_checkpoints, tmp_path):
    out = tmp_path / "models" / "drqn-farm.h5"
    result = runner.invoke(app, ["runs", "export", str(three_checkpoints), "--out", str(out),
                                 "--average", "2", "--races", "1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    log = json.loads(out.with_suffix(".log.json").read_text())
    assert log["averaged_from"] == ["step_00000200.h5", "step_00000300.h5"]
    assert log["checkpoint"] == "mean of step_00000200.h5, step_00000300.h5"
    assert log["step"] == 300 and log["evaluation"]["episodes"] == 1
    assert log["evaluation"]["checkpoint"] == log["checkpoint"]
    paths = RunStore.open(three_checkpoints).checkpoints()[-2:]
    expect = mean_weights([load_checkpoint(p) for p in paths])
    for key, value in load_checkpoint(out).model.state_dict().items():
        torch.testing.assert_close(value, expect[key])
    result = runner.invoke(app, ["race", "--checkpoint", str(out), "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--average", "4"], "fewer than the 4 to average"),
        (["--average", "2", "--checkpoint", "x.h5"], "not both"),
    ],
)
def test_runs_export_average_refuses_in_one_line_and_writes_nothing(
    three_checkpoints, tmp_path, extra, message
):
    out = tmp_path / "m.h5"
    result = runner.invoke(app, ["runs", "export", str(three_checkpoints), "--out", str(out),
                                 "--races", "0", *extra])  # fmt: skip
    assert result.exit_code == 2, result.output
    assert message in result.output and len(result.output.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_recipe_report_races_the_tail_average(three_checkpoints):
    recipe_report = load_benchmark("recipe_report")
    row = recipe_report.report(three_checkpoints, races=1, scan=False, average=3)
    tail = row["tail_average"]
    assert tail["averaged_from"] == ["step_00000100.h5", "step_00000200.h5", "step_00000300.h5"]
    assert tail["checkpoint"] == "mean of 3" and tail["step"] == 300
    assert 0 <= tail["finished"] <= 1
    assert recipe_report.report(three_checkpoints, races=1, scan=False)["tail_average"] is None
    assert row["model"] is None  # a run without evaluations has no checkpoints/best


def test_recipe_report_races_the_runs_model_that_checkpoints_best_names(
    three_checkpoints, tmp_path
):
    recipe_report = load_benchmark("recipe_report")
    run = tmp_path / "run"
    shutil.copytree(three_checkpoints, run)
    store = RunStore.open(run)
    mean = average_checkpoints(store.checkpoints()[-2:], store.checkpoint_dir / "mean_last_2.h5")
    store.set_best(mean)  # as the loop's end does with run.end_average=2
    model = recipe_report.report(run, races=1, scan=False)["model"]
    assert model["checkpoint"] == "mean_last_2.h5" and model["step"] == 300
    assert 0 <= model["finished"] <= 1


def test_a_new_run_starts_from_the_average(three_checkpoints, tmp_path):
    mean = average_checkpoints(RunStore.open(three_checkpoints).checkpoints(), tmp_path / "m.h5")
    run = tmp_path / "warm"
    result = runner.invoke(app, ["train", "--preset", "tiny", "--steps", "60", "--run-dir",
                                 str(run), "--init-from", str(mean)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert RunStore.open(run).config.run.init_from == str(mean)


@pytest.fixture
def counted_report(monkeypatch):
    """benchmarks/recipe_report.py with its races counted: ``(module, names of raced files)``."""
    recipe_report = load_benchmark("recipe_report")
    raced = []
    race_checkpoint = recipe_report.race_checkpoint

    def counted(path, *args):
        raced.append(path.name)
        return race_checkpoint(path, *args)

    monkeypatch.setattr(recipe_report, "race_checkpoint", counted)
    return recipe_report, raced


def test_recipe_report_races_each_of_the_last_checkpoints(three_checkpoints, counted_report):
    recipe_report, raced = counted_report
    row = recipe_report.report(three_checkpoints, races=2, scan=False, last=2)
    last = row["last"]
    names = [r["checkpoint"] for r in last["checkpoints"]]
    assert names == ["step_00000200.h5", "step_00000300.h5"]
    assert last["checkpoints"][-1] == row["final"]
    assert sorted(raced) == sorted(set(raced))  # none raced twice (the final is one of them)
    assert last["races"] == 4
    assert last["finished"] == sum(r["finished"] for r in last["checkpoints"])
    assert last["holding"] == sum(r["finished"] == 2 for r in last["checkpoints"])
    assert recipe_report.report(three_checkpoints, races=1, scan=False)["last"] is None


def test_recipe_report_races_the_checkpoints_of_a_step_range(three_checkpoints, counted_report):
    recipe_report, raced = counted_report
    row = recipe_report.report(three_checkpoints, races=2, scan=False, last=1, steps=(100, 250))
    middle = row["steps_range"]
    assert [r["checkpoint"] for r in middle["checkpoints"]] == ["step_00000100.h5",
                                                              "step_00000200.h5"]  # fmt: skip
    assert (middle["from_step"], middle["to_step"], middle["races"]) == (100, 250, 4)
    assert middle["holding"] == sum(r["finished"] == 2 for r in middle["checkpoints"])
    assert sorted(raced) == sorted(set(raced))  # the best, the final and the range: once each
    assert recipe_report.report(three_checkpoints, races=1, scan=False)["steps_range"] is None


@pytest.mark.parametrize(
    "text, steps",
    [("1.7M-2.4M", (1_700_000, 2_400_000)), ("400k-800K", (400_000, 800_000)),
     ("100-100", (100, 100)), (" 0-2.5m ", (0, 2_500_000))],
)  # fmt: skip
def test_step_ranges_are_read_with_k_and_m(text, steps):
    assert load_benchmark("recipe_report").parse_step_range(text) == steps


@pytest.mark.parametrize(
    "text", ["2.4M-1.7M", "1.7M", "1M-2M-3M", "a-2M", "1.5-3", "-1M-2M", "M-1M"]
)
def test_a_step_range_that_is_not_one_is_refused(text):
    with pytest.raises(ValueError, match="--steps"):
        load_benchmark("recipe_report").parse_step_range(text)


def test_a_checkpoint_holds_at_nine_in_ten():
    holds = load_benchmark("recipe_report").holds
    assert holds({"finished": 9}, 10) and not holds({"finished": 8}, 10)
    assert holds({"finished": 1}, 1) and not holds({"finished": 0}, 1)


def _report_row(run, track, seed, best, final, mean):
    """One run's row of a recipe_report.py JSON: (finished, race time) for each of its models."""
    model = lambda step, f: {"step": step, "finished": f[0], "mean_race_time": f[1]}  # noqa: E731
    return {"run": run, "track": track, "seed": seed, "steps": 400,
            "best": model(200, best), "final": model(400, final),
            "tail_average": model(400, mean)}  # fmt: skip


def test_model_choice_pools_reports_run_by_run_and_counts_a_repeated_run_once(tmp_path):
    model_choice = load_benchmark("model_choice")
    a = [_report_row("a/seed-0", "farm", 0, (10, 80.0), (0, None), (9, 82.0)),
         _report_row("a/seed-1", "farm", 1, (10, 81.0), (10, 84.0), (10, 83.0)),
         {"run": "a/seed-2", "track": "farm", "seed": 2, "tail_average": None}]  # fmt: skip
    again = a[1] | {"run": "a-again/seed-1"}  # the same figures: a rerun that repeated it
    b = [_report_row("b/seed-0", "mountain", 0, (7, 140.0), (9, 150.0), (8, 145.0)), again]
    (tmp_path / "a-recipe.json").write_text(json.dumps(a))
    (tmp_path / "b-recipe.json").write_text(json.dumps(b))
    out = tmp_path / "choice.json"
    result = model_choice.main([str(tmp_path / "a-recipe.json"), str(tmp_path / "b-recipe.json"),
                                "--json", str(out)])  # fmt: skip
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    assert [r["run"] for r in result["runs"]] == ["a/seed-0", "a/seed-1", "b/seed-0"]
    assert result["repeats"] == ["b-recipe: a-again/seed-1 repeats a-recipe: a/seed-1"]
    every = result["groups"]["all"]
    counts = {m: (f["hold"], f["finished"]) for m, f in every["models"].items()}
    assert counts == {"best": (2, 27), "final": (2, 19), "tail_average": (2, 27)}
    low, high = every["models"]["final"]["share_ci"]
    assert low <= 19 / 30 <= high and low < high
    mean_vs_final = every["pairs"]["tail_average - final"]
    assert (mean_vs_final["more"], mean_vs_final["same"], mean_vs_final["fewer"]) == (1, 1, 1)
    assert mean_vs_final["mean"] == round((9 - 0 + 10 - 10 + 8 - 9) / 3, 2)
    # both hold only in a/seed-1 (b/seed-0's mean finishes 8 of 10): 83 s against 84 s
    assert (mean_vs_final["both_hold"], mean_vs_final["time_diff"]) == (1, -1.0)
    assert result["groups"]["farm"]["models"]["best"]["share_ci"] == [1.0, 1.0]
    assert set(result["groups"]) == {"all", "farm", "mountain"}


def test_model_choice_refuses_reports_without_the_mean_of_the_last_checkpoints(tmp_path):
    report = tmp_path / "old-recipe.json"
    report.write_text(json.dumps([{"run": "r", "track": "farm", "seed": 0}]))
    with pytest.raises(SystemExit) as exit_info:
        load_benchmark("model_choice").main([str(report)])
    assert exit_info.value.code == 2
    report.write_text("[{")  # cut short
    with pytest.raises(SystemExit) as exit_info:
        load_benchmark("model_choice").main([str(report)])
    assert exit_info.value.code == 2


def test_model_choice_counts_two_runs_that_never_drove_as_two(tmp_path):
    model_choice = load_benchmark("model_choice")
    nothing = (0, None)
    base = _report_row("base/seed-6", "raceway", 6, nothing, nothing, nothing)
    other = base | {"run": "per_env=true/seed-6"}  # another arm, also without a driver
    driven = _report_row("a/seed-1", "farm", 1, (10, 81.0), (10, 84.0), (10, 83.0))
    late = driven | {"run": "a/seed-1", "first_finish_step": 300}
    (tmp_path / "a-recipe.json").write_text(json.dumps([base, driven]))
    (tmp_path / "b-recipe.json").write_text(json.dumps([other, late]))
    result = model_choice.main([str(tmp_path / "a-recipe.json"), str(tmp_path / "b-recipe.json")])
    # neither pair repeats: all-nought figures say nothing, and the first finish differs
    assert result["repeats"] == []
    assert len(result["runs"]) == 4
