"""Runs that survive anything: exact resume, SIGKILL mid-snapshot, bad files, old schemas."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.progress import Progress
from kartrl.runs import RunError, RunStore, load_checkpoint
from kartrl.runs.summary import summarize_run
from kartrl.train import train

runner = CliRunner()
TOTAL = 120  # tiny episodes are 50 steps: checkpoints at 60 fall mid-episode


def tiny(total=TOTAL, every=60):
    return build_config("tiny", [f"run.total_steps={total}", f"run.checkpoint_every={every}"])


def folder_digest(path):
    """Names, sizes and contents of every file below ``path``."""
    out = {}
    for root, _, files in os.walk(path):
        for name in files:
            p = os.path.join(root, name)
            with open(p, "rb") as f:
                out[os.path.relpath(p, path)] = hashlib.sha256(f.read()).hexdigest()
    return out


def assert_same_run(a_dir, b_dir, a_result, b_result):
    a, b = RunStore.open(a_dir), RunStore.open(b_dir)
    for table in ("episodes", "updates"):
        ta, tb = a.read_table(table), b.read_table(table)
        for column in ("step", "reward" if table == "episodes" else "loss"):
            assert np.array_equal(ta[column], tb[column]), (table, column)
    sa, sb = a_result.learner.online.state_dict(), b_result.learner.online.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    """The reference: TOTAL steps without interruption."""
    path = tmp_path_factory.mktemp("straight") / "run"
    cfg = tiny()
    result = train(cfg, make_env_factory(cfg), run=RunStore.create(path, cfg))
    return path, result


def test_a_resumed_run_lets_go_of_the_snapshot_it_loaded(tmp_path, straight_run):
    # the resume point holds the snapshot's arrays until the replay has them; kept, a resumed
    # run would hold its replay twice for as long as it trains
    path = tmp_path / "run"
    half = tiny(total=TOTAL // 2)
    train(half, make_env_factory(half), run=RunStore.create(path, half))
    store = RunStore.open(path)
    store.update_config(tiny())
    point = store.resume_point()
    assert point.replay_state["store/obs"].shape[0] == tiny().replay.capacity
    result = train(tiny(), make_env_factory(tiny()), run=store, resume=point)
    assert result.steps == TOTAL and point.replay_state is None
    assert_same_run(straight_run[0], path, straight_run[1], result)


def test_half_then_resume_equals_straight(tmp_path, straight_run):
    path = tmp_path / "run"
    half = tiny(total=TOTAL // 2)
    train(half, make_env_factory(half), run=RunStore.create(path, half))
    store = RunStore.open(path)
    store.update_config(tiny())  # --steps 240 on resume
    result = train(tiny(), make_env_factory(tiny()), run=store, resume=True)
    assert result.steps == TOTAL
    assert_same_run(straight_run[0], path, straight_run[1], result)


def test_half_then_resume_equals_straight_with_held_random_actions(tmp_path):
    # εz-greedy: the checkpoint at 60 falls inside an episode, and at these rates inside holds
    hold = ["explore.hold_longest=20", "explore.hold_exponent=0"]
    cfg, half = tiny().with_overrides(hold), tiny(total=TOTAL // 2).with_overrides(hold)
    straight = train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "a", cfg))
    train(half, make_env_factory(half), run=RunStore.create(tmp_path / "b", half))
    store = RunStore.open(tmp_path / "b")
    assert any(store.resume_point().checkpoint.actor["hold_left"])
    store.update_config(cfg)
    result = train(cfg, make_env_factory(cfg), run=store, resume=True)
    assert_same_run(tmp_path / "a", tmp_path / "b", straight, result)


def test_sigkill_while_writing_a_snapshot_resumes_from_the_last_complete_one(
    tmp_path, straight_run
):
    path = tmp_path / "run"
    script = tmp_path / "child.py"
    script.write_text(
        textwrap.dedent(f"""
        import os, signal, sys
        import h5py
        from kartrl.config import build_config
        from kartrl.runs import RunStore
        from kartrl.envs.factory import make_env_factory
        from kartrl.train import train

        create = h5py.Group.create_dataset

        def create_then_die(self, name, *args, **kwargs):
            ds = create(self, name, *args, **kwargs)
            if self.file.filename.endswith("replay_00000060.h5.tmp") and name == "store/obs":
                self.file.flush()
                os.kill(os.getpid(), signal.SIGKILL)  # half-written snapshot
            return ds

        h5py.Group.create_dataset = create_then_die
        cfg = build_config("tiny", ["run.total_steps={TOTAL}", "run.checkpoint_every=30"])
        train(cfg, make_env_factory(cfg), run=RunStore.create(sys.argv[1], cfg))
    """)
    )
    child = subprocess.run([sys.executable, str(script), str(path)], capture_output=True)
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()
    assert (path / "snapshots" / "replay_00000060.h5.tmp").exists()  # the cut-off write
    assert not (path / "snapshots" / "replay_00000060.h5").exists()
    assert (path / "checkpoints" / "latest").read_text().strip() == "step_00000030.h5"
    store = RunStore.open(path)
    ckpt = store.resume_point().checkpoint
    assert ckpt.step == 30
    result = train(tiny(), make_env_factory(tiny()), run=store, resume=True)
    assert result.steps == TOTAL
    assert not (path / "snapshots" / "replay_00000060.h5.tmp").exists()
    assert_same_run(straight_run[0], path, straight_run[1], result)


def test_cli_resume_continues_and_keeps_total(tmp_path):
    path = tmp_path / "run"
    args = ["train", "--preset", "tiny", "--steps", "60", "--checkpoint-every", "30",
            "--run-dir", str(path)]  # fmt: skip
    assert runner.invoke(app, args).exit_code == 0
    result = runner.invoke(app, ["train", "--resume", str(path), "--steps", "90"])
    assert result.exit_code == 0, result.output
    assert "resumed from step_00000060.h5" in result.output
    assert summarize_run(path)["total_steps"] == 90
    assert load_checkpoint(path).step == 90
    bad = runner.invoke(app, ["train", "--resume", str(path), "--preset", "cpu"])
    assert bad.exit_code == 2 and "only --steps" in bad.output


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    good = tmp_path_factory.mktemp("good") / "run"
    cfg = tiny(total=60, every=60)
    train(cfg, make_env_factory(cfg), run=RunStore.create(good, cfg))
    return good


def _make_bad_files(tmp_path, good):
    ckpt = good / "checkpoints" / "step_00000060.h5"
    data = ckpt.read_bytes()
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(4000))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("weights", data=np.zeros(3))
    return {"truncated": truncated, "garbage": garbage, "foreign": foreign}


def test_bad_files_give_one_line_and_exit_2_and_change_nothing(tmp_path, good_run):
    bad = _make_bad_files(tmp_path, good_run)
    for kind, path in bad.items():
        run = tmp_path / f"run-{kind}"
        (run / "checkpoints").mkdir(parents=True)
        (run / "run.h5").write_bytes(path.read_bytes())
        (run / "checkpoints" / "step_00000060.h5").write_bytes(path.read_bytes())
        (run / "checkpoints" / "latest").write_text("step_00000060.h5\n")
        before = folder_digest(run)
        for args in (["race", "--checkpoint", str(path)], ["race", "--checkpoint", str(run)],
                     ["train", "--resume", str(run)], ["runs", "show", str(run)]):  # fmt: skip
            result = runner.invoke(app, args)
            assert result.exit_code == 2, (kind, args, result.output)
            lines = result.output.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error:"), (kind, args, lines)
        assert folder_digest(run) == before, kind


def test_older_and_newer_schema_versions(tmp_path, good_run):
    good = tmp_path / "copy"
    shutil.copytree(good_run, good)
    ckpt = good / "checkpoints" / "step_00000060.h5"
    with h5py.File(ckpt, "a") as f:  # what kartrl 0.1.0 wrote before resume existed
        f.attrs["schema_version"] = 1
        del f.attrs["actor"], f.attrs["replay_snapshot"]
        del f["actor"]
        f.move("learner/online", "model")  # version 1-2 kept the learner's parts at the top
        f.move("learner/target", "target")
        f.move("learner/optimizer", "optimizer")
        f.attrs["counters"] = f["learner"].attrs["counters"]
        del f["learner"]
    assert load_checkpoint(ckpt).schema_version == 1  # still races
    assert runner.invoke(app, ["race", "--checkpoint", str(good), "--episodes", "1"]).exit_code == 0
    result = runner.invoke(app, ["train", "--resume", str(good)])  # a finished run: no-op
    assert result.exit_code == 0 and "nothing to do" in result.output
    result = runner.invoke(app, ["train", "--resume", str(good), "--steps", "120"])
    assert result.exit_code == 2 and "schema version 1" in result.output
    with h5py.File(ckpt, "a") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(RunError, match="schema version 99 is not readable"):
        load_checkpoint(ckpt)
    with h5py.File(good / "run.h5", "a") as f:
        f.attrs["schema_version"] = 99
    result = runner.invoke(app, ["runs", "show", str(good)])
    assert result.exit_code == 2 and "run schema version 99" in result.output


class ReadsLiveRun(Progress):
    """Reads the run folder while training is writing it."""

    def __init__(self, path):
        self.path, self.seen = path, []

    def episode(self, row):
        self.seen.append(summarize_run(self.path)["episodes"])


def test_live_run_is_readable_while_training_writes(tmp_path):
    path = tmp_path / "run"
    cfg = tiny(total=150, every=50)
    store = RunStore.create(path, cfg, flush_every=0.0)
    reader = ReadsLiveRun(path)
    train(cfg, make_env_factory(cfg), run=store, progress=reader)
    assert len(reader.seen) >= 3 and reader.seen == sorted(reader.seen)
    result = runner.invoke(app, ["runs", "list", str(tmp_path), "--json"])
    assert result.exit_code == 0
    (row,) = json.loads(result.output)
    assert row["episodes"] == 3 and row["latest_checkpoint"] == "step_00000150.h5"


def test_runs_list_finds_a_sweeps_runs_below_their_arms(tmp_path, good_run):
    """``kartrl sweep`` lays runs out as ``FOLDER/ARM/seed-N``: all are listed, by that path."""
    sweep = tmp_path / "sweep"
    for name in ("a=1/seed-0", "a=1/seed-1", "a=2/seed-0", "plain"):
        shutil.copytree(good_run, sweep / name)
    (sweep / "a=2" / "notes").mkdir()
    result = runner.invoke(app, ["runs", "list", str(sweep), "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)
    found = sorted(Path(row["run"]).relative_to(sweep).as_posix() for row in rows)
    assert found == ["a=1/seed-0", "a=1/seed-1", "a=2/seed-0", "plain"]
    table = runner.invoke(app, ["runs", "list", str(sweep)], env={"COLUMNS": "200"})
    assert table.exit_code == 0 and "a=1/seed-1" in table.output and "a=2/seed-0" in table.output


def test_two_writers_of_one_run_lose_no_rows(tmp_path, good_run):
    """Training and a ``kartrl eval`` of the same run both append to run.h5."""
    run = tmp_path / "run"
    shutil.copytree(good_run, run)
    before = len(RunStore.open(run).read_table("evaluations")["step"])
    script = tmp_path / "writer.py"
    script.write_text(
        textwrap.dedent("""
        import sys
        from kartrl.runs import RunStore
        store = RunStore.open(sys.argv[1])
        for i in range(25):
            store.append_evaluation({"step": int(sys.argv[2]) * 1000 + i, "episodes": 1})
    """)
    )
    writers = [subprocess.Popen([sys.executable, str(script), str(run), str(k)]) for k in (1, 2)]
    assert [w.wait() for w in writers] == [0, 0]
    steps = RunStore.open(run).read_table("evaluations")["step"]
    assert len(steps) == before + 50


def test_resume_with_evaluations_keeps_the_table_and_the_best_pointer(tmp_path):
    evals = ["run.eval_episodes=3"]

    def cfg(total):
        return build_config("tiny", [f"run.total_steps={total}", "run.checkpoint_every=40",
                                     *evals])  # fmt: skip

    straight = tmp_path / "straight"
    train(cfg(160), make_env_factory(cfg(160)), run=RunStore.create(straight, cfg(160)))
    resumed = tmp_path / "resumed"
    train(cfg(80), make_env_factory(cfg(80)), run=RunStore.create(resumed, cfg(80)))
    store = RunStore.open(resumed)
    store.update_config(cfg(160))
    train(cfg(160), make_env_factory(cfg(160)), run=store, resume=True)
    a, b = RunStore.open(straight), RunStore.open(resumed)
    ta, tb = a.read_table("evaluations"), b.read_table("evaluations")
    assert list(ta["step"]) == [40, 80, 120, 160]
    for column in ta:
        if column != "wall_time":
            assert np.array_equal(ta[column], tb[column], equal_nan=True), column
    assert a.best_checkpoint().name == b.best_checkpoint().name
