"""TensorBoard scalars: written live by training, exported from run.h5, read back by TensorBoard."""

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from kartrl.cli import app

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import (  # noqa: E402
    EventAccumulator,
)

from kartrl.runs import RunStore  # noqa: E402
from kartrl.runs.tensorboard import TAGS, TensorBoardWriter  # noqa: E402

runner = CliRunner()
# a run that predates the throughput table, so speed/* is derived from the episode rows
SHIPPED = Path(__file__).resolve().parents[1] / "models" / "drqn-farm-two-stage.run.h5"
TINY = ["train", "--preset", "tiny", "--steps", "160", "--checkpoint-every", "80",
        "--set", "learner.learning_starts=40", "--set", "run.eval_episodes=1"]  # fmt: skip
NO_FINISH = {"episode/race_time", "eval/race_time_mean"}  # tiny episodes end before the finish


def scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """``{tag: [(step, value), ...]}`` as TensorBoard reads the folder."""
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def train_tiny(run: Path, *extra: str) -> None:
    result = runner.invoke(app, [*TINY, "--run-dir", str(run), *extra])
    assert result.exit_code == 0, result.output


def test_tiny_training_writes_the_scalars_tensorboard_reads(tmp_path):
    run = tmp_path / "run"
    train_tiny(run)
    got = scalars(run / "tb")
    assert set(got) == set(TAGS) - NO_FINISH

    store = RunStore.open(run)
    episodes, updates = store.read_table("episodes"), store.read_table("updates")
    evaluations, speed = store.read_table("evaluations"), store.read_table("throughput")
    for tag in ("episode/reward", "episode/landmarks", "episode/finish_rate", "train/epsilon"):
        assert [s for s, _ in got[tag]] == episodes["step"].tolist()
    np.testing.assert_allclose([v for _, v in got["episode/reward"]], episodes["reward"], 1e-6)
    # updates: one point per 100 env steps, at the bin's last update, the bin's mean
    bins = updates["step"] // 100
    last = [int(updates["step"][bins == b][-1]) for b in np.unique(bins)]
    assert [s for s, _ in got["train/loss"]] == last
    first = updates["loss"][bins == bins[0]].mean()
    assert got["train/loss"][0][1] == pytest.approx(first, rel=1e-5)
    assert [s for s, _ in got["eval/reward_mean"]] == evaluations["step"].tolist() == [80, 160]
    assert [s for s, _ in got["speed/env_steps_per_s"]] == speed["step"].tolist()

    # the export of the same run.h5 writes the same points
    out = tmp_path / "exported"
    result = runner.invoke(app, ["runs", "export", "--tensorboard", str(run), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert _same(scalars(out), got)


def _same(a: dict, b: dict) -> bool:
    assert set(a) == set(b)
    for tag in a:
        assert [s for s, _ in a[tag]] == [s for s, _ in b[tag]], tag
        np.testing.assert_allclose([v for _, v in a[tag]], [v for _, v in b[tag]], rtol=1e-6)
    return True


def test_export_of_a_shipped_models_run_has_every_tag(tmp_path):
    run = tmp_path / "drqn-farm"
    run.mkdir()
    shutil.copy(SHIPPED, run / "run.h5")
    result = runner.invoke(app, ["runs", "export", "--tensorboard", str(run)])
    assert result.exit_code == 0, result.output
    got = scalars(run / "tb")
    assert set(got) == set(TAGS)  # speed/* derived: this run predates the throughput table
    assert len(got["episode/reward"]) == 314 and got["eval/reward_mean"][0][0] == 25_000
    rates = [v for _, v in got["speed/env_steps_per_s"]]
    assert rates and all(0 < r < 10_000 for r in rates)

    # a run.h5 file straight from models/ goes where --out says; twice needs --force
    out = tmp_path / "tb-farm"
    args = ["runs", "export", "--tensorboard", str(SHIPPED), "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    assert _same(scalars(out), got)
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--force" in again.output
    assert runner.invoke(app, [*args, "--force"]).exit_code == 0
    assert len(list(out.glob("events.out.tfevents.*"))) == 1
    no_out = runner.invoke(app, ["runs", "export", "--tensorboard", str(SHIPPED)])
    assert no_out.exit_code == 2 and "--out DIR" in no_out.output


def test_resume_hides_what_the_interrupted_process_wrote_after_its_checkpoint(tmp_path):
    run = tmp_path / "run"
    train_tiny(run, "--steps", "120", "--checkpoint-every", "0")
    # an interrupted process got further than its last checkpoint (step 120) before it died
    ghost = TensorBoardWriter(run / "tb")
    ghost.episode({"step": 150, "reward": 999.0, "finished": False})
    ghost.finish()
    result = runner.invoke(app, ["train", "--resume", str(run), "--steps", "200"])
    assert result.exit_code == 0, result.output
    rewards = scalars(run / "tb")["episode/reward"]
    assert 999.0 not in [v for _, v in rewards]
    steps = [s for s, _ in rewards]
    assert steps == RunStore.open(run).read_table("episodes")["step"].tolist() and steps[-1] > 150


def test_without_tensorboard_one_line_names_the_install(tmp_path, monkeypatch):
    import kartrl.runs.tensorboard as tb

    monkeypatch.setattr(tb, "tensorboard_installed", lambda: False)
    run = tmp_path / "run"
    export = ["runs", "export", "--tensorboard", str(SHIPPED), "--out", str(tmp_path / "t")]
    for args in (export, ["train", "--preset", "tiny", "--run-dir", str(run), "--tensorboard"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        assert "pip install 'kartrl[tensorboard]'" in result.output
        assert len(result.output.strip().splitlines()) == 1
    assert not run.exists()
    # by default training goes on without it, and writes no tb/
    train_tiny(run, "--steps", "60")
    assert (run / "run.h5").is_file() and not (run / "tb").exists()
    monkeypatch.undo()
    train_tiny(tmp_path / "off", "--steps", "60", "--no-tensorboard")
    assert not (tmp_path / "off" / "tb").exists()
