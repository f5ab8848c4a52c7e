"""Runs that survive crashes: exact resume at any stop, one writer per run, damaged pairs passed
over, a kill before the first checkpoint, a full disk. Real run folders, the real CLI, and real
``kill -9`` of trainer subprocesses."""

from __future__ import annotations

import errno
import json
import shutil

import h5py
import pytest
from run_files import (
    assert_same_runs,
    damage_btree,
    flip_bit,
    folder_digest,
    kill9,
    one_error_line,
    start_trainer,
    stopped_run,
    tiny_config,
    wait_for,
)
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore
from kartrl.runs.lock import RunLock
from kartrl.train import train

runner = CliRunner()
TINY = ["train", "--preset", "tiny", "--checkpoint-every", "200", "--seed", "11"]


def cli(*args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def resume(run, steps: int) -> str:
    return cli("train", "--resume", str(run), "--steps", str(steps))


# --- exact resume ---------------------------------------------------------------------------
def test_resumed_runs_equal_a_straight_run_bit_for_bit(tmp_path):
    """1,000 steps straight = 400 + 600 = 400 + 330 + 270. Tiny episodes are 50 steps, so the
    stop at 400 falls exactly on an episode end and the stop at 730 inside an episode."""
    straight, once, twice = tmp_path / "straight", tmp_path / "once", tmp_path / "twice"
    cli(*TINY, "--steps", "1000", "--run-dir", str(straight))

    cli(*TINY, "--steps", "400", "--run-dir", str(once))
    assert "resumed from step_00000400.h5" in resume(once, 1000)

    cli(*TINY, "--steps", "400", "--run-dir", str(twice))
    assert "resumed from step_00000400.h5" in resume(twice, 730)
    assert "resumed from step_00000730.h5" in resume(twice, 1000)

    ends = RunStore.open(straight).read_table("episodes")["step"].tolist()
    assert 400 in ends and 730 not in ends  # one stop on an episode end, one inside one
    with h5py.File(twice / "checkpoints" / "step_00000730.h5", "r") as f:
        actor = json.loads(f.attrs["actor"])
        assert actor["in_episode"] == [True] and actor["ep_length"] == [30]
    with h5py.File(twice / "checkpoints" / "step_00000400.h5", "r") as f:
        # at an episode end the env has already started the next one (SAME_STEP autoreset):
        # its state, with the random state that start was drawn from, is in the checkpoint
        actor = json.loads(f.attrs["actor"])
        assert actor["episode_start"] == [True] and actor["ep_length"] == [0]
        assert actor["env"][0] is not None
    for resumed in (once, twice):
        assert_same_runs(straight, resumed, step=1000)


# --- one writer per run ---------------------------------------------------------------------
def test_a_second_trainer_is_refused_and_a_killed_ones_lock_is_taken_over(tmp_path):
    run = tmp_path / "run"
    trainer = start_trainer("--preset", "tiny", "--steps", "1000000", "--checkpoint-every",
                            "100", "--run-dir", str(run))  # fmt: skip
    try:
        wait_for(lambda: (run / "checkpoints" / "latest").is_file(), trainer)
        before = (run / "run.h5").stat().st_mtime_ns, RunStore.open(run).config
        second = runner.invoke(app, ["train", "--resume", str(run)])
        assert second.exit_code == 2
        line = one_error_line(second.output)
        assert f"pid {trainer.pid}" in line and "one writer per run" in line
        assert RunStore.open(run).config == before[1]
        assert RunLock(run).holder()["pid"] == trainer.pid
    finally:
        kill9(trainer)
    done = RunStore.open(run).progress()
    assert done >= 100
    out = cli("train", "--resume", str(run), "--steps", str(done + 50))
    assert f"resumed from step_{done:08d}.h5" in out
    assert RunStore.open(run).progress() == done + 50
    assert RunLock(run).holder() == {}  # released at the end


def test_sigterm_saves_and_stops_like_ctrl_c(tmp_path):
    """A batch scheduler's SIGTERM: the trainer writes a checkpoint at the step it stopped at,
    exits 0 and the run resumes from there."""
    import signal

    run = tmp_path / "run"
    trainer = start_trainer("--preset", "tiny", "--steps", "1000000", "--checkpoint-every",
                            "100", "--run-dir", str(run))  # fmt: skip
    try:
        wait_for(lambda: (run / "checkpoints" / "latest").is_file(), trainer)
        trainer.send_signal(signal.SIGTERM)
        assert trainer.wait(timeout=60) == 0
    finally:
        if trainer.poll() is None:
            kill9(trainer)
    stopped = RunStore.open(run).progress()
    assert 100 <= stopped < 1_000_000
    assert f"resumed from step_{stopped:08d}.h5" in resume(run, stopped + 20)


# --- damaged pairs --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def straight_180(tmp_path_factory):
    path = tmp_path_factory.mktemp("straight") / "run"
    cfg = tiny_config(180, 60)
    train(cfg, make_env_factory(cfg), run=RunStore.create(path, cfg))
    return path


NEWEST_CKPT, NEWEST_SNAP = "checkpoints/step_00000120.h5", "snapshots/replay_00000120.h5"


@pytest.mark.parametrize(
    "damage",
    [
        lambda run: flip_bit(run / NEWEST_CKPT, "learner/online/lstm.weight_hh_l0"),
        lambda run: damage_btree(run / NEWEST_CKPT),
        lambda run: flip_bit(run / NEWEST_SNAP, "store/obs"),
        lambda run: (run / NEWEST_SNAP).unlink(),
    ],
    ids=["checkpoint-bit", "checkpoint-btree", "snapshot-bit", "snapshot-missing"],
)
def test_a_damaged_newest_pair_is_passed_over_for_the_one_before(tmp_path, straight_180, damage):
    run = stopped_run(tmp_path / "run", total=180, stop_at=120, every=60)
    assert RunStore.open(run).config.run.keep_checkpoints == 2
    assert sorted(p.name for p in (run / "snapshots").iterdir()) == [
        "replay_00000060.h5", "replay_00000120.h5"]  # fmt: skip
    damage(run)
    out = cli("train", "--resume", str(run))
    (note,) = [line for line in out.splitlines() if line.startswith("passed over")]
    assert "00000120.h5" in note
    assert "resumed from step_00000060.h5 at step 60" in out
    assert_same_runs(straight_180, run, step=180)


# --- killed before the first checkpoint -----------------------------------------------------
def test_a_run_killed_before_its_first_checkpoint_resumes_from_step_0(tmp_path):
    run, straight = tmp_path / "run", tmp_path / "straight"
    args = ["--preset", "tiny", "--checkpoint-every", "100000", "--seed", "3"]
    trainer = start_trainer(*args, "--steps", "1000000", "--run-dir", str(run))
    try:  # until its first rows are in run.h5 (a flush every 5 s), so the resume must drop them
        wait_for(lambda: (run / "run.h5").is_file()
                 and len(RunStore.open(run).read_table("episodes")["step"]) > 0,
                 trainer)  # fmt: skip
    finally:
        kill9(trainer)
    assert not list((run / "checkpoints").glob("step_*.h5"))
    out = cli("train", "--resume", str(run), "--steps", "120")
    assert "no checkpoint yet: starting again from step 0" in out
    cli("train", *args, "--steps", "120", "--run-dir", str(straight))
    assert_same_runs(straight, run, step=120)


# --- a full disk ----------------------------------------------------------------------------
def _no_space(*_):
    return OSError(errno.ENOSPC, "No space left on device")


def _fail_h5_writes_to(monkeypatch, suffix: str) -> None:
    create = h5py.Group.create_dataset

    def create_or_fail(self, name, *args, **kwargs):
        if self.file.filename.endswith(suffix):
            raise _no_space()
        return create(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", create_or_fail)


def _fail_run_h5_copies_after_60(monkeypatch, run) -> None:
    copy = shutil.copyfile

    def copy_half_then_fail(src, dst, *args, **kwargs):
        if str(dst).endswith("run.h5.tmp") and (run / "checkpoints/step_00000060.h5").exists():
            copy(src, dst)
            with open(dst, "r+b") as f:
                f.truncate(1000)
            raise _no_space()
        return copy(src, dst, *args, **kwargs)

    monkeypatch.setattr(shutil, "copyfile", copy_half_then_fail)


@pytest.mark.parametrize("where", ["checkpoint", "snapshot", "run.h5"])
def test_a_full_disk_is_one_error_line_and_the_run_resumes(tmp_path, monkeypatch, straight_180,
                                                           where):  # fmt: skip
    run = tmp_path / "run"
    with monkeypatch.context() as m:
        if where == "checkpoint":
            _fail_h5_writes_to(m, "step_00000120.h5.tmp")
        elif where == "snapshot":
            _fail_h5_writes_to(m, "replay_00000120.h5.tmp")
        else:
            _fail_run_h5_copies_after_60(m, run)
        args = ["--preset", "tiny", "--steps", "180", "--checkpoint-every", "60"]
        result = runner.invoke(app, ["train", *args, "--run-dir", str(run)])
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "cannot write" in errors[0] and "No space left" in errors[0]
    assert result.output.strip().splitlines()[-1] == errors[0]
    assert not list(run.rglob("*.tmp"))  # nothing half-written is left to fill the disk
    assert (run / "checkpoints" / "latest").read_text().strip() == "step_00000060.h5"
    out = cli("train", "--resume", str(run))
    assert "resumed from step_00000060.h5" in out
    assert_same_runs(straight_180, run, step=180)


# --- what a refused resume must not change --------------------------------------------------
def test_a_refused_resume_with_more_steps_changes_nothing(tmp_path):
    run = stopped_run(tmp_path / "run", total=120, stop_at=60, every=60)
    flip_bit(run / "checkpoints/step_00000060.h5", "learner/online/lstm.weight_hh_l0")
    before = folder_digest(run)
    result = runner.invoke(app, ["train", "--resume", str(run), "--steps", "200"])
    assert result.exit_code == 2 and "nothing to resume from" in one_error_line(result.output)
    assert folder_digest(run) == before
