"""``kartrl sweep`` and ``kartrl runs compare`` through typer's CliRunner: a tiny sweep of
2 arms x 2 seeds, stopped by a Ctrl-C and resumed, then compared as JSON, CSV, a table and a
plot."""

from __future__ import annotations

import csv
import io
import json
import os
import signal

import pytest
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.cli.sweep import _Lines
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore
from kartrl.sweep import SweepSpec, plan_sweep, read_plan, run_state
from kartrl.train import train

runner = CliRunner()

SETS = ["run.total_steps=200", "run.checkpoint_every=100", "run.eval_episodes=1"]
OPTIONS = ["--track", "farm", "--preset", "tiny", "--grid", "model.head=plain,dueling",
           "--seeds", "0,1", *(a for s in SETS for a in ("--set", s))]  # fmt: skip
SPEC = """track = "farm"
preset = "tiny"
seeds = [0, 1]
set = ["run.total_steps=200", "run.checkpoint_every=100", "run.eval_episodes=1"]

[grid]
"model.head" = ["plain", "dueling"]
"""


def lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep folder, built through the CLI: stopped once two runs ran, then resumed.

    Before it starts, ``head=dueling/seed-0`` was cut off after its checkpoint at step 100 and
    ``head=dueling/seed-1`` before its first checkpoint. The first ``kartrl sweep`` gets a
    SIGINT (sent to the sweep's process alone: its children, not in a terminal, get none and
    finish) once both plain runs are running; the second, ``kartrl sweep DIR`` with no options,
    goes on with the recorded plan."""
    folder = tmp_path_factory.mktemp("study") / "heads"
    plan = plan_sweep(SweepSpec("farm", "tiny", {"model.head": ["plain", "dueling"]}, [0, 1],
                                list(SETS)))  # fmt: skip
    _, _, dueling0, dueling1 = plan.runs
    cfg = plan.config(dueling0)
    calls = iter(range(1000))
    train(cfg, make_env_factory(cfg), run=RunStore.create(folder / dueling0.name, cfg),
          stop=lambda: next(calls) >= 99)  # fmt: skip
    RunStore.create(folder / dueling1.name, plan.config(dueling1))
    assert [run_state(folder / r.name) for r in plan.runs] == ["new", "new", "partial", "empty"]

    fired = []

    def ctrl_c_once_both_run(self, **fields):
        if fields["running"] >= 2 and not fired:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)  # the sweep's handler takes it

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_Lines, "status", ctrl_c_once_both_run)
        first = runner.invoke(app, ["sweep", str(folder), *OPTIONS, "--parallel", "2"])
    between = [run_state(folder / r.name) for r in plan.runs]
    second = runner.invoke(app, ["sweep", str(folder), "--parallel", "2"])
    return folder, plan, first, between, second


def test_sweep_stopped_then_resumed_through_the_cli(swept):
    folder, plan, first, between, second = swept
    plain0, plain1, dueling0, dueling1 = (r.name for r in plan.runs)
    assert first.exit_code == 0, first.output
    out = first.output
    assert "Ctrl-C: no new runs; waiting for 2 run(s) to save and exit" in out
    for name in (plain0, plain1):
        assert f"{name}: started (log {folder / 'logs' / name}.log)" in out
        assert f"{name}: finished (200 steps)" in out
    assert f"{dueling0}: resumed" not in out and f"{dueling1}: resumed" not in out
    assert "4 runs: 2 started, 2 pending; 2 complete" in out
    assert f"go on: kartrl sweep {folder} --parallel 2 (" in out  # K is not in the plan
    assert between == ["complete", "complete", "partial", "empty"]

    assert second.exit_code == 0, second.output
    out = second.output
    assert f"{dueling0}: resumed (log" in out
    assert f"{dueling1}: resumed (it had no checkpoint yet: it starts again from step 0)" in out
    assert "4 runs: 2 skipped, 2 resumed; 4 complete" in out
    assert f"compare the arms: kartrl runs compare {folder}" in out
    assert all(run_state(folder / r.name) == "complete" for r in plan.runs)
    assert read_plan(folder)["grid"] == {"model.head": ["plain", "dueling"]}
    log = (folder / "logs" / f"{dueling1}.log").read_text()
    assert "--resume" in log and "nothing to do" not in log


def test_a_finished_sweep_run_again_skips_every_run(swept, tmp_path):
    folder = swept[0]
    again = runner.invoke(app, ["sweep", str(folder), *OPTIONS])
    assert again.exit_code == 0, again.output
    assert "4 runs: 4 skipped; 4 complete" in again.output and "go on" not in again.output
    spec = tmp_path / "heads.toml"
    spec.write_text(SPEC)
    from_file = runner.invoke(app, ["sweep", str(folder), "--spec", str(spec)])
    assert from_file.exit_code == 0, from_file.output
    assert "4 runs: 4 skipped; 4 complete" in from_file.output


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--grid", "model.nope=1,2"], "unknown config field"),
        (["--grid", "run.seed=1,2"], "--seeds"),
        (["--grid", "model.head"], "key=value1"),
        (["--set", "learner.gamma=2"], "gamma"),
        (["--seeds", "0,0"], "each seed once"),
        (["--track", "moon"], "unknown track"),
        (["--preset", "huge"], "unknown preset"),
        (["--parallel", "0"], "at least one"),
        (["--spec", "no-such.toml"], "cannot read the spec file"),
        (["--arm", "batch_norm"], "key=value"),
        (["--arm", "head=paper", "--grid", "head=plain,dueling"], "both in an arm and in the grid"),
        (["--arm", "base", "--arm", "n_step=1"], "same config"),  # the tiny preset's n_step
    ],
)
def test_bad_sweep_input_is_one_line_and_exit_2(args, match, tmp_path):
    result = runner.invoke(app, ["sweep", str(tmp_path / "s"), "--preset", "tiny", *args])
    assert result.exit_code == 2, result.output
    assert len(lines(result.output)) == 1 and "error:" in result.output, result.output
    assert match in result.output and "Traceback" not in result.output
    assert not (tmp_path / "s").exists()


def test_another_plan_on_a_sweep_folder_is_refused(swept):
    folder = swept[0]
    result = runner.invoke(app, ["sweep", str(folder), *OPTIONS, "--seeds", "5"])
    assert result.exit_code == 2 and len(lines(result.output)) == 1
    assert "holds another sweep" in result.output


def test_runs_compare_json(swept):
    folder = swept[0]
    result = runner.invoke(app, ["runs", "compare", str(folder), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)  # stdout holds the JSON alone
    assert [(a["arm"], a["seeds"], a["n"], a["complete"]) for a in data["arms"]] == [
        ("head=plain", [0, 1], 2, 2), ("head=dueling", [0, 1], 2, 2)]  # fmt: skip
    assert len(data["runs"]) == 4 and data["confidence"] == 0.95
    for arm in data["arms"]:
        assert arm["total_steps"] == 200 and arm["auc_n"] == 2
        assert arm["steps_to_first_finish_censored"] == 2 - arm["reached"]


def test_runs_compare_csv_and_plot(swept, tmp_path):
    folder = swept[0]
    png = tmp_path / "arms.png"
    result = runner.invoke(app, ["runs", "compare", str(folder), "--csv", "--plot", str(png)])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO(result.stdout)))  # stdout holds the CSV alone
    assert [(r["arm"], r["seeds"], r["n"]) for r in rows] == [
        ("head=plain", "0 1", "2"), ("head=dueling", "0 1", "2")]  # fmt: skip
    assert f"curves: {png}" in result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_runs_compare_table(swept):
    folder = swept[0]
    result = runner.invoke(app, ["runs", "compare", str(folder / "head=plain"),
                                 str(folder / "head=dueling" / "seed-1")])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "arms compared" in result.output
    assert "head=plain" in result.output and "head=dueling" in result.output


def test_bad_compare_input_is_one_line_and_exit_2(tmp_path):
    for args in (["--json", "--csv", str(tmp_path)], [str(tmp_path / "nowhere")], [str(tmp_path)]):
        result = runner.invoke(app, ["runs", "compare", *args])
        assert result.exit_code == 2, result.output
        assert len(lines(result.output)) == 1 and "error:" in result.output, result.output
