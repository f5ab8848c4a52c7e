"""Hostile files and bad input through the CLI: one ``error:`` line, exit code 2, nothing changed.

Each bad file is made from a good run (a tiny run stopped at step 60 of 120, so there is still
something to resume) and read by ``race --checkpoint``, ``eval --checkpoint`` and ``train
--resume``; the run folder's files must be byte for byte what they were.
"""

from __future__ import annotations

import os
import shutil

import h5py
import numpy as np
import pytest
from run_files import damage_btree, flip_bit, folder_digest, one_error_line, stopped_run
from typer.testing import CliRunner

from kartrl.cli import app

runner = CliRunner()
CKPT = "checkpoints/step_00000060.h5"
SNAP = "snapshots/replay_00000060.h5"
WEIGHT = "learner/online/lstm.weight_hh_l0"


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    return stopped_run(tmp_path_factory.mktemp("good") / "run", total=120, stop_at=60, every=60)


def btree(run):
    damage_btree(run / CKPT)
    with h5py.File(run / CKPT, "r") as f, pytest.raises(RuntimeError):
        f.visit(lambda name: None)  # the damage is in HDF5's own metadata


def object_dtype(run):
    with h5py.File(run / CKPT, "a") as f:
        del f["learner/online/head.value.bias"]
        f.create_dataset("learner/online/head.value.bias", data=["a", "b", "c", "d", "e"],
                         dtype=h5py.string_dtype())  # fmt: skip


def declares_too_much(run):
    with h5py.File(run / CKPT, "a") as f:  # 80 GB declared, no chunk written
        del f["actor/obs"]
        f.create_dataset("actor/obs", shape=(10**6, 10**4), dtype="f8", chunks=(1, 10**4))


def external_link(run):
    outside = run.parent / f"{run.name}-outside.h5"
    with h5py.File(outside, "w") as g:
        g["w"] = np.zeros(5, np.float32)
    with h5py.File(run / CKPT, "a") as f:
        del f["learner/online/head.value.bias"]
        f["learner/online/head.value.bias"] = h5py.ExternalLink(str(outside), "/w")


def soft_link(run):
    with h5py.File(run / CKPT, "a") as f:
        del f["learner/online/head.value.bias"]
        f["learner/online/head.value.bias"] = h5py.SoftLink("/learner/online/head.attention.bias")


def nan_weight(run):
    with h5py.File(run / CKPT, "a") as f:
        weights = f[WEIGHT][()]
        weights[3, 4] = np.nan
        f[WEIGHT][...] = weights


def flipped_bit(run):
    flip_bit(run / CKPT, WEIGHT)


CHECKPOINT_DAMAGE = [btree, object_dtype, declares_too_much, external_link, soft_link,
                     nan_weight, flipped_bit]  # fmt: skip


def _fresh(good_run, tmp_path, damage):
    run = tmp_path / "run"
    shutil.copytree(good_run, run)
    damage(run)
    return run


def _refused(args, run, before, expect=None):
    result = runner.invoke(app, args)
    assert result.exit_code == 2, (args, result.output)
    line = one_error_line(result.output)
    if expect:
        assert expect in line, line
    assert folder_digest(run) == before, args
    return line


@pytest.mark.parametrize("damage", CHECKPOINT_DAMAGE, ids=lambda d: d.__name__)
def test_a_hostile_checkpoint_is_one_line_and_changes_nothing(good_run, tmp_path, damage):
    run = _fresh(good_run, tmp_path, damage)
    before = folder_digest(run)
    for args in (["race", "--checkpoint", str(run / CKPT), "--episodes", "1"],
                 ["race", "--checkpoint", str(run), "--episodes", "1"],
                 ["eval", "--checkpoint", str(run), "--episodes", "1"],
                 ["train", "--resume", str(run)]):  # fmt: skip
        line = _refused(args, run, before, expect="step_00000060.h5")
        assert "Traceback" not in line


def snapshot_oversize(run):
    with h5py.File(run / SNAP, "a") as f:
        del f["store/obs"]
        f.create_dataset("store/obs", shape=(10**7, 36, 36), dtype="u1", chunks=(64, 36, 36))


def snapshot_flipped_bit(run):
    flip_bit(run / SNAP, "store/obs")


def snapshot_link(run):
    with h5py.File(run / SNAP, "a") as f:
        del f["store/action"]
        f["store/action"] = h5py.SoftLink("/store/reward")


@pytest.mark.parametrize("damage", [snapshot_oversize, snapshot_flipped_bit, snapshot_link],
                         ids=lambda d: d.__name__)  # fmt: skip
def test_a_hostile_replay_snapshot_is_one_line_and_changes_nothing(good_run, tmp_path, damage):
    run = _fresh(good_run, tmp_path, damage)
    before = folder_digest(run)
    _refused(["train", "--resume", str(run)], run, before, expect="replay_00000060.h5")


@pytest.mark.parametrize("name", ["../../good/checkpoints/step_00000060.h5", "ABSOLUTE", ".."])
@pytest.mark.parametrize("pointer", ["latest", "best"])
def test_pointers_name_only_a_file_beside_them(good_run, tmp_path, name, pointer):
    run = _fresh(good_run, tmp_path, lambda run: None)
    name = str((run / CKPT).resolve()) if name == "ABSOLUTE" else name
    (run / "checkpoints" / pointer).write_text(name + "\n")
    before = folder_digest(run)
    targets = [str(run / "checkpoints" / pointer)] + ([str(run)] if pointer == "latest" else [])
    for target in targets:
        for command in ("race", "eval"):
            _refused([command, "--checkpoint", target, "--episodes", "1"], run, before,
                     expect="not a checkpoint file beside it")  # fmt: skip
    # a resume never follows the pointers: it lists its own checkpoints, and rewrites both
    result = runner.invoke(app, ["train", "--resume", str(run)])
    assert result.exit_code == 0 and "resumed from step_00000060.h5" in result.output
    assert (run / "checkpoints" / "latest").read_text() == "step_00000120.h5\n"
    assert not (run / "checkpoints" / "best").exists()  # no evaluation: no best


