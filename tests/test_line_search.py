"""benchmarks/line_search.py: a beam search over an action set, on the env's own physics."""

from __future__ import annotations

import numpy as np
import pytest
from run_files import load_benchmark

from kartrl.envs.actions import action_set
from kartrl.envs.kart import make_env
from kartrl.envs.sim.physics import DT

line_search = load_benchmark("line_search")
PAPER = action_set("paper")[1]


@pytest.mark.parametrize("track", ["farm", "raceway", "mountain"])
@pytest.mark.parametrize("seed", [0, 7])
def test_the_searchs_karts_drive_as_the_env_does(track, seed):
    """A random drive, one kart in the search's physics and the env side by side: the same pose,
    progress and stall counter after every decision, to the last bit."""
    env = line_search.search_env(track)
    env.reset(seed=seed)
    sim = env.unwrapped
    kart = line_search.start_karts(env)
    rng = np.random.default_rng(seed)
    decisions = 0
    for decisions in range(1, 301):
        action = 3 if decisions < 15 else int(rng.choice([0, 1, 2, 3, 3, 3, 4]))
        wall = False
        for _ in range(sim.frame_skip):
            wall |= bool(line_search.step_frame(kart, PAPER[[action]], sim.track, sim.params)[0])
        _, _, terminated, truncated, _ = env.step(action)
        if wall or terminated or truncated:
            break  # the search drops karts at walls; the env slides them along
        k = sim.kart
        assert (kart.x[0], kart.y[0], kart.heading[0], kart.speed[0]) == (
            k.x, k.y, k.heading, k.speed)  # fmt: skip
        assert (kart.index[0], kart.distance[0]) == (sim._index, sim._distance)
    assert decisions > 10


def test_keep_takes_the_furthest_per_cell_and_drops_the_stragglers():
    env = line_search.search_env("farm")
    env.reset(seed=0)
    search = line_search.Search(env, PAPER, per_cell=2, behind=50.0)
    start = line_search.start_karts(env)
    karts = start.take(np.zeros(6, np.int64))
    karts.speed = np.array([10.2, 10.5, 10.9, 15.0, 15.0, 10.1])  # cells 10, 10, 10, 15, 15, 10
    karts.distance = np.array([5.0, 9.0, 7.0, -20.0, 40.0, 1.0])
    kept = sorted(search.keep(karts).tolist())
    assert kept == [1, 2, 4]  # cell 10: the two furthest of four; cell 15: -20 is 60 m behind


def test_a_found_race_drives_in_the_env_in_the_time_found():
    """A one-lap race on farm with a narrow beam: the plan, raced by the race protocol's env,
    finishes in exactly the frames the search counted."""
    env = make_env("farm", obs_size=(32, 32), action_set="paper", start_jitter=True, laps=1)
    env.reset(seed=3)
    plan, frames = line_search.Search(env, PAPER, per_cell=1, speed_cell=4.0).run()
    env.reset(seed=3)
    for i, action in enumerate(plan):
        _, _, terminated, truncated, info = env.step(action)
        assert not truncated
        assert terminated == (i == len(plan) - 1)
    assert info["finished"] and info["race_time"] == pytest.approx(frames * DT)
    assert 20 < frames * DT < 40  # a lap of farm, 552.5 m, at up to 22 m/s
