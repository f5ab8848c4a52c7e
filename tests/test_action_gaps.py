"""benchmarks/action_gaps.py: the gaps between a DRQN's Q values, stretch by stretch."""

from __future__ import annotations

import numpy as np
import pytest
from run_files import load_benchmark

action_gaps = load_benchmark("action_gaps")
time_lost = load_benchmark("time_lost")


def race(q, position):
    n = len(q)
    return time_lost.Trace(
        time=np.arange(1.0, n + 1), position=np.array(position), off_road=np.zeros(n, bool),
        xy=np.zeros((n, 2)), actions=np.array(q).argmax(1), laps=1, finished=True,
        q=np.array(q, np.float64),
    )  # fmt: skip


def test_gaps_are_means_per_stretch_of_best_minus_each_action():
    one = race([[3.0, 1.0, 2.5], [2.0, 2.0, 0.0], [5.0, 4.0, 1.0]], [0.1, 0.3, 0.7])
    two = race([[0.0, 1.0, 0.5]], [0.9])
    result = action_gaps.gaps([one, two], 2)
    assert result["decisions"] == [2, 2]
    assert result["best"] == pytest.approx([2.5, 3.0])
    assert result["runner_up_gap"] == pytest.approx([(0.5 + 0.0) / 2, (1.0 + 0.5) / 2])
    assert result["gap"][0] == pytest.approx([0.0, (0.0 + 1.0) / 2])  # best in all but the last
    assert result["gap"][1] == pytest.approx([(2.0 + 0.0) / 2, (1.0 + 0.0) / 2])
    assert result["gap"][2] == pytest.approx([(0.5 + 2.0) / 2, (4.0 + 0.5) / 2])
    # the best value's move from the decision before, within each race (0 at a race's start)
    assert result["best_move"] == pytest.approx([(0 + 1.0) / 2, (3.0 + 0) / 2])


def test_a_driver_without_q_values_or_an_empty_stretch_is_a_clear_error():
    empty = race([[1.0, 0.0]], [0.1])
    with pytest.raises(SystemExit, match="no decisions"):
        action_gaps.gaps([empty], 2)
    empty.q = np.zeros((0, 0))
    with pytest.raises(SystemExit, match="no Q values"):
        action_gaps.gaps([empty], 1)


def test_a_shipped_drqn_race_records_one_q_row_per_decision():
    from kartrl.evaluate.agents import make_race_agent

    agent = make_race_agent("drqn", "farm")
    t = time_lost.trace(agent, "farm", 0)
    assert t.q.shape == (len(t.actions), 5)
    np.testing.assert_array_equal(t.q.argmax(1), t.actions)  # greedy: the best Q is the action
    result = action_gaps.gaps([t], 20)
    assert sum(result["decisions"]) == len(t.actions) and min(result["runner_up_gap"]) >= 0
