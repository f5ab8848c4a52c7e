"""``kartrl.sweep``: planning, the recorded plan, run states, and a real sweep stopped part-way
and resumed (tiny preset, ``python -m kartrl train`` children)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.progress import RecordingProgress
from kartrl.runs import RunStore
from kartrl.runs.atomic import atomic_h5
from kartrl.runs.compare import compare_runs
from kartrl.runs.lock import RunLock
from kartrl.runs.schema import CHECKPOINT_KIND, SCHEMA_VERSION
from kartrl.sweep import (
    SweepLock,
    SweepSpec,
    build_spec,
    load_spec,
    parse_arm,
    parse_grid,
    parse_seeds,
    plan_sweep,
    read_plan,
    run_state,
    run_sweep,
    spec_of_plan,
)
from kartrl.train import train

SETS = ["run.total_steps=200", "run.checkpoint_every=100", "run.eval_episodes=1"]


def tiny_spec(**kw) -> SweepSpec:
    args = {"track": "farm", "preset": "tiny", "grid": {"model.head": ["plain", "dueling"]},
            "seeds": [0, 1], "overrides": list(SETS)}  # fmt: skip
    return SweepSpec(**{**args, **kw})


# --- planning -----------------------------------------------------------------------------------
def test_plan_names_arms_and_runs_in_order():
    plan = plan_sweep(tiny_spec(grid={"head": ["plain", "dueling"], "train.lr": ["1e-3"]}))
    assert [a.name for a in plan.arms] == ["head=plain,lr=0.001", "head=dueling,lr=0.001"]
    assert [r.name for r in plan.runs] == [
        "head=plain,lr=0.001/seed-0", "head=plain,lr=0.001/seed-1",
        "head=dueling,lr=0.001/seed-0", "head=dueling,lr=0.001/seed-1",
    ]  # fmt: skip
    # the old name train.lr is an alias of learner.lr: the plan says the new one
    assert plan.grid == {"model.head": ["plain", "dueling"], "learner.lr": ["0.001"]}
    run = plan.runs[1]
    cfg = plan.config(run)
    assert (cfg.model.head, cfg.learner.lr, cfg.run.seed, cfg.run.total_steps) == (
        "plain", 0.001, 1, 200)  # fmt: skip
    cmd = plan.new_command(run, __import__("pathlib").Path("S"), "PY")
    assert cmd[:14] == ["PY", "-m", "kartrl", "train", "--track", "farm", "--preset", "tiny",
                        "--seed", "1", "--run-dir", "S/head=plain,lr=0.001/seed-1", "--set",
                        "run.total_steps=200"]  # fmt: skip
    assert cmd[-4:] == ["--set", "model.head=plain", "--set", "learner.lr=0.001"]
    assert [a.name for a in plan_sweep(tiny_spec(grid={})).arms] == ["base"]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"grid": {"train.lr": ["1e-3", "0.001"]}}, "same arm twice"),
        ({"grid": {"train.seed": ["1", "2"]}}, "--seeds"),
        ({"grid": {"run.seed": ["1", "2"]}}, "--seeds"),
        ({"grid": {"seed": ["1", "2"]}}, "--seeds"),
        ({"overrides": ["env.track=raceway"]}, "--track"),
        ({"grid": {"model.nope": ["1"]}}, "unknown config field"),
        ({"grid": {"model.head": ["fancy"]}}, "model.head"),
        ({"track": "nowhere"}, "unknown track"),
        ({"preset": "huge"}, "unknown preset"),
        ({"seeds": [0, 0]}, "each seed once"),
    ],
)
def test_bad_plans_are_refused_before_anything_runs(change, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        run_sweep(tiny_spec(**change), tmp_path / "sweep")
    assert not (tmp_path / "sweep").exists()


def test_spec_file_and_options(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(
        'track = "farm"\npreset = "tiny"\nseeds = [0, 1, 2]\nset = ["run.total_steps=200"]\n\n'
        '[grid]\n"model.head" = ["paper", "plain"]\n"learner.lr" = [2.5e-4, 1e-4]\n'
    )
    spec = load_spec(path)
    assert spec.seeds == [0, 1, 2] and spec.overrides == ["run.total_steps=200"]
    assert spec.arms == []
    assert list(spec.grid) == ["model.head", "learner.lr"]
    assert len(plan_sweep(spec).runs) == 2 * 2 * 3
    merged = build_spec(path, seeds="4,5", grid=["learner.lr=1e-3"],
                        overrides=["learner.gamma=0.5"])  # fmt: skip
    assert merged.seeds == [4, 5] and merged.grid["learner.lr"] == ["1e-3"]
    assert merged.grid["model.head"] == ["paper", "plain"]
    assert merged.overrides == ["run.total_steps=200", "learner.gamma=0.5"]
    assert parse_grid(["model.head=paper, plain"]) == {"model.head": ["paper", "plain"]}
    assert parse_seeds("0,1,2") == [0, 1, 2]
    bad = tmp_path / "bad.toml"
    bad.write_text('tracks = "farm"\n')
    with pytest.raises(ValueError, match="unknown entries"):
        load_spec(bad)
    with pytest.raises(ValueError, match="key=value1"):
        parse_grid(["model.head"])


def test_listed_arms_beside_a_control_crossed_with_the_grid():
    """One change at a time beside a control (the departures ablation): each ``--arm`` is one
    arm, named by its own fields, the control ``base``; a grid crosses every listed arm."""
    assert parse_arm("base") == {}
    assert parse_arm("recurrent=false, frame_stack=2") == {"recurrent": "false",
                                                           "frame_stack": "2"}  # fmt: skip
    # a comma starts another field only where key= follows: tuple values keep theirs
    assert parse_arm("channels=8,16,16,32,lstm_hidden=8") == {"channels": "8,16,16,32",
                                                              "lstm_hidden": "8"}  # fmt: skip
    for bad, match in (("batch_norm", "key=value"), ("n_step=1,n_step=3", "twice"),
                       ("n_step=", "key=value")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            parse_arm(bad)

    arms = ["base", "model.batch_norm=false", "n_step=3", "channels=8,16,16,32,lstm_hidden=8"]
    spec = build_spec(None, "farm", "tiny", seeds="0,1", overrides=SETS, arms=arms)
    plan = plan_sweep(spec)
    assert [a.name for a in plan.arms] == [
        "base", "batch_norm=false", "n_step=3", "channels=8-16-16-32,lstm_hidden=8"]  # fmt: skip
    assert plan.arms[0].sets == () and len(plan.runs) == 4 * 2
    assert plan.arms[3].sets == ("model.channels=8,16,16,32", "model.lstm_hidden=8")
    cfg = plan.config(plan.runs[5])  # n_step=3/seed-1
    assert (cfg.learner.n_step, cfg.run.seed, cfg.model.batch_norm) == (3, 1, True)  # tiny's
    recorded = plan.to_json()
    assert recorded["grid"] == {} and recorded["listed_arms"] == [
        {}, {"model.batch_norm": "false"}, {"learner.n_step": "3"},
        {"model.channels": "8,16,16,32", "model.lstm_hidden": "8"}]  # fmt: skip
    assert plan_sweep(spec_of_plan(recorded)).to_json() == recorded  # `kartrl sweep DIR` again
    assert "listed_arms" not in plan_sweep(tiny_spec()).to_json()  # grid sweeps read as before

    crossed = plan_sweep(build_spec(None, "farm", "tiny", grid=["lr=1e-3,2e-3"], overrides=SETS,
                                    arms=["base", "n_step=3"]))  # fmt: skip
    assert [a.name for a in crossed.arms] == [
        "lr=0.001", "lr=0.002", "n_step=3,lr=0.001", "n_step=3,lr=0.002"]  # fmt: skip
    assert crossed.grid == {"learner.lr": ["0.001", "0.002"]}
    bad = [
        (["base", "base"], "same arm twice"),
        (["lr=1e-3", "learner.lr=0.001"], "same arm twice"),  # read as the config reads them
        (["head=plain,model.head=paper"], "twice"),
        (["seed=3"], "--seeds"),
        (["model.nope=1"], "unknown config field"),
        (["base", "n_step=1"], "arms base and n_step=1 make the same config"),  # tiny's n_step
    ]
    for arms, match in bad:
        with pytest.raises(ValueError, match=match):
            plan_sweep(tiny_spec(arms=[parse_arm(a) for a in arms], grid={}))
    with pytest.raises(ValueError, match="both in an arm and in the grid"):
        plan_sweep(tiny_spec(arms=[{"head": "paper"}]))


def test_spec_file_lists_arms_as_tables(tmp_path):
    path = tmp_path / "departures.toml"
    path.write_text(
        'preset = "tiny"\nset = ["run.total_steps=200"]\n\n[[arm]]\n\n[[arm]]\n'
        '"model.batch_norm" = false\n\n[[arm]]\n"model.channels" = [8, 16, 16, 32]\n'
        '"lstm_hidden" = 8\n'
    )
    spec = load_spec(path)
    assert spec.arms == [{}, {"model.batch_norm": False},
                         {"model.channels": [8, 16, 16, 32], "lstm_hidden": 8}]  # fmt: skip
    plan = plan_sweep(build_spec(path, arms=["n_step=3"]))  # --arm adds to the file's
    assert [a.name for a in plan.arms] == [
        "base", "batch_norm=false", "channels=8-16-16-32,lstm_hidden=8", "n_step=3"]  # fmt: skip
    bad = tmp_path / "bad.toml"
    bad.write_text('arm = ["n_step=1"]\n')
    with pytest.raises(ValueError, match=r"\[\[arm\]\] table"):
        load_spec(bad)


def test_another_plan_is_refused_and_a_superset_accepted(tmp_path):
    folder = tmp_path / "sweep"
    spec = tiny_spec(seeds=[0])
    progress = RecordingProgress()
    result = run_sweep(spec, folder, python="/nonexistent/python", progress=progress)
    assert [r.action for r in result.runs] == ["failed", "failed"]  # no such interpreter
    assert read_plan(folder)["seeds"] == [0]
    with pytest.raises(ValueError, match="another sweep"):
        run_sweep(tiny_spec(seeds=[0], preset="cpu"), folder)
    with pytest.raises(ValueError, match="another sweep"):
        run_sweep(tiny_spec(seeds=[0], grid={"model.head": ["plain"]}), folder)
    progress = RecordingProgress()
    more = run_sweep(tiny_spec(seeds=[0, 1]), folder, python="/nonexistent/python",
                     progress=progress)  # fmt: skip
    assert any("extends the recorded sweep by 2 run(s)" in m for m in progress.messages)
    assert read_plan(folder)["seeds"] == [0, 1] and len(more.runs) == 4
    with SweepLock(folder), pytest.raises(ValueError, match="another sweep is running"):
        run_sweep(tiny_spec(seeds=[0, 1]), folder)


def checkpoint_header(run, cfg, step):
    """A checkpoint file with only its header: enough for ``RunStore.progress``."""
    (run / "checkpoints").mkdir(exist_ok=True)
    with atomic_h5(run / "checkpoints" / f"step_{step:08d}.h5", CHECKPOINT_KIND,
                   SCHEMA_VERSION, cfg) as f:  # fmt: skip
        f.attrs["step"] = step
    (run / "checkpoints" / "latest").write_text(f"step_{step:08d}.h5\n")


def test_replays_that_do_not_fit_at_once_are_refused_before_a_run_starts(tmp_path, monkeypatch):
    import kartrl.sweep.runner as runner
    from kartrl.replay.buffer import replay_bytes

    cfg = build_config("tiny", SETS)
    one = replay_bytes(cfg.replay, cfg.obs_shape, cfg.model.lstm_hidden)
    monkeypatch.setattr(runner, "available_memory", lambda: int(1.5 * one))
    folder = tmp_path / "sweep"
    refused = r"2 run\(s\) at a time need [\d.]+ MiB .*\(--parallel N\)"
    with pytest.raises(ValueError, match=refused):
        run_sweep(tiny_spec(seeds=[0]), folder, parallel=2)
    assert not any(p.is_dir() for p in folder.glob("*/seed-*"))  # nothing started
    # one at a time fits (the children, without the patch, check their own)
    result = run_sweep(tiny_spec(seeds=[0], grid={}), folder / "one", parallel=2)
    assert [r.action for r in result.runs] == ["started"] and result.complete


def test_run_states(tmp_path):
    cfg = build_config("tiny", ["run.total_steps=200"])
    assert run_state(tmp_path / "none") == "new"
    RunStore.create(tmp_path / "empty", cfg)
    assert run_state(tmp_path / "empty") == "empty"
    for name, step in (("partial", 100), ("complete", 200)):
        RunStore.create(tmp_path / name, cfg)
        checkpoint_header(tmp_path / name, cfg, step)
        assert run_state(tmp_path / name) == name
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "run.h5").write_bytes(b"not hdf5")
    assert run_state(tmp_path / "foreign") == "unreadable"


def test_a_failing_child_is_reported_with_its_log(tmp_path):
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` program")
    result = run_sweep(tiny_spec(grid={}, seeds=[3]), tmp_path / "s", python=false)
    (run,) = result.runs
    assert (run.action, run.returncode, run.complete) == ("failed", 1, False)
    assert run.log == tmp_path / "s" / "logs" / "base" / "seed-3.log" and run.log.is_file()
    assert "--seed 3" in run.log.read_text() and "exit status 1" in run.note


def test_a_run_another_trainer_holds_fails_in_one_line(tmp_path):
    """One writer per run: the child refuses a run folder another process trains (its
    writer.lock), and the sweep says who holds it."""
    spec = tiny_spec(grid={}, seeds=[0])
    plan = plan_sweep(spec)
    run = tmp_path / "s" / plan.runs[0].name
    RunStore.create(run, plan.config(plan.runs[0]))  # no checkpoint yet: it would be resumed
    with RunLock(run):
        result = run_sweep(spec, tmp_path / "s", progress=RecordingProgress())
    (outcome,) = result.runs
    assert (outcome.action, outcome.returncode) == ("failed", 2)
    assert f"is being trained by pid {os.getpid()}" in outcome.note
    assert run_state(run) == "empty"


# --- a real sweep ---------------------------------------------------------------------------
class CtrlCWhenBothRun(RecordingProgress):
    """Raises KeyboardInterrupt in the sweep's thread, as a Ctrl-C without the sweep's handler
    does, once two children run. The sweep sends the children nothing, and these are not in a
    terminal: they get no SIGINT and finish."""

    fired = False

    def status(self, **fields):
        super().status(**fields)
        if fields["running"] >= 2 and not self.fired:
            self.fired = True
            raise KeyboardInterrupt


def test_sweep_stopped_part_way_then_resumed(tmp_path):
    folder = tmp_path / "sweep"
    spec = tiny_spec()
    plan = plan_sweep(spec)
    plain0, plain1, dueling0, dueling1 = plan.runs
    # dueling/seed-0 was cut off after its checkpoint at step 100 ...
    cfg = plan.config(dueling0)
    calls = iter(range(1000))
    cut = train(cfg, make_env_factory(cfg), run=RunStore.create(folder / dueling0.name, cfg),
                stop=lambda: next(calls) >= 99)  # fmt: skip
    assert cut.steps == 100 and run_state(folder / dueling0.name) == "partial"
    # ... and dueling/seed-1 before its first checkpoint: `kartrl train --resume` starts it
    # again from step 0
    RunStore.create(folder / dueling1.name, plan.config(dueling1))
    assert run_state(folder / dueling1.name) == "empty"

    progress = CtrlCWhenBothRun()
    first = run_sweep(spec, folder, parallel=2, progress=progress)
    assert first.stopped
    assert [(r.name, r.action, r.complete) for r in first.runs] == [
        (plain0.name, "started", True),
        (plain1.name, "started", True),
        (dueling0.name, "pending", False),
        (dueling1.name, "pending", False),
    ]
    assert any("Ctrl-C" in m for m in progress.messages)
    assert run_state(folder / dueling1.name) == "empty"  # left as it was, not removed

    progress = RecordingProgress()
    second = run_sweep(spec, folder, parallel=2, progress=progress)
    assert not second.stopped and second.complete and not second.failed
    assert [r.action for r in second.runs] == ["skipped", "skipped", "resumed", "resumed"]
    assert "starts again from step 0" in second.runs[3].note
    assert any(f"{dueling1.name}: resumed (it had no checkpoint yet" in m
               for m in progress.messages)  # fmt: skip
    for run in second.runs:
        assert run_state(run.path) == "complete" and (run.steps, run.total_steps) == (200, 200)
    for run in (dueling0, dueling1):
        assert "--resume" in (folder / "logs" / f"{run.name}.log").read_text()
    resumed = RunStore.open(folder / dueling0.name).read_table("episodes")["step"]
    assert resumed.max() <= 200 and np.all(np.diff(resumed) > 0)

    again = run_sweep(spec, folder, parallel=2)
    assert [r.action for r in again.runs] == ["skipped"] * 4

    cmp = compare_runs([folder])
    assert [(a.name, a.seeds) for a in cmp.arms] == [("head=plain", [0, 1]),
                                                     ("head=dueling", [0, 1])]  # fmt: skip
    assert all(r.complete and list(r.eval_steps) == [100, 200] for r in cmp.runs)
    assert json.loads(json.dumps(cmp.to_dict()))["arms"][0]["n"] == 2


def test_a_stop_flag_asks_the_children_to_save_and_stop(tmp_path):
    folder = tmp_path / "sweep"
    spec = tiny_spec(
        grid={}, seeds=[0], overrides=["run.total_steps=100000", "run.checkpoint_every=100"]
    )
    run = folder / "base" / "seed-0"
    result = run_sweep(spec, folder, stop=lambda: (run / "checkpoints" / "latest").is_file(),
                       progress=RecordingProgress())  # fmt: skip
    (outcome,) = result.runs
    assert result.stopped and outcome.action == "started" and not outcome.complete
    assert outcome.returncode == 0 and "a rerun resumes it" in outcome.note
    assert run_state(run) == "partial"
    assert RunStore.open(run).latest_checkpoint().name < "step_00100000.h5"


CTRL_C_DRIVER = """
import json, sys
from kartrl.sweep import SweepSpec, run_sweep
sets = ["run.total_steps=100000", "run.checkpoint_every=100"]
spec = SweepSpec("farm", "tiny", {}, [0], sets)
result = run_sweep(spec, sys.argv[1])
print(json.dumps([[r.action, r.complete, r.returncode, r.note] for r in result.runs]
                 + [result.stopped]))
