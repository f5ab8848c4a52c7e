"""``kartrl.runs.compare``: per-arm statistics over seeds, from run folders with known numbers."""

from __future__ import annotations

import csv
import io
import json
import math

import h5py
import pytest
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import LEGACY, Config, build_config
from kartrl.runs import RunStore
from kartrl.runs.atomic import atomic_h5
from kartrl.runs.compare import (
    SEED_KEY,
    bootstrap_ci,
    compare_runs,
    estimate,
    markdown_table,
    run_metrics,
)
from kartrl.runs.schema import CHECKPOINT_KIND, SCHEMA_VERSION
from kartrl.sweep import SweepSpec, plan_sweep
from kartrl.visualize.compare import plot_comparison

TOTAL = 1000
EVAL_STEPS = (250, 500, 750, 1000)


def make_run(path, cfg, first_finish=None, rates=(0, 0, 0, 0), times=(None,) * 4, episodes=8,
             landmarks=None):  # fmt: skip
    """A run folder with ``episodes`` training episodes every 125 steps (the one ending at
    ``first_finish`` and all after it finished), the loop's evaluations at EVAL_STEPS (with
    ``landmarks``' mean landmarks, or none recorded), a ``kartrl eval`` row that must be
    ignored, and a checkpoint at the budget (its header only: its step is what is read)."""
    with RunStore.create(path, cfg) as run:
        for i in range(episodes):
            step = (i + 1) * 125
            done = first_finish is not None and step >= first_finish
            run.append_episode({"step": step, "reward": 1.0, "length": 125, "finished": done,
                                "race_time": 50.0 if done else math.nan})  # fmt: skip
        for i, (step, rate, t) in enumerate(zip(EVAL_STEPS, rates, times, strict=True)):
            row = {"step": step, "episodes": cfg.run.eval_episodes, "epsilon": 0.0,
                   "seed": cfg.run.eval_seed, "finish_rate": rate, "dnf": 0, "reward_mean": 0.0,
                   "race_time_mean": math.nan if t is None else t}  # fmt: skip
            if landmarks is not None:
                row["landmarks_mean"] = landmarks[i]
            run.append_evaluation(row)
        # a `kartrl eval` row at the last step: other episodes and seed, all finished
        run.append_evaluation({"step": TOTAL, "episodes": 10, "epsilon": 0.0, "seed": 0,
                               "finish_rate": 1.0, "race_time_mean": 1.0,
                               "landmarks_mean": 99.0})  # fmt: skip
    ckpt = path / "checkpoints"
    ckpt.mkdir()
    with atomic_h5(ckpt / f"step_{TOTAL:08d}.h5", CHECKPOINT_KIND, SCHEMA_VERSION, cfg) as f:
        f.attrs["step"] = TOTAL
    (ckpt / "latest").write_text(f"step_{TOTAL:08d}.h5\n")
    return path


