"""The command line, through typer's CliRunner and real files."""

import json
import subprocess
import sys

import cv2
import pytest
from typer.testing import CliRunner

from kartrl.cli import app

runner = CliRunner()


def test_help_is_instant_and_lists_commands():
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import kartrl.cli"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "torch" not in out.stderr and "cv2" not in out.stderr  # heavy imports stay lazy
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0 and "race" in result.output


def test_race_json(tmp_path):
    result = runner.invoke(
        app,
        ["race", "--agent", "straight", "--track", "farm,mountain", "--episodes", "2", "--json"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert [d["track"] for d in data] == ["farm", "mountain"]
    for d in data:
        assert d["agent"] == "straight" and d["dnf"] == 2 and d["mean_time"] is None
        assert len(d["races"]) == 2 and {"finished", "dnf", "race_time"} <= set(d["races"][0])


def test_race_table_and_video(tmp_path):
    video = tmp_path / "race.mp4"
    result = runner.invoke(
        app, ["race", "--agent", "straight", "--episodes", "1", "--video", str(video)]
    )
    assert result.exit_code == 0, result.output
    assert "straight" in result.output and "DNF" in result.output
    cap = cv2.VideoCapture(str(video))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) > 100
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (640, 480)


def test_bad_input_is_one_line_and_exit_2():
    for args in (["race", "--track", "moon"], ["race", "--agent", "nobody"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2
        assert "error:" in result.output and "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) == 1


def test_train_tiny_writes_a_run_that_race_loads(tmp_path):
    run = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "train",
            "--preset",
            "tiny",
            "--steps",
            "120",
            "--run-dir",
            str(run),
            "--set",
            "learner.learning_starts=40",
        ],
    )
    assert result.exit_code == 0, result.output
    assert (run / "run.h5").is_file() and list((run / "checkpoints").glob("step_*.h5"))
    result = runner.invoke(
        app, ["race", "--agent", "drqn", "--checkpoint", str(run), "--episodes", "2", "--json"]
    )
    assert result.exit_code == 0, result.output
    (summary,) = json.loads(result.output)
    assert summary["agent"] == "drqn" and len(summary["races"]) == 2


def test_train_bad_input_leaves_no_run_behind(tmp_path):
    cases = [
        ["--preset", "nope"],
        ["--preset", "tiny", "--set", "model.nope=1"],
        ["--preset", "tiny", "--set", "learner.lr=fast"],
        ["--track", "moon"],
    ]
    for i, extra in enumerate(cases):
        run = tmp_path / f"run{i}"
        result = runner.invoke(app, ["train", "--run-dir", str(run), *extra])
        assert result.exit_code == 2, (extra, result.output)
        assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
        assert not run.exists()


def test_train_refuses_a_replay_larger_than_the_free_memory_before_a_step(tmp_path, monkeypatch):
    import kartrl.train.start as start

    monkeypatch.setattr(start, "available_memory", lambda: 2**30)  # 1 GiB free
    run = tmp_path / "run"
    result = runner.invoke(app, ["train", "--preset", "tiny", "--run-dir", str(run),
                                 "--set", "replay.capacity=1000000"])  # fmt: skip
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert "replay.capacity=1,000,000 frames of 36x36 need 1.25 GiB" in result.output
    assert "1.00 GiB available" in result.output and not run.exists()
    monkeypatch.setattr(start, "available_memory", lambda: 100 * 2**10)  # small ones in MiB
    result = runner.invoke(app, ["train", "--preset", "tiny", "--run-dir", str(run)])
    assert result.exit_code == 2 and not run.exists()
    assert "need 0.5 MiB and this machine has 0.1 MiB available" in result.output
    # a resume is refused the same way, and the run stays as it was
    args = ["train", "--preset", "tiny", "--steps", "120", "--checkpoint-every", "60"]
    monkeypatch.setattr(start, "available_memory", lambda: None)  # unknown: not checked
    assert runner.invoke(app, [*args, "--run-dir", str(run), "--steps", "60"]).exit_code == 0
    before = (run / "run.h5").read_bytes()
    monkeypatch.setattr(start, "available_memory", lambda: 1024)
    result = runner.invoke(app, ["train", "--resume", str(run), "--steps", "120"])
    assert result.exit_code == 2 and "need" in result.output and "available" in result.output
    assert (run / "run.h5").read_bytes() == before


def test_train_init_from_starts_from_a_checkpoints_network(tmp_path):
    import torch

    from kartrl.runs import RunStore, load_checkpoint

    source = tmp_path / "source"
    tiny = ["train", "--preset", "tiny", "--steps", "80"]
    sets = ["--set", "learner.learning_starts=40"]
    assert runner.invoke(app, [*tiny, "--run-dir", str(source), *sets]).exit_code == 0
    warm = tmp_path / "warm"
    pointer = str(source / "checkpoints" / "latest")
    # no update within 30 steps: the new run's network is still the source's
    result = runner.invoke(app, [*tiny[:3], "--steps", "30", "--run-dir", str(warm),
                                 "--init-from", pointer, "--set", "learner.lr=1e-3",
                                 "--set", "run.init_optimizer=true"])  # fmt: skip
    assert result.exit_code == 0, result.output
    src, new = load_checkpoint(source), load_checkpoint(warm)
    assert new.counters["updates"] == 0 and new.config.run.init_from == str(src.path)
    a, b = src.model.state_dict(), new.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert all(torch.equal(a[k], new.target_state[k]) for k in a)
    moments = [(s["square_avg"], new.optimizer_state["state"][i]["square_avg"])
               for i, s in src.optimizer_state["state"].items()]  # fmt: skip
    assert moments and all(torch.equal(x, y) for x, y in moments)
    assert new.optimizer_state["param_groups"][0]["lr"] == 1e-3  # this run's step size
    assert RunStore.open(warm).config.run.init_from == str(src.path)
    cold = tmp_path / "cold"  # by default the optimiser starts fresh
    args = [*tiny[:3], "--steps", "30", "--run-dir", str(cold), "--init-from", pointer]
    assert runner.invoke(app, args).exit_code == 0
    assert load_checkpoint(cold).optimizer_state["state"] == {}

    cases = [
        ["--init-from", str(tmp_path / "missing.h5")],
        ["--init-from", pointer, "--set", "model.lstm_hidden=8"],  # another architecture
        ["--init-from", pointer, "--set", "env.action_set=fine"],  # 11 actions, not 5
        ["--init-from", str(cold), "--set", "run.init_optimizer=true"],  # no moments yet
    ]
    for i, extra in enumerate(cases):
        run = tmp_path / f"bad{i}"
        result = runner.invoke(app, [*tiny, "--run-dir", str(run), *extra])
        assert result.exit_code == 2, (extra, result.output)
        assert len(result.output.strip().splitlines()) == 1 and not run.exists()


def test_train_refuses_an_existing_run_and_leaves_it_untouched(tmp_path):
    run = tmp_path / "run"
    assert (
        runner.invoke(
            app, ["train", "--preset", "tiny", "--steps", "60", "--run-dir", str(run)]
        ).exit_code
        == 0
    )
    before = (run / "run.h5").read_bytes()
    result = runner.invoke(app, ["train", "--preset", "tiny", "--run-dir", str(run)])
    assert result.exit_code == 2 and "already exists" in result.output
    assert (run / "run.h5").read_bytes() == before


def test_race_bad_checkpoint_is_one_line(tmp_path, monkeypatch):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file")
    for target in (str(tmp_path / "missing"), str(bad)):
        result = runner.invoke(app, ["race", "--checkpoint", target])
        assert result.exit_code == 2, result.output
        assert "error:" in result.output and len(result.output.strip().splitlines()) == 1
    import kartrl.shipped

    monkeypatch.setattr(kartrl.shipped, "MODELS_DIRS", (tmp_path / "no-models",))
    result = runner.invoke(app, ["race", "--agent", "drqn"])
    assert result.exit_code == 2 and "no shipped drqn model" in result.output


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 60-step tiny-preset run with one checkpoint."""
    run = tmp_path_factory.mktemp("tiny") / "run"
    assert runner.invoke(app, ["train", "--preset", "tiny", "--steps", "60",
                               "--run-dir", str(run)]).exit_code == 0  # fmt: skip
    return run


def test_eval_stores_its_result_in_the_run(tiny_run):
    run = tiny_run
    result = runner.invoke(app, ["eval", "--checkpoint", str(run), "--episodes", "2", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["episodes"] == 2 and data["step"] == 60 and data["run"] == str(run)
    assert len(data["races"]) == 2 and 0.0 <= data["finish_rate"] <= 1.0
    from kartrl.runs import RunStore

    table = RunStore.open(run).read_table("evaluations")
    assert table["step"].tolist() == [60] and table["episodes"].tolist() == [2]
    bad = runner.invoke(app, ["eval", "--checkpoint", str(run), "--epsilon", "2"])
    assert bad.exit_code == 2 and "epsilon" in bad.output


def test_race_compare_is_table_1(tmp_path, tiny_run, monkeypatch):
    import shutil

    import kartrl.shipped

    run = tiny_run
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(run / "checkpoints" / "step_00000060.h5", models / "drqn-farm.h5")
    monkeypatch.setattr(kartrl.shipped, "MODELS_DIRS", (models,))
    result = runner.invoke(app, ["race", "--compare", "--episodes", "1"])
    assert result.exit_code == 0 and "no model" in result.output
    assert "no shipped supervised model" in result.output
    shutil.copy(kartrl.shipped.Path(__file__).parents[1] / "models" / "supervised-farm.h5",
                models / "supervised-farm.h5")  # fmt: skip
    result = runner.invoke(app, ["race", "--compare", "--episodes", "1"])
    assert result.exit_code == 0, result.output
    assert "DRQN" in result.output and "Supervised" in result.output and "Expert" in result.output
    assert "1 DNF" in result.output  # the 60-step DRQN does not finish


def test_a_fine_action_drqn_has_its_own_table_1_column(tmp_path, tiny_run, monkeypatch):
    import shutil

    import kartrl.shipped

    fine = tmp_path / "fine"
    made = runner.invoke(app, ["train", "--preset", "tiny", "--steps", "60", "--run-dir",
                               str(fine), "--set", "env.action_set=fine"])  # fmt: skip
    assert made.exit_code == 0, made.output
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(fine / "checkpoints" / "step_00000060.h5", models / "drqn-fine-farm.h5")
    monkeypatch.setattr(kartrl.shipped, "MODELS_DIRS", (models,))
    result = runner.invoke(app, ["race", "--agent", "drqn-fine", "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)[0]["agent"] == "drqn-fine"
    result = runner.invoke(app, ["race", "--compare", "--episodes", "1", "--json"])
    rows = {row["agent"]: row for row in json.loads(result.output)}
    assert "races" in rows["drqn-fine"] and "no shipped drqn model" in rows["drqn"]["error"]
    result = runner.invoke(app, ["race", "--compare", "--episodes", "1"])
    assert result.exit_code == 0 and "DRQN, fine actions" in result.output
    # a network that learnt the paper's actions is not raced as a fine one
    bad = runner.invoke(app, ["race", "--agent", "drqn-fine", "--checkpoint", str(tiny_run)])
    assert bad.exit_code == 2 and "not 'fine': race it as --agent drqn" in bad.output


def test_train_supervised_then_race_it(tmp_path):
    run = tmp_path / "sup"
    result = runner.invoke(app, ["train", "--algo", "supervised", "--preset", "tiny",
                                 "--run-dir", str(run)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (run / "model.h5").is_file() and "round 0" in result.output
    result = runner.invoke(app, ["race", "--agent", "supervised", "--checkpoint",
                                 str(run / "model.h5"), "--episodes", "1", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)[0]["agent"] == "supervised"
    bad = runner.invoke(app, ["train", "--algo", "supervised", "--steps", "5"])
    assert bad.exit_code == 2 and len(bad.output.strip().splitlines()) == 1


def test_runs_export_ships_a_model_that_races(tiny_run, tmp_path):
    out = tmp_path / "models" / "drqn-farm.h5"
    result = runner.invoke(app, ["runs", "export", str(tiny_run), "--out", str(out),
                                 "--races", "1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    log = json.loads((tmp_path / "models" / "drqn-farm.log.json").read_text())
    assert log["step"] == 60 and log["evaluation"]["episodes"] == 1
    assert (tmp_path / "models" / "drqn-farm.run.h5").is_file()
    result = runner.invoke(app, ["race", "--checkpoint", str(out), "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output


def test_shipped_drqn_model_loads_and_races_one_lap():
    """The committed models/drqn-farm.h5 is a valid checkpoint that kartrl can drive."""
    result = runner.invoke(app, ["race", "--agent", "drqn", "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output
    (summary,) = json.loads(result.output)
    assert summary["agent"] == "drqn" and summary["races"][0]["landmarks"] > 0


def test_train_with_evaluations_names_the_best_checkpoint_and_race_takes_it(tmp_path):
    run = tmp_path / "run"
    result = runner.invoke(app, ["train", "--preset", "tiny", "--steps", "120",
                                 "--checkpoint-every", "60", "--run-dir", str(run),
                                 "--set", "run.eval_episodes=1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "best by its greedy evaluations: step_" in result.output
    best = run / "checkpoints" / "best"
    assert f"--checkpoint{best}" in "".join(result.output.split())  # rich wraps long paths
    result = runner.invoke(app, ["race", "--agent", "drqn", "--checkpoint", str(best),
                                 "--episodes", "1", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
