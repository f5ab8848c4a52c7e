"""benchmarks/crash_sites.py and benchmarks/explore_cost.py: where races end, what ε costs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from run_files import ROOT, load_benchmark, tiny_config

from kartrl.envs.factory import make_env_factory
from kartrl.evaluate.protocol import race
from kartrl.runs import RunStore
from kartrl.train import train

crash_sites = load_benchmark("crash_sites")
explore_cost = load_benchmark("explore_cost")


def test_ends_count_only_unfinished_races_from_the_step_on_by_landmark_of_the_lap():
    episodes = {
        "step": np.array([10, 20, 30, 40, 50, 60]),
        "finished": np.array([0, 0, 1, 0, 0, 0]),
        # 45 is landmark 5 of lap 2, 120 a whole race (finished, not counted)
        "landmarks": np.array([3, 3, 120, 45, 5, 79]),
    }
    ends = crash_sites.ends_by_landmark(episodes, per_lap=40, after=20)
    assert ends.shape == (40,)
    assert ends[5] == 2 and ends[39] == 1 and ends[3] == 1  # the race at step 10 is too early
    assert ends.sum() == 4


def test_the_expert_slows_for_mountain_bends_and_not_on_the_straights():
    slowest = crash_sites.expert_speeds("mountain")
    assert slowest.shape == (40,) and np.isfinite(slowest).all()
    assert slowest[0] < 1.0  # the standing start
    # the bend after landmark 36 is taken far slower than the straight before it
    assert slowest[37] < slowest[33] - 5.0


def test_crash_sites_prints_a_tiny_runs_ends(tmp_path):
    run = tmp_path / "run"
    cfg = tiny_config(300, 0)
    train(cfg, make_env_factory(cfg), run=RunStore.create(run, cfg))
    races = len(RunStore.open(run).read_table("episodes")["step"])
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "crash_sites.py"), str(run)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert f"from step 0, 0 training races finished and {races} did not" in out
    assert len([line for line in out.splitlines() if line.strip()[:1].isdigit()]) == 40


def test_the_exploring_expert_finishes_at_zero_and_explores_at_one():
    summary = race(explore_cost.ExploringExpert(0.0), "farm", episodes=1, seed=0)
    assert summary.dnf == 0
    agent = explore_cost.ExploringExpert(1.0, seed=3)
    env = agent.make_env("farm", None)
    try:
        _, info = env.reset(seed=0)
        agent.reset(env)
        actions = [agent.act(None, info) for _ in range(500)]
    finally:
        env.close()
    counts = np.bincount(actions, minlength=5)
    assert counts.min() > 70  # uniform over the five: 100 each


def test_the_exploring_expert_rounds_to_the_fine_actions_when_asked():
    agent = explore_cost.ExploringExpert(1.0, seed=3, actions="fine")
    env = agent.make_env("farm", None)
    try:
        assert env.action_space.n == 11
        _, info = env.reset(seed=0)
        agent.reset(env)
        actions = [agent.act(None, info) for _ in range(1100)]
    finally:
        env.close()
    assert np.bincount(actions, minlength=11).min() > 60  # uniform over the eleven: 100 each


def test_wall_contact_counts_the_decisions_against_a_wall_since_the_last_landmark():
    walls = explore_cost.WallContact()
    # race 0: a scrape early on, then a new landmark, then held against the wall
    for landmark, hit in [(1, True), (1, False), (2, False), (2, True), (2, True), (2, True)]:
        walls.step(0, {"landmark": landmark, "wall_hit": hit})
    # race 1: two scrapes in five decisions since landmark 5
    for hit in (True, False, False, True, False):
        walls.step(1, {"landmark": 5, "wall_hit": hit})
    assert walls.touched[0] and walls.touched[1] and not walls.touched[2]
    assert walls.held_at_end(0)  # 3 of the 4 decisions since landmark 2
    assert not walls.held_at_end(1)  # 2 of 5
    assert not walls.held_at_end(2)  # never stepped
