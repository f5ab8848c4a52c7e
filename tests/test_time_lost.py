"""benchmarks/time_lost.py: where a driver loses time, stretch by stretch, against a plan."""

from __future__ import annotations

import numpy as np
import pytest
from run_files import load_benchmark

time_lost = load_benchmark("time_lost")


def test_per_stretch_counts_each_steps_time_where_it_ended():
    t = time_lost.Trace(
        time=np.array([1.0, 2.0, 2.5, 4.0, 5.0, 7.0]),
        position=np.array([0.1, 0.3, 0.6, 0.9, 1.2, 1.95]),  # two laps, stretches of 0.5
        off_road=np.array([False, True, False, False, True, True]),
        xy=np.zeros((6, 2)),
        actions=np.array([0, 1, 1, 3, 4, 0]),
        laps=2,
        finished=True,
    )
    seconds, off = time_lost.per_stretch(t, 2)
    # stretch 0 ends steps 1, 2 and 5 (1 + 1 + 1 s), stretch 1 steps 3, 4 and 6 (0.5 + 1.5 + 2 s)
    np.testing.assert_allclose(seconds, [3.0 / 2, 4.0 / 2])
    np.testing.assert_allclose(off, [2.0 / 2, 2.0 / 2])
    assert seconds.sum() * t.laps == t.time[-1]
    shares = time_lost.action_shares([t], ["a", "b", "c", "d", "e"])
    assert shares == {"a": 0.333, "b": 0.333, "c": 0.0, "d": 0.167, "e": 0.167}


def test_a_plan_raced_twice_loses_nothing_and_its_stretches_add_up_to_its_race():
    actions, plans = time_lost.plans_for("farm")
    driver = time_lost.PlannedDriver(plans[0], actions)
    assert time_lost.action_names(driver) == ["left", "right", "backwards", "straight", "brake"]
    t = time_lost.trace(driver, "farm", 0)
    assert t.finished and t.laps == 3
    np.testing.assert_array_equal(t.actions, plans[0][: len(t.actions)])
    assert time_lost.per_stretch(t, 20)[0].sum() * t.laps == pytest.approx(t.time[-1])
    again = time_lost.trace(time_lost.PlannedDriver(plans[0], actions), "farm", 0)
    result = time_lost.compare([t], [again], 20)
    assert result["lost"] == [0.0] * 20
    assert result["driver_times"] == result["search_times"] == [round(float(t.time[-1]), 2)]


def test_the_step_over_the_finish_counts_in_the_last_stretch_and_dnfs_are_left_out():
    def one_lap(times, finished=True):
        return time_lost.Trace(
            time=np.array(times), position=np.array([0.25, 0.75, 1.0]), off_road=np.zeros(3, bool),
            xy=np.zeros((3, 2)), actions=np.array([0, 0, 0]), laps=1, finished=finished,
        )  # fmt: skip

    seconds, _ = time_lost.per_stretch(one_lap([1.0, 2.0, 3.0]), 2)
    np.testing.assert_allclose(seconds, [1.0, 2.0])  # the finish is the end of stretch 1
    result = time_lost.compare([one_lap([1.0, 2.0, 3.0]), one_lap([9.0, 30.0, 60.0], False)],
                               [one_lap([1.0, 1.5, 2.0])], 2)  # fmt: skip
    assert result["lost"] == [0.0, 1.0]
    assert result["driver_times"] == [3.0, None]
    with pytest.raises(SystemExit, match="finished none"):
        time_lost.compare([one_lap([1.0, 2.0, 3.0], False)], [one_lap([1.0, 1.5, 2.0])], 2)


def test_drivers_on_the_raw_controller_have_no_action_names():
    from kartrl.evaluate.agents import make_race_agent

    assert time_lost.action_names(make_race_agent("supervised", "farm")) is None
    assert time_lost.action_names(make_race_agent("expert", "farm")) is None
    assert time_lost.action_names(make_race_agent("drqn", "farm"))[3] == "straight"


def test_seeds_are_a_range_or_a_list():
    assert time_lost.parse_seeds("0-2") == [0, 1, 2]
    assert time_lost.parse_seeds("4,1") == [4, 1]


def test_a_track_the_search_has_not_driven_is_a_clear_error(tmp_path):
    path = tmp_path / "plans.json"
    path.write_text('{"actions": "paper", "seeds": [0], "tracks": {"farm": {"plans": [[3]]}}}')
    with pytest.raises(SystemExit, match="no search on mountain"):
        time_lost.plans_for("mountain", path)
