"""Where does a driver lose its time? Seconds a lap in each stretch, beside the search's lines.

``line_search.py`` found, for each race of seeds 0-9, an action list that drives the paper's five
actions round the track (on average under the issue's bar on every track). This races a driver
(the track's shipped DRQN unless told otherwise) and those action lists from the same seeds, cuts
each lap into ``--stretches`` equal lengths of centre line, and sums per stretch the seconds each
spends there a lap (over the race's laps, then the mean over the seeds; races a driver does not
finish are left out, their times printed as None), with the share of that time off the road. A
driver as fast as the search's lines everywhere but in two stretches has two bends to learn, not
a lap.

    python benchmarks/time_lost.py --track raceway --seeds 0-2
    python benchmarks/time_lost.py --track mountain --seeds 0-2 --plot docs/images/lost-mountain.png

It prints one row per stretch: the driver's seconds a lap and the search's, the difference (time
lost, positive where the driver is slower) and the off-road shares, then the lap totals. With
``--plot`` it draws the track with both drivers' second laps from the first seed, and the
stretches where the driver loses more than ``--mark`` seconds a lap labelled with the loss.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kartrl.envs.actions import action_set
from kartrl.evaluate.agents import make_race_agent
from kartrl.evaluate.protocol import run_episode

sys.path.insert(0, str(Path(__file__).parent))
from line_search import PlannedDriver, parse_seeds  # noqa: E402

RESULTS = Path(__file__).parent / "results"
PLANS = {"farm": RESULTS / "line-search-paper-farm.json"}
"""Where each track's searched action lists are (any other track: line-search-paper.json)."""


@dataclass
class Trace:
    """One race, step by step: the race clock, the position along the race (laps, from 0 to the
    race's laps), whether the kart was off the road, where it was, the action it took (an
    index into its action set; empty for drivers on the raw controller) and the Q values it
    chose from (``(steps, actions)``; empty for drivers without them)."""

    time: np.ndarray
    position: np.ndarray
    off_road: np.ndarray
    xy: np.ndarray
    actions: np.ndarray
    laps: int
    finished: bool
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def trace(agent, track: str, seed: int) -> Trace:
    """Race ``agent`` once from ``seed`` in its own env (the race protocol's episode), recording
    every step."""
    rows: list[dict] = []
    actions: list = []
    qs: list = []

    def keep(obs, action, reward, info):
        actions.append(action)
        rows.append(info)
        qs.append(getattr(agent, "last_q", None))  # a DRQN's, of the decision just taken

    env = agent.make_env(track, None)
    try:
        record = run_episode(agent, env, seed, on_step=keep)
    finally:
        env.close()
    laps = int(rows[0]["laps"])
    discrete = all(np.ndim(a) == 0 for a in actions)
    return Trace(
        time=np.array([r["race_time"] for r in rows]),
        position=np.array([r["progress"] * laps for r in rows]),
        off_road=np.array([bool(r["off_road"]) for r in rows]),
        xy=np.array([r["pose"][:2] for r in rows]),
        actions=np.array(actions if discrete else [], np.int64),
        laps=laps,
        finished=record.finished,
        q=np.array(qs, np.float64) if all(q is not None for q in qs) else np.zeros((0, 0)),
    )


def stretch_of(t: Trace, stretches: int) -> np.ndarray:
    """The stretch (0 .. ``stretches - 1``) of the lap each step of ``t`` ended in."""
    lap = np.minimum(t.position, t.laps - 1e-9) % 1.0  # the step over the finish: the last lap's
    return np.minimum((lap * stretches).astype(int), stretches - 1)


def per_stretch(t: Trace, stretches: int) -> tuple[np.ndarray, np.ndarray]:
    """Seconds a lap spent in each of ``stretches`` equal stretches of the lap, and seconds a lap
    off the road there. Each step's time (from the step before) counts where the step ended."""
    dt = np.diff(t.time, prepend=0.0)
    where = stretch_of(t, stretches)
    seconds = np.bincount(where, weights=dt, minlength=stretches) / t.laps
    off = np.bincount(where, weights=dt * t.off_road, minlength=stretches) / t.laps
    return seconds, off


def action_shares(traces: list[Trace], names: list[str]) -> dict[str, float]:
    """The share of each action over all the races' decisions."""
    counts = np.bincount(np.concatenate([t.actions for t in traces]), minlength=len(names))
    return {n: round(float(c / counts.sum()), 3) for n, c in zip(names, counts, strict=True)}


def action_names(agent) -> list[str] | None:
    """The names of a discrete agent's actions: a DRQN's from its config, a plan's own (None
    for the others, the supervised model's among them, which steer on the raw controller)."""
    config = getattr(agent, "config", None)
    if config is not None:
        name = getattr(getattr(config, "env", None), "action_set", None)
    else:
        name = getattr(agent, "actions", None)
    return action_set(name)[0] if isinstance(name, str) else None


def plans_for(track: str, path: Path | None = None) -> tuple[str, dict[int, list[int]]]:
    """The search's action set and its action list per race seed for ``track``."""
    path = path or PLANS.get(track, RESULTS / "line-search-paper.json")
    found = json.loads(path.read_text())
    if track not in found["tracks"]:
        raise SystemExit(f"{path} has no search on {track}; run benchmarks/line_search.py")
    return found["actions"], dict(zip(found["seeds"], found["tracks"][track]["plans"], strict=True))


