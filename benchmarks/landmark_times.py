"""How long a driver takes from each landmark of the lap to the next, and how much of it off road.

Races the expert or DRQN checkpoints on the built-in simulator (the race protocol: greedy, start
jitter, races from seed 0) and sums the race clock spent after each landmark of the lap (the
landmark reached, modulo the track's landmarks per lap) until the next, over every lap of every
race. It prints, per driver, the races finished and for each landmark in ``--landmarks`` the mean
seconds per pass and the share of them off the road. Where a DRQN's seconds pile up beside the
expert's, that is where its race time goes. Under it, for each race it did not finish, the
landmark of the lap it ended after and, over its last 10 s of race clock (the stall rule's
window), the share off the road, the share against a wall and the mean speed (either way):
how it got stuck.

    python benchmarks/landmark_times.py expert runs/RUN/checkpoints/step_01600000.h5 \\
        --track raceway --landmarks 13-17
"""

from __future__ import annotations

import argparse
from collections import Counter

from kartrl.evaluate.agents import SCRIPTED, DRQNAgent, scripted_agent
from kartrl.evaluate.protocol import race

END_WINDOW = 10.0  # seconds of race clock before a DNF: the simulator's stall rule


def landmark_times(
    agent, track: str, races: int, per_lap: int
) -> tuple[int, dict[int, dict], list[dict]]:
    """Races finished of ``races``; per landmark of the lap its passes, the seconds spent after
    it (summed over passes) and the seconds of them off the road; and for each unfinished race
    the landmark of the lap it ended after, with the share of its last ``END_WINDOW`` seconds
    off the road and against a wall, and its mean speed then."""
    spent, off, passes, last = Counter(), Counter(), Counter(), {}
    steps: dict[int, list[tuple[float, bool, bool, float]]] = {}

    def on_step(i: int, info: dict) -> None:
        landmark, clock = int(info["landmark"]) % per_lap, float(info["race_time"])
        off_road, wall = bool(info.get("off_road")), bool(info.get("wall_hit"))
        if i in last:
            before, then = last[i]
            spent[before] += clock - then
            off[before] += (clock - then) * off_road
            passes[before] += before != landmark
        last[i] = (landmark, clock)
        steps.setdefault(i, []).append((clock, off_road, wall, abs(float(info["pose"][3]))))

    summary = race(agent, track, episodes=races, seed=0, on_step=on_step)
    ends = []
    for i, record in enumerate(summary.races):
        if record.finished:
            continue
        tail = [s for s in steps[i] if s[0] > steps[i][-1][0] - END_WINDOW]
        off_road, wall, speed = (sum(s[k] for s in tail) / len(tail) for k in (1, 2, 3))
        ends.append({"landmark": last[i][0], "off_road": off_road, "wall": wall, "speed": speed})
    finished = sum(r.finished for r in summary.races)
    times = {k: {"passes": passes[k], "seconds": spent[k], "off_road": off[k]} for k in spent}
    return finished, times, ends


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("drivers", nargs="+", help="expert, straight, random or DRQN checkpoints")
    parser.add_argument("--track", default="raceway")
    parser.add_argument("--races", type=int, default=5)
    parser.add_argument("--landmarks", default="0-39", help="first-last landmark of the lap")
    parser.add_argument("--per-lap", type=int, default=40, help="the track's landmarks per lap")
    args = parser.parse_args(argv)
    first, last = (int(x) for x in args.landmarks.split("-"))
    for name in args.drivers:
        agent = scripted_agent(name) if name in SCRIPTED else DRQNAgent.load(name)
        finished, times, ends = landmark_times(agent, args.track, args.races, args.per_lap)
        cells = []
        for k in range(first, last + 1):
            t = times.get(k, {"passes": 0, "seconds": 0.0, "off_road": 0.0})
            per_pass = t["seconds"] / max(1, t["passes"])
            share = t["off_road"] / t["seconds"] if t["seconds"] else 0.0
            cells.append(f"{k}: {per_pass:.2f} s ({share:.0%} off)")
        print(f"{name}: {finished}/{args.races} finished | " + " | ".join(cells))
        for end in ends:
            print(f"  not finished: ended after landmark {end['landmark']}; its last "
                  f"{END_WINDOW:.0f} s {end['off_road']:.0%} off the road, {end['wall']:.0%} "
                  f"against a wall, {end['speed']:.1f} m/s")  # fmt: skip


if __name__ == "__main__":
    main()
