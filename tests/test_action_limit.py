"""benchmarks/action_limit.py: the expert tuned on a discrete action set."""

from __future__ import annotations

import numpy as np
import pytest
from run_files import load_benchmark

from kartrl.envs.actions import action_set
from kartrl.envs.kart import make_env
from kartrl.evaluate.protocol import race
from kartrl.visualize.frames import ExpertOnActions

action_limit = load_benchmark("action_limit")


def test_the_default_setting_is_the_rounded_expert():
    env = make_env("raceway", obs_size=(32, 32), frame_skip=4, action_set="paper")
    ours = action_limit.ExpertOnSet(action_limit.Setting())
    theirs = ExpertOnActions("paper")
    obs, info = env.reset(seed=5)
    ours.reset(env)
    theirs.reset(env)
    for _ in range(300):
        action = ours.act(obs, info)
        assert action == theirs.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break


class SteadyStick:
    """Stands in for the expert: asks for the same controller every decision."""

    def __init__(self, stick: float):
        self.stick = stick

    def act(self, pose) -> np.ndarray:
        return np.array([self.stick, 0.0, 1.0, 0.0, 0.0], np.float32)


@pytest.mark.parametrize("stick", [15.0, -25.0, 50.0])
def test_error_diffusion_steers_between_the_sets_positions(stick):
    vectors = action_set("paper")[1]
    chosen = {}
    for dither in (False, True):
        agent = action_limit.ExpertOnSet(action_limit.Setting(dither=dither))
        agent.expert = SteadyStick(stick)
        chosen[dither] = [vectors[agent.act(None, {"pose": None}), 0] for _ in range(40)]
    nearest = vectors[np.argmin(np.abs(vectors[:, 0] - stick) + 100 * (1 - vectors[:, 2])), 0]
    assert set(chosen[False]) == {nearest}  # rounding alone never steers in between
    widest = np.clip(stick, -40, 40)  # nor can diffusion steer past the set's widest
    assert abs(np.mean(chosen[True]) - widest) <= 40 / 40 + 1e-6


def test_tuning_keeps_the_fastest_setting_that_finishes():
    settings = [action_limit.Setting(), action_limit.Setting(grip_margin=3.0)]
    setting, time = action_limit.tune("farm", "paper", settings, races=1, seed=100)
    times = [race(action_limit.ExpertOnSet(s), "farm", episodes=1, seed=100).races[0]
             for s in settings]  # fmt: skip
    assert all(r.finished for r in times)
    assert time == pytest.approx(min(r.race_time for r in times))
    assert setting == settings[int(np.argmin([r.race_time for r in times]))]