@pytest.fixture(scope="module")
def supervised_model(tmp_path_factory):
    run = tmp_path_factory.mktemp("sup") / "run"
    result = runner.invoke(app, ["train", "--algo", "supervised", "--preset", "tiny",
                                 "--run-dir", str(run)])  # fmt: skip
    assert result.exit_code == 0, result.output
    return run / "model.h5"


def _replace(path, name, make):
    with h5py.File(path, "a") as f:
        del f[name]
        make(f, name)


SUPERVISED_DAMAGE = {
    "external_link": lambda f, n: f.__setitem__(n, h5py.ExternalLink(f.filename + ".x", "/w")),
    "soft_link": lambda f, n: f.__setitem__(n, h5py.SoftLink("/model/convs.1.running_mean")),
    "object_dtype": lambda f, n: f.create_dataset(n, data=["a"] * 4, dtype=h5py.string_dtype()),
    "nan": lambda f, n: f.create_dataset(n, data=np.full(4, np.nan, np.float32)),
}


@pytest.mark.parametrize("damage", sorted(SUPERVISED_DAMAGE))
def test_a_hostile_supervised_model_is_one_line(supervised_model, tmp_path, damage):
    bad = tmp_path / "model.h5"
    shutil.copy(supervised_model, bad)
    with h5py.File(bad, "r") as f:
        assert f["model/convs.1.bias"].shape == (4,)
    _replace(bad, "model/convs.1.bias", SUPERVISED_DAMAGE[damage])
    before = folder_digest(tmp_path)
    _refused(["race", "--agent", "supervised", "--checkpoint", str(bad), "--episodes", "1"],
             tmp_path, before, expect="model.h5")  # fmt: skip


# --- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, expect",
    [
        (["train", "--preset", "tiny", "--seed", "-1"], "--seed"),
        (["train", "--preset", "tiny", "--set", "learner.gamma=5"], "gamma"),
        (["train", "--preset", "tiny", "--set", "learner.lr=-1"], "learner.lr"),
        (["train", "--preset", "tiny", "--threads", "-2"], "--threads"),
        (["train", "--preset", "tiny", "--steps", "0"], "--steps"),
    ],
)
def test_bad_train_input_is_one_line_and_leaves_no_folder(tmp_path, args, expect):
    run = tmp_path / "run"
    result = runner.invoke(app, [*args, "--run-dir", str(run)])
    assert result.exit_code == 2, result.output
    assert expect in one_error_line(result.output)
    assert not run.exists()


def test_set_run_seed_is_not_dropped(tmp_path):
    run = tmp_path / "run"
    result = runner.invoke(app, ["train", "--preset", "tiny", "--steps", "1",
                                 "--set", "run.seed=-3", "--run-dir", str(run)])  # fmt: skip
    assert result.exit_code == 2 and "run.seed" in one_error_line(result.output)
    assert not run.exists()


@pytest.mark.parametrize("args", [["race", "--seed", "-1"], ["race", "--episodes", "0"],
                                  ["eval", "--seed", "-5"], ["race", "--nope"]])  # fmt: skip
def test_bad_race_and_eval_options_are_one_line(args):
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert f"(see kartrl {args[0]} --help)" in one_error_line(result.output)


def test_resume_steps_below_the_progress_are_refused_and_change_nothing(good_run, tmp_path):
    run = _fresh(good_run, tmp_path, lambda run: None)
    before = folder_digest(run)
    line = _refused(["train", "--resume", str(run), "--steps", "30"], run, before)
    assert "--steps 30 is below the run's progress (60 steps)" in line


def test_a_run_folder_that_cannot_be_created_is_one_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = runner.invoke(app, ["train", "--preset", "tiny", "--run-dir", str(blocker / "run")])
    assert result.exit_code == 2
    assert "cannot create" in one_error_line(result.output)
    assert blocker.read_text() == "not a folder"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder anyway")
def test_a_read_only_run_folder_is_one_line_and_changes_nothing(good_run, tmp_path):
    run = _fresh(good_run, tmp_path, lambda run: None)
    before = folder_digest(run)
    folders = [run, *(p for p in run.rglob("*") if p.is_dir())]
    for folder in folders:
        folder.chmod(0o555)
    try:
        _refused(["train", "--resume", str(run)], run, before)
    finally:
        for folder in folders:
            folder.chmod(0o755)


def test_export_onto_an_existing_file_needs_force(good_run, tmp_path):
    out = tmp_path / "models" / "drqn-farm.h5"
    out.parent.mkdir()
    out.write_bytes(b"a model someone shipped")
    before = folder_digest(out.parent)
    result = runner.invoke(app, ["runs", "export", str(good_run), "--out", str(out),
                                 "--races", "0"])  # fmt: skip
    assert result.exit_code == 2
    assert "--force" in one_error_line(result.output)
    assert folder_digest(out.parent) == before
    result = runner.invoke(app, ["runs", "export", str(good_run), "--out", str(out),
                                 "--races", "0", "--force"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == (good_run / CKPT).read_bytes()