def compare(driver: list[Trace], search: list[Trace], stretches: int) -> dict:
    """Mean seconds a lap per stretch for the driver and the search, and their off-road time,
    over the races each finished (an unfinished race has no laps to share its time among)."""
    if not any(t.finished for t in driver) or not any(t.finished for t in search):
        raise SystemExit("a driver finished none of its races: there are no laps to compare")
    d = [per_stretch(t, stretches) for t in driver if t.finished]
    s = [per_stretch(t, stretches) for t in search if t.finished]
    driver_s, search_s = np.mean([x[0] for x in d], 0), np.mean([x[0] for x in s], 0)
    return {
        "driver": driver_s.round(3).tolist(),
        "search": search_s.round(3).tolist(),
        "lost": (driver_s - search_s).round(3).tolist(),
        "driver_off_road": np.mean([x[1] for x in d], 0).round(3).tolist(),
        "search_off_road": np.mean([x[1] for x in s], 0).round(3).tolist(),
        "driver_times": [round(float(t.time[-1]), 2) if t.finished else None for t in driver],
        "search_times": [round(float(t.time[-1]), 2) if t.finished else None for t in search],
    }


def plot(track: str, driver: Trace, search: Trace, result: dict, mark: float, out: Path,
         label: str) -> None:  # fmt: skip
    """The track's ground, both second laps, and the stretches that cost over ``mark`` seconds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kartrl.envs.sim.texture import ground_texture
    from kartrl.envs.sim.track import MAP_RESOLUTION, load_track

    t = load_track(track)
    tex = ground_texture(track)
    rows, cols = tex.shape[:2]
    extent = [t.origin[0], t.origin[0] + cols * MAP_RESOLUTION,
              t.origin[1] - rows * MAP_RESOLUTION, t.origin[1]]  # fmt: skip
    fig, ax = plt.subplots(figsize=(8, 8 * rows / cols))
    ax.imshow(tex, extent=extent, alpha=0.55)
    for tr, colour, name in ((search, "tab:blue", "search's line"), (driver, "tab:red", label)):
        lap2 = (tr.position >= 1) & (tr.position < 2)
        ax.plot(*tr.xy[lap2].T, color=colour, lw=1.4, label=f"{name}, lap 2")
    n = len(result["lost"])
    for k, lost in enumerate(result["lost"]):
        start = int(k / n * len(t.centre))  # a tick across the road where stretch k begins
        normal = np.array([-t.tangent[start][1], t.tangent[start][0]]) * t.road_width / 2
        ax.plot(*np.stack([t.centre[start] - normal, t.centre[start] + normal]).T, "k-", lw=1)
        x, y = t.centre[int((k + 0.5) / n * len(t.centre))]
        if lost > mark:
            ax.annotate(f"{k}: +{lost:.1f} s", (x, y), fontsize=9, weight="bold",
                        bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})  # fmt: skip
    total = sum(result["driver"]) - sum(result["search"])
    ax.set_title(f"{track}: {label} against the search's lines, {total:+.1f} s a lap")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_axis_off()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def race_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a script that races one driver from some seeds and cuts its laps into
    stretches: ``--track``, ``--agent``, ``--checkpoint``, ``--seeds``, ``--stretches``."""
    parser.add_argument("--track", default="raceway")
    parser.add_argument("--agent", default="drqn", help="a `kartrl race` agent")
    parser.add_argument("--checkpoint", help="its model (default: the track's shipped one)")
    parser.add_argument("--seeds", default="0-2", help="races, e.g. 0-9 or 0,3")
    parser.add_argument("--stretches", type=int, default=20, help="per lap")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    race_arguments(parser)
    parser.add_argument("--plans", type=Path, help="line_search.py's JSON (default: results/)")
    parser.add_argument("--mark", type=float, default=0.5, help="label losses over this (s)")
    parser.add_argument("--plot", type=Path, help="draw the track and the losses here (PNG)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()

    seeds = parse_seeds(args.seeds)
    plan_actions, plans = plans_for(args.track, args.plans)
    missing = [s for s in seeds if s not in plans]
    if missing:
        raise SystemExit(f"no searched action list for seeds {missing} on {args.track}")
    agent = make_race_agent(args.agent, args.track, args.checkpoint)
    driver = [trace(agent, args.track, s) for s in seeds]
    search = [trace(PlannedDriver(plans[s], plan_actions), args.track, s) for s in seeds]
    result = compare(driver, search, args.stretches)
    names = action_names(agent)
    if names is not None and all(len(t.actions) for t in driver):
        result["driver_actions"] = action_shares(driver, names)
    result["search_actions"] = action_shares(search, action_set(plan_actions)[0])

    print(f"{args.track}, seeds {args.seeds}: {agent.name} against the search's lines")
    print("stretch  driver s  search s    lost s  off road: driver  search")
    for k in range(args.stretches):
        print(f"{k:7d}  {result['driver'][k]:8.2f}  {result['search'][k]:8.2f}  "
              f"{result['lost'][k]:+8.2f}  {result['driver_off_road'][k]:14.2f}  "
              f"{result['search_off_road'][k]:6.2f}")  # fmt: skip
    lap_d, lap_s = sum(result["driver"]), sum(result["search"])
    print(
        f"    lap  {lap_d:8.2f}  {lap_s:8.2f}  {lap_d - lap_s:+8.2f}  "
        f"{sum(result['driver_off_road']):14.2f}  {sum(result['search_off_road']):6.2f}"
    )
    print(f"race times: {agent.name} {result['driver_times']}, search {result['search_times']}")
    for who in ("driver", "search"):
        if f"{who}_actions" in result:
            shares = ", ".join(f"{n} {v:.1%}" for n, v in result[f"{who}_actions"].items())
            print(f"actions, {who}: {shares}")
    if args.plot:
        plot(args.track, driver[0], search[0], result, args.mark, args.plot, agent.name)
        print(f"wrote {args.plot}")
    if args.json:
        out = {"track": args.track, "agent": agent.name, "checkpoint": args.checkpoint,
               "seeds": seeds, "stretches": args.stretches, **result}  # fmt: skip
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