def cfg_for(head, seed, lr=None):
    sets = [f"run.total_steps={TOTAL}", "run.eval_episodes=4", f"model.head={head}",
            f"run.seed={seed}"]  # fmt: skip
    if lr is not None:
        sets.append(f"learner.lr={lr}")
    return build_config("tiny", sets)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Plain: 3 seeds, one never finishes a race. Dueling: 2 seeds with equal numbers. One run
    with another lr alone in its arm. Folder names say nothing about the arms."""
    root = tmp_path_factory.mktemp("runs")
    make_run(root / "a", cfg_for("plain", 0), 300, (0, 0.25, 0.5, 1.0), (None, 60, 50, 40),
             landmarks=(2, 4, 6, 8))  # fmt: skip
    make_run(root / "b", cfg_for("plain", 1), 500, (0, 0, 0.5, 0.75), (None, None, 55, 42),
             landmarks=(0, 4, 4, 8))  # fmt: skip
    make_run(root / "c", cfg_for("plain", 2), None, (0, 0, 0, 0), landmarks=(1, 1, 1, 1))
    make_run(root / "d", cfg_for("dueling", 0), 250, (0.5, 0.5, 1, 1), (70, 60, 50, 45))
    make_run(root / "e", cfg_for("dueling", 1), 250, (0.5, 0.5, 1, 1), (70, 60, 50, 45))
    make_run(root / "f", cfg_for("plain", 0, lr=1e-3), 750, (0, 0, 0.25, 0.25), (None,) * 3 + (48,))
    return root


def test_run_metrics_are_the_known_numbers(runs):
    a = run_metrics(runs / "a")
    assert (a.seed, a.total_steps, a.steps, a.complete) == (0, TOTAL, TOTAL, True)
    assert (a.first_finish_step, a.first_finish_episode, a.reached) == (375, 3, True)
    # trapezoid from (0, 0): 250 * (0 + 0.125 + 0.375 + 0.75) / 1000
    assert a.auc == pytest.approx(0.3125)
    # the `kartrl eval` row at the last step (finish rate 1, time 1 s) is not the loop's
    assert (a.final_finish_rate, a.final_race_time) == (1.0, 40.0)
    c = run_metrics(runs / "c")
    assert not c.reached and c.first_finish_step is None
    assert (c.steps_to_first_finish, c.episodes_to_first_finish) == (TOTAL, 8)  # censored
    assert c.auc == 0.0 and c.final_finish_rate == 0.0
    assert c.final_race_time is None  # no finished race: no value, not 0


def test_landmarks_show_progress_where_no_race_finished(runs):
    # 250 * ((0 + 2) + (2 + 4) + (4 + 6) + (6 + 8)) / 2 / 1000; the `kartrl eval` row's 99 is
    # not the loop's
    assert run_metrics(runs / "a").landmark_auc == pytest.approx(4.0)
    c = run_metrics(runs / "c")
    assert c.auc == 0.0 and c.landmark_auc == pytest.approx(0.875)  # no finish, some progress
    assert run_metrics(runs / "d").landmark_auc is None  # none recorded: no value, not 0
    arm = {a.name: a for a in compare_runs([runs]).arms}["head=plain,lr=0.00025"]
    marks = arm.estimates["landmark_auc"]
    assert marks.n == 3 and marks.mean == pytest.approx((4.0 + 3.0 + 0.875) / 3)
    assert list(arm.curve("landmarks").mean) == pytest.approx([1, 3, 11 / 3, 17 / 3])
    row = arm.row()
    saved = {k: v for k, v in row.items() if not k.startswith("landmark_auc")}  # an old --json
    assert markdown_table([row]).count("2.6 [") == 1
    assert markdown_table([saved]).count("—") == markdown_table([row]).count("—") + 1


def test_arms_are_grouped_by_config_less_the_seed(runs):
    cmp = compare_runs([runs])
    names = [a.name for a in cmp.arms]
    assert sorted(names) == sorted([
        "head=plain,lr=0.00025",
        "head=dueling,lr=0.00025",
        "head=plain,lr=0.001",
    ])  # fmt: skip
    by = {a.name: a for a in cmp.arms}
    assert by["head=plain,lr=0.00025"].seeds == [0, 1, 2]
    assert by["head=dueling,lr=0.00025"].seeds == [0, 1]
    assert by["head=plain,lr=0.001"].seeds == [0]
    assert not any("not complete" in n for n in cmp.notes)


def test_a_run_without_a_finish_counts_as_such_not_as_zero(runs):
    arm = {a.name: a for a in compare_runs([runs]).arms}["head=plain,lr=0.00025"]
    assert (arm.n, arm.reached) == (3, 2)
    steps = arm.estimates["steps_to_first_finish"]
    # first finishes at 375 and 500, the third censored at its budget of 1000 (not 0, not left
    # out): the mean is a lower bound
    assert steps.mean == pytest.approx((375 + 500 + 1000) / 3)
    assert steps.censored == 1 and steps.n == 3
    episodes = arm.estimates["episodes_to_first_finish"]
    assert episodes.mean == pytest.approx((3 + 4 + 8) / 3) and episodes.censored == 1
    race = arm.estimates["final_race_time"]
    assert race.n == 2 and race.mean == pytest.approx(41.0)  # over the two that finished
    row = arm.row()
    assert row["reached"] == 2 and row["steps_to_first_finish_censored"] == 1
    table_text = _render(compare_runs([runs]).table())
    assert "2/3" in table_text and "≥ 625" in table_text


def test_intervals_contain_the_mean_and_small_arms_do_not_crash(runs):
    cmp = compare_runs([runs])
    for arm in cmp.arms:
        for name, e in arm.estimates.items():
            if e.n >= 2:
                assert e.low <= e.mean <= e.high, (arm.name, name, e)
            elif e.n == 1:
                assert e.mean is not None and e.low is None and e.high is None
    equal = {a.name: a for a in cmp.arms}["head=dueling,lr=0.00025"]
    auc = equal.estimates["auc"]
    assert auc.low == auc.mean == auc.high  # both seeds alike: a zero-width interval
    assert bootstrap_ci([1.0]) is None and bootstrap_ci([]) is None
    assert bootstrap_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    low, high = bootstrap_ci([1.0, 2.0, 3.0, 4.0])
    assert 1.0 <= low < 2.5 < high <= 4.0
    assert estimate([]).mean is None


def test_csv_and_json_carry_the_same_numbers(runs):
    cmp = compare_runs([runs])
    rows = json.loads(json.dumps(cmp.arm_rows()))
    parsed = list(csv.DictReader(io.StringIO(cmp.to_csv())))
    assert len(rows) == len(parsed) == 3
    for j, c in zip(rows, parsed, strict=True):
        assert list(j) == list(c)
        for key, value in j.items():
            if isinstance(value, list):
                assert c[key] == " ".join(map(str, value))
            elif value is None:
                assert c[key] == ""
            elif isinstance(value, bool):
                assert c[key] == str(value)
            elif isinstance(value, (int, float)):
                assert float(c[key]) == value, key
            else:
                assert c[key] == value
    whole = json.loads(json.dumps(cmp.to_dict()))
    assert whole["arms"] == rows and len(whole["runs"]) == 6


def test_the_plot_is_written(runs, tmp_path):
    path = plot_comparison(compare_runs([runs]), tmp_path / "plots" / "arms.png")
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_curves_leave_out_race_times_of_no_finished_race(runs):
    arm = {a.name: a for a in compare_runs([runs]).arms}["head=plain,lr=0.00025"]
    rate = arm.curve("finish_rate")
    assert list(rate.steps) == list(EVAL_STEPS) and list(rate.n) == [3, 3, 3, 3]
    assert rate.mean[-1] == pytest.approx((1.0 + 0.75 + 0.0) / 3)
    time = arm.curve("race_time")
    assert list(time.n) == [0, 1, 2, 2] and math.isnan(time.mean[0])
    assert time.mean[1] == 60 and math.isnan(time.low[1])  # one seed: no band
    assert time.mean[3] == pytest.approx(41.0)


def test_sweep_folders_give_the_arm_names(tmp_path):
    spec = SweepSpec(track="farm", preset="tiny", grid={"model.head": ["plain", "dueling"]},
                     seeds=[0, 1], overrides=[f"run.total_steps={TOTAL}",
                                              "run.eval_episodes=4"])  # fmt: skip
    plan = plan_sweep(spec)
    (tmp_path / "sweep.json").write_text(json.dumps(plan.to_json()))
    for i, run in enumerate(plan.runs[:3]):  # the last run is not started yet
        make_run(tmp_path / run.name, plan.config(run), 250 * (i + 1), (0, 0.5, 1, 1))
    cmp = compare_runs([tmp_path])
    assert [(a.name, a.seeds) for a in cmp.arms] == [("head=plain", [0, 1]),
                                                     ("head=dueling", [0])]  # fmt: skip
    assert any("head=dueling/seed-1: not started yet" in n for n in cmp.notes)
    # a run folder given alone still gets its sweep arm's name
    alone = compare_runs([tmp_path / "head=dueling" / "seed-0"])
    assert [a.name for a in alone.arms] == ["head=dueling"]


def test_sweeps_without_a_grid_are_named_by_their_overrides(tmp_path):
    """Input sizes go in pairs, so each is a sweep of its own with no grid (arm ``base``): the
    comparison names them by the fields in which they differ."""
    for h, w in ((36, 68), (24, 24)):
        spec = SweepSpec(track="farm", preset="tiny", seeds=[0], overrides=[
            f"env.obs_height={h}", f"env.obs_width={w}", f"run.total_steps={TOTAL}",
            "run.eval_episodes=4"])  # fmt: skip
        plan = plan_sweep(spec)
        folder = tmp_path / f"in{h}"
        folder.mkdir()
        (folder / "sweep.json").write_text(json.dumps(plan.to_json()))
        assert [r.name for r in plan.runs] == ["base/seed-0"]
        make_run(folder / plan.runs[0].name, plan.config(plan.runs[0]), 250, (0, 0.5, 1, 1))
    names = [a.name for a in compare_runs([tmp_path / "in36", tmp_path / "in24"]).arms]
    assert names == ["obs_height=36,obs_width=68", "obs_height=24,obs_width=24"]


def test_a_sweep_of_listed_arms_names_its_control_base(tmp_path):
    """One change at a time beside a control, in one sweep: the comparison takes the sweep's
    names, ``base`` for the control, not the fields the control has in common with nothing."""
    spec = SweepSpec(track="farm", preset="tiny", seeds=[0], overrides=[
        f"run.total_steps={TOTAL}", "run.eval_episodes=4"],
        arms=[{}, {"learner.n_step": 3}, {"env.reward_clip": 1}])  # fmt: skip
    plan = plan_sweep(spec)
    folder = tmp_path / "departures"
    folder.mkdir()
    (folder / "sweep.json").write_text(json.dumps(plan.to_json()))
    for run in plan.runs:
        make_run(folder / run.name, plan.config(run), 250, (0, 0.5, 1, 1))
    names = [a.name for a in compare_runs([folder]).arms]
    assert names == ["base", "n_step=3", "reward_clip=1.0"]


def test_config_access_takes_train_keys_as_aliases(tmp_path):
    """The seed key resolves through the config's aliases, and a run written with kartrl 0.1's
    ``train`` section (``train.seed``, ``train.total_steps``, ...) reads as today's layout."""
    assert Config.resolve_key(SEED_KEY) == Config.resolve_key("train.seed") == ("run", "seed")
    with pytest.raises(ValueError, match="unknown config"):
        Config.resolve_key("train.nope")
    make_run(tmp_path / "new", cfg_for("plain", 0), 250, (0, 0.5, 1, 1))
    old = make_run(tmp_path / "old", cfg_for("plain", 7), 500, (0, 0, 1, 1))
    layout = cfg_for("plain", 7).to_dict()
    layout["train"] = {}
    for name, where in LEGACY.items():  # move every moved field back into `train`
        section, field = where.split(".")
        layout["train"][name.partition(".")[2]] = layout[section].pop(field)
    assert layout["train"]["seed"] == 7 and "seed" not in layout["run"]
    with h5py.File(old / "run.h5", "r+") as f:
        f.attrs["config"] = json.dumps(layout)
    m = run_metrics(old)
    assert (m.seed, m.total_steps, m.first_finish_step, list(m.eval_steps)) == (
        7, TOTAL, 500, list(EVAL_STEPS))  # fmt: skip
    (arm,) = compare_runs([tmp_path]).arms  # the same config but for the seed: one arm
    assert arm.seeds == [0, 7]


