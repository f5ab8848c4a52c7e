"""How fast can an action set drive? A beam search over its action sequences, on the kart's physics.

The issue's bar for the paper's five actions is the expert's time plus 10 % (raceway 106 s,
mountain 112 s). The expert tuned on the five actions (``action_limit.py``) takes 117.30 s and
137.86 s there, but a tuned pursuit driver is no bound: the DRQN drove mountain faster than it.
This searches the actions themselves. From the start of race ``s`` (the race protocol's start
jitter of seed ``s``) every kart of the beam tries every action for one decision (``frame_skip``
game frames); karts that touch a wall or stall are dropped; of the rest, the karts furthest along
the track are kept in each cell of (distance from the centre line, speed), ``--per-cell`` per
cell, so that a kart that braked for a bend is not crowded out by one about to miss it. The first
kart to cross the finish line gives the race's action list, which then races seed ``s`` in the
real env through the race protocol: the times printed are the env's, not the search's.

The search steps its karts together in numpy, the same sums as
:func:`kartrl.envs.sim.physics.step_kart` and the env's progress rule, in the same order
(``tests/test_line_search.py`` checks that random drives give the same pose and progress in
both; the nearest centre-line sample is looked for near the last first, see
:func:`progress_index`).
A found race is an existence proof, a time the action set allows; it is not the fastest there
is, and a wider beam may find a faster one.

    python benchmarks/line_search.py --tracks raceway --seeds 0       # one race, about a minute
    python benchmarks/line_search.py --json benchmarks/results/line-search-paper.json

It prints, per track and seed, the race time the search found and the env's time for its action
list, then per track the races finished of the seeds and their mean time, beside the bar.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kartrl.envs.actions import action_set
from kartrl.envs.sim.kart_env import TRACK_WINDOW
from kartrl.envs.sim.physics import DT, STICK_MAX, KartParams
from kartrl.envs.sim.track import (
    MAP_RESOLUTION,
    SAMPLE_SPACING,
    SURFACE_OFFROAD,
    SURFACE_WALL,
    Track,
)
from kartrl.evaluate.protocol import race
from kartrl.visualize.frames import ExpertOnActions

EXPERT_TIMES = {"farm": 78.34, "raceway": 96.67, "mountain": 101.70}
"""The expert's mean race time from seeds 0-9 (``action_limit.py``); the bar is 1.1 times it."""


@dataclass
class Karts:
    """A batch of karts in a race: pose, progress and the stall counter, one entry per kart."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    index: np.ndarray  # nearest centre-line sample
    distance: np.ndarray  # metres along the race
    landmark: np.ndarray  # landmarks reached
    since: np.ndarray  # frames since the last new landmark

    def take(self, rows: np.ndarray) -> Karts:
        return Karts(*(getattr(self, f)[rows] for f in self.__dataclass_fields__))


def start_karts(env) -> Karts:
    """The one kart of ``env``'s race as it stands (after its ``reset``)."""
    sim = env.unwrapped
    k = sim.kart
    one = lambda v, t=np.float64: np.array([v], t)  # noqa: E731
    return Karts(one(k.x), one(k.y), one(k.heading), one(k.speed), one(sim._index, np.int64),
                 one(sim._distance), one(sim._landmark, np.int64),
                 one(sim._since_landmark, np.int64))  # fmt: skip