"""


def test_ctrl_c_in_the_terminal_stops_the_sweep_and_its_children_save(tmp_path):
    """A Ctrl-C reaches the whole foreground process group: the sweep and its child."""
    folder = tmp_path / "sweep"
    latest = folder / "base" / "seed-0" / "checkpoints" / "latest"
    sweep = subprocess.Popen([sys.executable, "-c", CTRL_C_DRIVER, str(folder)],
                             stdout=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not latest.is_file():  # the child's own SIGINT handler is in place by now
            assert sweep.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        os.killpg(sweep.pid, signal.SIGINT)
        out, _ = sweep.communicate(timeout=60)
    finally:
        if sweep.poll() is None:
            os.killpg(sweep.pid, signal.SIGKILL)
    assert sweep.returncode == 0
    (action, complete, rc, note), stopped = json.loads(out.strip().splitlines()[-1])
    assert (action, complete, rc, stopped) == ("started", False, 0, True)
    assert "a rerun resumes it" in note
    assert run_state(folder / "base" / "seed-0") == "partial"


def test_python_dash_m_kartrl_is_the_cli():
    out = subprocess.run([sys.executable, "-m", "kartrl", "--version"], capture_output=True,
                         text=True, check=True)  # fmt: skip
    assert out.stdout.startswith("kartrl ")
