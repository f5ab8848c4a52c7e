"""benchmarks/landmark_times.py: the race clock from each landmark of the lap to the next."""

from __future__ import annotations

import pytest
from run_files import load_benchmark

from kartrl.evaluate.agents import make_race_agent

landmark_times = load_benchmark("landmark_times")


def test_the_experts_race_clock_splits_into_three_passes_of_every_landmark():
    finished, times, ends = landmark_times.landmark_times(
        make_race_agent("expert", "raceway"), "raceway", races=1, per_lap=40
    )
    assert finished == 1 and ends == []
    assert sorted(times) == list(range(40))
    assert all(t["passes"] == 3 for t in times.values())  # three laps
    total = sum(t["seconds"] for t in times.values())
    assert 90.0 < total < 100.0  # the expert's 96.67 s, less the clock before the first step
    # it takes the hairpin (after landmark 15) on the road, slower than the straight before it
    hairpin, straight = times[15], times[5]
    assert hairpin["off_road"] == 0.0
    assert hairpin["seconds"] > straight["seconds"]


def test_a_race_not_finished_reports_where_it_ended_and_how_it_was_stuck():
    # full gas, no steering: down raceway's long straight, off the road at the hairpin
    finished, times, ends = landmark_times.landmark_times(
        make_race_agent("straight", "raceway"), "raceway", races=1, per_lap=40
    )
    assert finished == 0 and len(ends) == 1
    (end,) = ends
    assert end["landmark"] == max(times)  # the landmark it got to last
    assert 13 <= end["landmark"] <= 16 and times[end["landmark"]]["passes"] == 0
    assert end["off_road"] + end["wall"] > 0.5  # stuck off the road or against the fence
    assert 0.0 <= end["speed"] < 6.5  # no faster than the kart goes off the road


def test_main_prints_a_cell_per_landmark_asked_for(capsys):
    landmark_times.main(["expert", "--track", "raceway", "--races", "1", "--landmarks", "14-16"])
    line = capsys.readouterr().out.strip()
    assert line.startswith("expert: 1/1 finished | 14: ")
    cells = line.split(" | ")[1:]
    assert [c.split(":")[0] for c in cells] == ["14", "15", "16"]
    assert all(c.endswith("(0% off)") for c in cells)
    with pytest.raises(SystemExit):
        landmark_times.main([])  # a driver is required