def _render(table) -> str:
    from rich.console import Console

    console = Console(width=250, record=True)
    console.print(table)
    return console.export_text()


def test_runs_with_nothing_yet_are_left_out_with_a_note(tmp_path):
    from kartrl.runs import RunError

    RunStore.create(tmp_path / "fresh", cfg_for("plain", 0))
    with pytest.raises(RunError, match="no runs to compare"):
        compare_runs([tmp_path])
    make_run(tmp_path / "done", cfg_for("plain", 1), 250, (1, 1, 1, 1), (40, 40, 40, 40))
    cmp = compare_runs([tmp_path])
    assert [a.seeds for a in cmp.arms] == [[1]]
    assert any("fresh has no episodes" in n for n in cmp.notes)


def test_a_budget_cuts_longer_runs_and_joins_them_with_shorter_ones(runs, tmp_path):
    a = run_metrics(runs / "a", budget=500)
    assert (a.total_steps, a.steps, a.episodes, a.first_finish_step) == (500, 500, 4, 375)
    # evaluations at 250 and 500 only: 250 * (0 + 0.125) / 500
    assert a.auc == pytest.approx(0.0625)
    assert (a.final_finish_rate, a.final_race_time) == (0.25, 60.0)
    c = run_metrics(runs / "c", budget=500)
    assert (c.steps_to_first_finish, c.episodes_to_first_finish) == (500, 4)  # censored at it
    assert run_metrics(runs / "a", budget=5000).total_steps == TOTAL  # a shorter run keeps its own

    sets = ["run.total_steps=500", "run.eval_episodes=4", "model.head=plain", "run.seed=3"]
    short = make_run(tmp_path / "short", build_config("tiny", sets), 250, (0.5, 1.0, 1.0, 1.0))
    assert len(compare_runs([runs / "a", short]).arms) == 2  # the budgets differ
    (arm,) = compare_runs([runs / "a", short], budget=500).arms
    assert arm.seeds == [0, 3] and arm.row()["total_steps"] == 500
    assert arm.estimates["final_finish_rate"].mean == pytest.approx((0.25 + 1.0) / 2)


