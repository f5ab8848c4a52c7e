"""Runs that repeat: a rerun of a seed is bit for bit the same on one platform, every run records
the platform it computed on (and a resume on another one adds it), and
benchmarks/run_divergence.py finds where two runs part."""

from __future__ import annotations

import json
import shutil
import sys

import h5py
import numpy as np
import pytest
from run_files import load_benchmark
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.machine import compute_platform
from kartrl.runs import RunStore
from kartrl.runs.platforms import read_platforms, record_platform

runner = CliRunner()
TINY = ["train", "--preset", "tiny", "--checkpoint-every", "200", "--seed", "5"]
divergence = load_benchmark("run_divergence")


def cli(*args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    """Two runs of the same config and seed, 400 steps each."""
    root = tmp_path_factory.mktemp("twins")
    for name in ("a", "b"):
        cli(*TINY, "--steps", "400", "--run-dir", str(root / name))
    return root / "a", root / "b"


def test_a_rerun_of_a_seed_repeats_bit_for_bit_and_the_script_says_so(twins):
    a, b = twins
    out = divergence.report(str(a), str(b))
    assert out["config_differences"] == []
    assert out["updates_compared"] > 10 and out["first_update_differing"] is None
    assert out["episodes_compared"] >= 8 and out["first_episode_differing"] is None
    # the same holds for every update column and every episode column
    ua, ub = (RunStore.open(r).read_table("updates") for r in twins)
    for column in ua:
        np.testing.assert_array_equal(ua[column], ub[column])


def test_every_run_records_its_platform_from_step_0(twins):
    platforms = read_platforms(twins[0] / "run.h5")
    here = compute_platform("cpu")
    assert platforms == [{"from_step": 0, **here}]
    assert here["torch"] and here["cpu_capability"] and here["threads"] >= 1
    shown = cli("runs", "show", str(twins[0]))
    assert "from step 0: torch " in shown and here["cpu_capability"] in shown


def test_a_resume_on_another_platform_is_recorded_and_said(tmp_path, monkeypatch):
    run = tmp_path / "run"
    cli(*TINY, "--steps", "200", "--run-dir", str(run))
    # the same platform: nothing added, no note
    out = cli("train", "--resume", str(run), "--steps", "400")
    assert "differs" not in out
    assert len(read_platforms(run / "run.h5")) == 1

    other = dict(compute_platform("cpu"), torch="9.9.9", cpu_capability="DEFAULT")
    monkeypatch.setattr("kartrl.train.keeper.compute_platform", lambda device: other)
    out = cli("train", "--resume", str(run), "--steps", "600")
    assert "this platform differs from the one before step 400" in " ".join(out.split())
    platforms = read_platforms(run / "run.h5")
    assert [p["from_step"] for p in platforms] == [0, 400]
    assert platforms[1]["torch"] == "9.9.9" and platforms[0]["torch"] != "9.9.9"
    assert "from step 400: torch 9.9.9 (DEFAULT" in cli("runs", "show", str(run))

    # back on this platform from a point before the change (a damaged newest checkpoint):
    # the later entry goes, as the rows after the resume point do
    store = RunStore.open(run)
    assert record_platform(store, compute_platform("cpu"), 200) is False
    assert [p["from_step"] for p in read_platforms(run / "run.h5")] == [0]
    assert record_platform(store, other, 500) is True
    assert [p["from_step"] for p in read_platforms(run / "run.h5")] == [0, 500]


def test_the_script_finds_the_first_update_and_race_where_two_runs_part(twins, tmp_path):
    a = twins[0]
    b = tmp_path / "b"
    shutil.copytree(a, b)
    with h5py.File(b / "run.h5", "a") as f:  # as if update 7 had come out one ulp apart
        loss = f["updates/loss"]
        loss[7] = np.nextafter(loss[7], np.inf)
        landmarks = f["episodes/landmarks"]
        landmarks[3] = landmarks[3] + 1
    out = divergence.report(str(a), str(b))
    first = out["first_update_differing"]
    assert first["index"] == 7
    assert first["step"] == int(RunStore.open(a).read_table("updates")["step"][7])
    gap = first["gap_by_window"][0]["largest_relative_gap"]
    assert 0 < gap < 1e-6
    assert out["first_episode_differing"]["index"] == 3


def test_the_script_names_config_differences_and_prints_from_the_command_line(
    twins, tmp_path, capsys, monkeypatch
):
    other = tmp_path / "other"
    cli(*TINY[:-1], "6", "--steps", "200", "--run-dir", str(other))
    out = divergence.report(str(twins[0]), str(other))
    assert "run.seed: 5 != 6" in out["config_differences"]
    assert "run.total_steps: 400 != 200" in out["config_differences"]

    argv = ["run_divergence.py", str(twins[0]), str(twins[1] / "run.h5"), "--json",
            str(tmp_path / "d.json")]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    divergence.main()
    printed = capsys.readouterr().out
    assert "updates: the same, bit for bit" in printed and "from step 0: torch" in printed
    assert json.loads((tmp_path / "d.json").read_text())["first_update_differing"] is None