def surface_at(track: Track, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:meth:`Track.surface_at` for arrays (outside the map is a wall)."""
    col = ((x - track.origin[0]) / MAP_RESOLUTION).astype(np.int64)  # truncates as int() does
    row = ((track.origin[1] - y) / MAP_RESOLUTION).astype(np.int64)
    rows, cols = track.surface.shape
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    out = np.full(x.shape, SURFACE_WALL, np.int64)
    out[inside] = track.surface[row[inside], col[inside]]
    return out


NEAR = 12
"""Centre-line samples searched first either side of a kart's last one (a kart moves under two
a frame); :func:`progress_index` searches the env's whole window (``TRACK_WINDOW``, 40) only
where it cannot rule out a nearer sample beyond."""
BLOCK = 7  # far samples are ruled out a block at a time: (TRACK_WINDOW - NEAR) / 4 per block


def nearest_index(track: Track, x: np.ndarray, y: np.ndarray, around: np.ndarray,
                  window: int) -> np.ndarray:  # fmt: skip
    """:meth:`Track.nearest_index` for arrays, ``window`` samples either side of ``around``
    (the first of equally near samples, as there)."""
    idx = (around[:, None] + np.arange(-window, window + 1)) % len(track.centre)
    d = track.centre[idx] - np.stack([x, y], axis=1)[:, None, :]
    return idx[np.arange(len(x)), np.argmin(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], 1)]


@functools.cache
def _blocks(track: Track) -> tuple[np.ndarray, float]:
    """The far part of the env's window in blocks of ``BLOCK`` samples: each block's middle
    offset, and a radius that holds every sample of a block around its middle (the longest
    step between neighbouring samples, times the steps to the block's end)."""
    far = np.r_[np.arange(-TRACK_WINDOW, -NEAR), np.arange(NEAR + 1, TRACK_WINDOW + 1)]
    middles = far.reshape(-1, BLOCK)[:, BLOCK // 2]
    step = np.linalg.norm(np.diff(track.centre, axis=0, append=track.centre[:1]), axis=1).max()
    return middles, float(step * (BLOCK // 2))


def progress_index(track: Track, x: np.ndarray, y: np.ndarray, around: np.ndarray):
    """The env's nearest sample to each kart within ``TRACK_WINDOW`` of ``around``, exactly,
    searched ``NEAR`` either side first. Its answer c stands where no far sample can be as
    near: every sample of a far block lies within the block's radius r of its middle m, so none
    is nearer than ``|p - c_m| - r``. Where c is at the near edge or a block's bound does not
    clear ``|p - c|``, the whole window is searched."""
    new = nearest_index(track, x, y, around, NEAR)
    n = len(track.centre)
    middles, radius = _blocks(track)
    p = np.stack([x, y], axis=1)
    to_new = np.linalg.norm(p - track.centre[new], axis=1)
    blocks = track.centre[(around[:, None] + middles) % n]
    to_blocks = np.linalg.norm(p[:, None, :] - blocks, axis=2)
    unsure = (to_blocks.min(1) - radius <= to_new + 1e-9) | (
        np.abs((new - around + n // 2) % n - n // 2) == NEAR)  # fmt: skip
    if unsure.any():
        new[unsure] = nearest_index(track, x[unsure], y[unsure], around[unsure], TRACK_WINDOW)
    return new


def step_frame(k: Karts, act: np.ndarray, track: Track, p: KartParams) -> np.ndarray:
    """One game frame for every kart, ``act[i]`` its controller; returns which hit a wall.

    :func:`~kartrl.envs.sim.physics.step_kart` then the env's progress rule, term for term (the
    nearest sample as :func:`progress_index` finds it). A kart that hits a wall is only flagged
    (the search drops it), not slid along the wall.
    """
    stick = np.clip(act[:, 0] / STICK_MAX, -1.0, 1.0)
    gas, brake, hop = act[:, 2] > 0.5, act[:, 3] > 0.5, act[:, 4] > 0.5
    v = k.speed
    top = np.where(surface_at(track, k.x, k.y) == SURFACE_OFFROAD,
                   p.offroad_top_speed, p.top_speed)  # fmt: skip
    braking = np.where(v > 0.5, np.maximum(0.0, v - p.brake * DT),
                       np.maximum(-p.reverse_speed, v - p.reverse_accel * DT))  # fmt: skip
    gassing = np.where(v < 0, np.minimum(0.0, v + p.brake * DT),
                       v + p.accel * np.maximum(0.0, 1.0 - v / p.top_speed) * DT)  # fmt: skip
    v = np.where(brake, braking, np.where(gas, gassing, v))
    coast = ~gas & ~brake
    v = np.where(coast, v - np.copysign(np.minimum(np.abs(v), p.coast_drag * DT), v), v)
    v = np.where(hop, v - np.copysign(np.minimum(np.abs(v), p.hop_drag * DT), v), v)
    v = np.where(v > top, np.maximum(top, v - p.offroad_drag * DT), v)
    gain = np.where(hop, p.hop_steer, 1.0)
    curvature = 1.0 / (p.r_min + np.abs(v) * np.abs(v) / p.grip)
    heading = k.heading + (-stick * gain * curvature * v) * DT
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    nx = k.x + v * np.cos(heading) * DT
    ny = k.y + v * np.sin(heading) * DT
    wall = surface_at(track, nx, ny) == SURFACE_WALL
    k.x, k.y, k.heading, k.speed = nx, ny, heading, v

    n = len(track.centre)  # the env's _advance_progress
    new = progress_index(track, nx, ny, k.index)
    steps = (new - k.index + n // 2) % n - n // 2
    limit = np.abs(v) * DT + 1.0
    k.distance = k.distance + np.clip(steps * SAMPLE_SPACING, -limit, limit)
    k.index = new
    return wall


class Search:
    """The beam search of one race: the kart of ``env``'s current race and its action set."""

    def __init__(self, env, vectors: np.ndarray, per_cell: int = 6, lateral_cell: float = 1.0,
                 speed_cell: float = 1.0, behind: float = 80.0):  # fmt: skip
        sim = env.unwrapped
        self.track, self.params, self.frame_skip = sim.track, sim.params, sim.frame_skip
        self.vectors = np.asarray(vectors, np.float32)
        self.landmark_at = sim._landmark_at
        self.stall_frames = sim.stall_frames
        self.start = start_karts(env)
        self.per_cell, self.lateral_cell, self.speed_cell = per_cell, lateral_cell, speed_cell
        self.behind = behind

    def decide(self, k: Karts) -> tuple[Karts, np.ndarray, np.ndarray]:
        """Every kart tries every action for one decision: the karts after it (in the order
        kart 0's actions, kart 1's, ...), the frame each finished in (0: not finished) and
        whether each is still in the race."""
        m = len(self.vectors)
        rows = np.repeat(np.arange(len(k.x)), m)
        k = k.take(rows)
        act = np.tile(self.vectors, (len(rows) // m, 1))
        alive = np.ones(len(rows), bool)
        finished_at = np.zeros(len(rows), np.int64)
        total = len(self.landmark_at)
        for frame in range(1, self.frame_skip + 1):
            going = alive & (finished_at == 0)
            alive &= ~(step_frame(k, act, self.track, self.params) & going)
            reached = np.searchsorted(self.landmark_at, k.distance, side="right")
            new = reached > k.landmark
            k.since = np.where(new, 0, k.since + 1)
            k.landmark = np.maximum(k.landmark, reached)
            done = going & alive & (k.landmark >= total)
            finished_at[done] = frame
            alive &= ~(going & ~done & (k.since >= self.stall_frames))
        return k, finished_at, alive

    def keep(self, k: Karts) -> np.ndarray:
        """The rows of ``k`` the beam keeps: in each (lateral, speed) cell the ``per_cell``
        furthest along, none more than ``behind`` metres behind the leader."""
        t = self.track.tangent[k.index]
        off = np.stack([k.x, k.y], 1) - self.track.centre[k.index]
        lateral = off[:, 1] * t[:, 0] - off[:, 0] * t[:, 1]  # left of the line > 0
        speed = np.floor(k.speed / self.speed_cell).astype(np.int64)
        span = max(1000, 2 * int(np.abs(speed).max()) + 2)  # the lateral bin first, then speed
        cell = np.floor(lateral / self.lateral_cell).astype(np.int64) * span + speed
        order = np.lexsort((-k.distance, cell))
        first = np.r_[True, cell[order][1:] != cell[order][:-1]]
        start = np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
        chosen = order[np.arange(len(order)) - start < self.per_cell]
        return chosen[k.distance[chosen] >= k.distance.max() - self.behind]

    def run(self, max_decisions: int = 3000) -> tuple[list[int], int]:
        """The action list of the first kart to finish, and its race time in game frames."""
        k = self.start
        parents: list[np.ndarray] = []
        actions: list[np.ndarray] = []
        m = len(self.vectors)
        for decision in range(max_decisions):
            k, finished_at, alive = self.decide(k)
            if finished_at.any():
                win = int(np.flatnonzero(finished_at)[np.argmin(finished_at[finished_at > 0])])
                plan = [win % m]
                row = win // m
                for parent, action in zip(reversed(parents), reversed(actions), strict=True):
                    plan.append(int(action[row]))
                    row = int(parent[row])
                return plan[::-1], decision * self.frame_skip + int(finished_at[win])
            rows = np.flatnonzero(alive)
            if len(rows) == 0:
                raise RuntimeError("every kart of the beam left the race")
            rows = rows[self.keep(k.take(rows))]
            parents.append(rows // m)
            actions.append(rows % m)
            k = k.take(rows)
        raise RuntimeError(f"no kart finished in {max_decisions} decisions")


class PlannedDriver:
    """A race agent that drives a fixed action list (its last action held, should the race go
    on past it)."""

    def __init__(self, plan: list[int], actions: str = "paper", frame_skip: int = 4):
        self.plan, self.actions, self.frame_skip = plan, actions, frame_skip
        self.name = f"line search on the {actions} actions"
        self.step = 0

    def make_env(self, track: str, render_mode: str | None):
        return search_env(track, self.frame_skip, self.actions, render_mode)

    def reset(self, env) -> None:
        self.step = 0

    def act(self, obs, info) -> int:
        action = self.plan[min(self.step, len(self.plan) - 1)]
        self.step += 1
        return action


def search_env(track: str, frame_skip: int = 4, actions: str = "paper",
               render_mode: str | None = None):  # fmt: skip
    """The env the race protocol races the scripted drivers on an action set in (the expert
    rounded to the set's): a small screen nobody reads, the start jitter on."""
    return ExpertOnActions(actions, frame_skip).make_env(track, render_mode)


def parse_seeds(text: str) -> list[int]:
    """``0-9`` (a range, both ends in) or ``0,3,7``."""
    if "-" in text:
        a, b = (int(s) for s in text.split("-"))
        return list(range(a, b + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default="farm,raceway,mountain")
    parser.add_argument("--actions", default="paper")
    parser.add_argument("--seeds", default="0-9", help="races (start jitters), e.g. 0-9 or 0,3")
    parser.add_argument("--per-cell", type=int, default=6, help="karts kept per cell")
    parser.add_argument("--lateral-cell", type=float, default=1.0, help="metres")
    parser.add_argument("--speed-cell", type=float, default=1.0, help="m/s")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    seeds = parse_seeds(args.seeds)

    vectors = action_set(args.actions)[1]
    out = {"actions": args.actions, "per_cell": args.per_cell, "lateral_cell": args.lateral_cell,
           "speed_cell": args.speed_cell, "seeds": seeds, "tracks": {}}  # fmt: skip
    for track in args.tracks.split(","):
        plans, found, spent = [], [], []
        for seed in seeds:
            env = search_env(track, actions=args.actions)
            env.reset(seed=seed)
            began = time.perf_counter()
            search = Search(env, vectors, args.per_cell, args.lateral_cell, args.speed_cell)
            plan, frames = search.run()
            plans.append(plan)
            found.append(round(frames * DT, 2))
            spent.append(round(time.perf_counter() - began))
            env.close()
            print(f"{track:9s} seed {seed}: found {frames * DT:.2f} s, {len(plan)} decisions, "
                  f"{spent[-1]} s of search", flush=True)  # fmt: skip
        records = []
        for seed, plan in zip(seeds, plans, strict=True):  # each plan races its own seed
            records.append(race(PlannedDriver(plan, args.actions), track, 1, seed).races[0])
        times = [r.race_time for r in records if r.finished]
        bar = round(1.1 * EXPERT_TIMES[track], 2)
        mean = round(float(np.mean(times)), 2) if times else None
        raced = [round(r.race_time, 2) if r.finished else None for r in records]
        out["tracks"][track] = {"found": found, "raced": raced, "finished": len(times),
                                "races": len(seeds), "mean_time": mean, "bar": bar,
                                "search_seconds": spent, "plans": plans}  # fmt: skip
        for seed, f, r in zip(seeds, found, records, strict=True):
            result = f"{r.race_time:.2f} s" if r.finished else "not finished"
            print(f"{track:9s} seed {seed}: the env races its plan in {result} (search {f} s)")
        print(f"{track:9s} {len(times)}/{len(seeds)} finished, mean {mean} s; the bar {bar} s")
    if args.json:
        args.json.write_text(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
