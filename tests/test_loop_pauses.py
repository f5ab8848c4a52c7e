"""benchmarks/loop_pauses.py: the loop's pause at each checkpoint, from a run's own tables."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from run_files import ROOT, load_benchmark, tiny_config

from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore
from kartrl.train import train

loop_pauses = load_benchmark("loop_pauses")


def made_up_run(stops: dict[int, tuple[float, float]]) -> tuple[dict, dict]:
    """Training races of 1,000 env steps at 100 steps/s; at each checkpoint step in
    ``stops`` the loop races for ``stops[step][0]`` s, then writes for ``stops[step][1]`` s."""
    ends, walls, evals, eval_walls = [], [], [], []
    step, wall = 0, 0.0
    for checkpoint in sorted(stops) + [None]:
        last = 60_000 if checkpoint is None else checkpoint
        while step + 1_000 <= last:
            step, wall = step + 1_000, wall + 10.0
            ends.append(step), walls.append(wall)
        if checkpoint is None:
            break
        races, writing = stops[checkpoint]
        wall += (checkpoint - step) / 100.0 + races
        evals.append(checkpoint), eval_walls.append(wall)
        # the race in flight at the checkpoint ends after the writing and its remaining steps
        wall += writing - (checkpoint - step) / 100.0
    episodes = {"step": np.array(ends), "wall_time": np.array(walls)}
    evaluations = {"step": np.array(evals), "wall_time": np.array(eval_walls)}
    return episodes, evaluations


def test_pauses_are_the_gaps_less_the_training_they_span():
    episodes, evaluations = made_up_run({25_500: (30.0, 5.0), 40_250: (12.0, 2.5)})
    races, writing = loop_pauses.pauses(episodes, evaluations)
    np.testing.assert_allclose(races, [30.0, 12.0])
    np.testing.assert_allclose(writing, [5.0, 2.5])


def test_early_pauses_and_resumes_are_left_out():
    stops = {5_500: (8.0, 1.0), 6_200: (9.0, 1.0), 30_500: (20.0, 2.0), 45_500: (20.0, 900.0)}
    episodes, evaluations = made_up_run(stops)
    races, writing = loop_pauses.pauses(episodes, evaluations, resume_gap=120.0)
    # 6,200 has one training race since 5,500; 45,500 stood still for 900 s: a resume
    np.testing.assert_allclose(races, [8.0, 20.0])
    np.testing.assert_allclose(writing, [1.0, 2.0])
    races, _ = loop_pauses.pauses(episodes, evaluations, window=3, resume_gap=1e9)
    np.testing.assert_allclose(races, [8.0, 20.0, 20.0])


def test_loop_pauses_prints_a_tiny_runs_pauses(tmp_path):
    run = tmp_path / "run"
    cfg = tiny_config(300, 100, "run.eval_episodes=1")
    train(cfg, make_env_factory(cfg), run=RunStore.create(run, cfg))
    evaluations = len(RunStore.open(run).read_table("evaluations")["step"])
    script = str(ROOT / "benchmarks" / "loop_pauses.py")
    out = subprocess.run([sys.executable, script, str(run), "--window", "1"],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert out.startswith(f"{run}: ") and f" of {evaluations} evaluations; races " in out
    out = subprocess.run([sys.executable, script, str(run), "--after", "10000"],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert out == f"{run}: no evaluation with two training races before it and one after\n"