def test_the_cli_compares_at_a_budget(runs):
    out = CliRunner().invoke(app, ["runs", "compare", str(runs / "a"), "--steps", "500", "--json"])
    assert out.exit_code == 0, out.output
    (arm,) = json.loads(out.stdout)["arms"]
    assert arm["total_steps"] == 500 and arm["final_finish_rate_mean"] == 0.25
    bad = CliRunner().invoke(app, ["runs", "compare", str(runs / "a"), "--steps", "0"])
    assert bad.exit_code == 2 and len(bad.output.strip().splitlines()) == 1


def test_markdown_from_the_saved_json_is_the_table(runs, tmp_path):
    cmp = compare_runs([runs])
    saved = json.loads(json.dumps(cmp.to_dict()))  # as benchmarks/results/ keeps it
    text = markdown_table(saved["arms"])
    assert text == cmp.to_markdown()
    lines = text.splitlines()
    assert len(lines) == 2 + len(cmp.arms) and lines[0].startswith("| Arm | Seeds | Reached |")
    plain = next(line for line in lines if "plain,lr=0.00025" in line)
    assert "| 2/3 |" in plain and "≥ 625" in plain  # the censored mean, as in the rich table
    out = CliRunner().invoke(app, ["runs", "compare", str(runs), "--markdown"])
    assert out.exit_code == 0 and out.stdout == text
