"""The expert driver and the race protocol on scripted drivers with known outcomes."""

import pytest

from kartrl.envs.sim.track import TRACK_NAMES
from kartrl.evaluate.agents import scripted_agent
from kartrl.evaluate.protocol import RaceRecord, RaceSummary, race


@pytest.fixture(scope="module")
def expert_results():
    return {t: race(scripted_agent("expert"), t, episodes=2, seed=0) for t in TRACK_NAMES}


def test_expert_finishes_every_race_in_one_to_three_minutes(expert_results):
    for summary in expert_results.values():
        assert summary.dnf == 0
        for record in summary.races:
            assert record.finished and 60 <= record.race_time <= 180
            assert record.landmarks == 120


def test_farm_is_easiest_and_mountain_hardest(expert_results):
    t = {name: s.mean_time for name, s in expert_results.items()}
    assert t["farm"] < t["raceway"] < t["mountain"]


@pytest.mark.parametrize("agent", ["straight", "random"])
def test_unskilled_drivers_never_finish(agent):
    for track in TRACK_NAMES:
        summary = race(scripted_agent(agent), track, episodes=2, seed=0)
        assert summary.dnf == 2 and summary.mean_time is None


def test_summary_excludes_dnf_from_mean_and_counts_it():
    s = RaceSummary(
        "farm",
        "test",
        [
            RaceRecord(True, False, 90.0, 1.0, 60, 10),
            RaceRecord(False, True, 30.0, 1.0, 5, 10),
            RaceRecord(True, False, 100.0, 1.0, 60, 10),
        ],
    )
    assert s.mean_time == pytest.approx(95.0) and s.dnf == 1
    d = s.to_dict()
    assert d["races"][1] == {
        "finished": False,
        "dnf": True,
        "race_time": 30.0,
        "reward": 1.0,
        "landmarks": 5,
        "steps": 10,
        "laps": 0,
    }
