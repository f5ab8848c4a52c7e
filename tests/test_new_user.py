"""What a new user meets first: which DRQN ``race`` drives, ``latest-run``, the help texts, a
run too short to drive, supervised runs in ``kartrl runs``, pictures of a CarRacing network."""

from __future__ import annotations

import json
import re

import pytest
from run_files import ROOT
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.runs import RunStore

runner = CliRunner()
SHIPPED = ROOT / "models" / "drqn-farm.h5"


def ok(*args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def flat(text: str) -> str:
    """Help or table text as one line: box drawing and wrapping gone."""
    return " ".join(re.sub(r"[│╭╮╰╯─┃━┏┓┗┛┡┩┣┫╇┳┻]", " ", text).split())


def squash(text: str) -> str:
    """Text without any whitespace (rich wraps long paths anywhere)."""
    return "".join(text.split())


@pytest.fixture()
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_race_without_runs_races_the_shipped_drqn_and_says_so(in_tmp):
    out = ok("race", "--episodes", "10")
    assert squash(f"drqn on farm: {SHIPPED} (the shipped model)") in squash(out)
    row = re.search(r"farm\s+drqn\s+([\d.]+)\s+([\d.]+)\s+(\d+)/10\s+(\d+)", flat(out))
    assert row is not None, out
    assert int(row.group(3)) >= 9  # models/README.md: at least 9 of 10 races finished
    assert "too few to drive" not in out


def test_race_takes_the_newest_run_on_the_track_and_latest_run_works(in_tmp):
    ok("train", "--preset", "tiny", "--steps", "60", "--run-dir", "runs/tiny-farm")
    latest = "runs/tiny-farm/checkpoints/step_00000060.h5"
    out = squash(ok("race", "--episodes", "1"))
    assert squash(f"drqn on farm: {latest} (the newest farm run in runs/)") in out
    assert squash("has trained 60 env steps, too few to drive yet") in out  # says why it DNFs
    out = squash(ok("race", "--track", "raceway", "--episodes", "1"))  # no raceway run: shipped
    assert squash(f"drqn on raceway: {ROOT / 'models'}/drqn-raceway.h5 (the shipped model)") in out
    data = json.loads(ok("eval", "--checkpoint", "latest-run", "--episodes", "1", "--json"))
    assert data["checkpoint"] == latest and data["step"] == 60
    data = json.loads(ok("race", "--checkpoint", "latest-run", "--episodes", "1", "--json"))
    assert data[0]["agent"] == "drqn" and len(data[0]["races"]) == 1
    result = runner.invoke(app, ["eval", "--checkpoint", "latest-run", "--track", "mountain"])
    assert result.exit_code == 2 and "no DRQN run on mountain" in result.output


def test_train_help_shows_its_defaults_and_no_bool_types():
    text = flat(ok("train", "--help"))
    for option, default in [("--track", "farm"),
                            ("--preset", "fast; cpu with an --env other than kart"),
                            ("--steps", "the preset's"), ("--seed", "0"), ("--device", "auto"),
                            ("--env", "kart"), ("--threads", "1"), ("--algo", "drqn")]:  # fmt: skip
        shown = rf"{option} .{{0,400}}?\[default: \(?{re.escape(default)}\)?\]"
        assert re.search(shown, text), option
    for command in ("", "train", "race", "eval", "visualize", "runs", "runs list", "runs show"):
        assert "<bool>" not in ok(*command.split(), "--help"), command


def test_sweep_help_names_its_own_preset_default():
    # a sweep runs the built-in simulator only (env.kind is kartrl train's), so its default is
    # fast, with no word of other envs or of --algo, which it does not have
    text = flat(ok("sweep", "--help"))
    assert re.search(r"--preset .{0,400}?\[default: \(?fast\)?\]", text)
    assert "--env other than" not in text and "--algo" not in text


def test_supervised_runs_are_listed_and_shown(tmp_path):
    runs = tmp_path / "runs"
    ok("train", "--algo", "supervised", "--preset", "tiny", "--run-dir", str(runs / "sup"))
    ok("train", "--preset", "tiny", "--steps", "60", "--run-dir", str(runs / "drqn"))
    rows = {r["kind"]: r for r in json.loads(ok("runs", "list", str(runs), "--json"))}
    assert set(rows) == {"drqn", "supervised"}
    sup = rows["supervised"]
    assert sup["track"] == "farm" and sup["preset"] == "tiny"
    assert sup["steps"] == sup["rounds"] == sup["total_steps"] == 3  # tiny: 2 DAgger rounds
    assert sup["latest_checkpoint"] == "model.h5" and sup["kept_round"] in (0, 1, 2)
    assert sup["checkpoints"] == ["round_00.h5", "round_01.h5", "round_02.h5"]
    shown = json.loads(ok("runs", "show", str(runs / "sup"), "--json"))
    assert shown["kind"] == "supervised" and shown["config"]["dagger"]["rounds"] == 2
    assert "supervised" in ok("runs", "list", str(runs))


def test_visualize_a_carracing_checkpoint(tmp_path):
    run, out = tmp_path / "car", tmp_path / "pictures"
    ok("train", "--preset", "tiny", "--env", "carracing", "--steps", "40", "--run-dir", str(run))
    (row,) = json.loads(ok("runs", "list", str(tmp_path), "--json"))
    assert row["track"] == "carracing"  # labelled by its env, not by a kart track
    text = ok("visualize", "--checkpoint", str(run), "--frames", "2", "--steps", "12",
              "--out", str(out))  # fmt: skip
    assert "wrote 3 picture(s)" in text
    assert sorted(p.name for p in out.glob("*.png")) == [
        "conv4_frame00.png", "conv4_frame01.png", "conv4_sheet.png"]  # fmt: skip


def test_threads_are_one_unless_told_and_every_command_takes_them(tmp_path):
    run = tmp_path / "run"
    ok("train", "--preset", "tiny", "--steps", "20", "--run-dir", str(run))
    assert RunStore.open(run).config.run.torch_threads == 1
    ok("train", "--resume", str(run), "--steps", "30", "--threads", "2")
    assert RunStore.open(run).config.run.torch_threads == 2
    ok("race", "--agent", "straight", "--episodes", "1", "--threads", "1")
    ok("eval", "--checkpoint", str(run), "--episodes", "1", "--threads", "1")
    ok("visualize", "--checkpoint", str(run), "--frames", "1", "--steps", "5", "--threads", "1",
       "--out", str(tmp_path / "pictures"))  # fmt: skip
