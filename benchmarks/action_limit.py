"""How fast can the paper's five actions drive? The expert, tuned on them, on every track.

The issue's bar for the paper's actions is the expert's time plus 10 % (farm 86 s, raceway
106 s, mountain 112 s). The expert drives the raw controller: any stick, gas and brake. The
paper's five actions steer at most half stick and brake only with B, which neither steers nor
gives gas, each decision held for 4 frames. How much of the gap is the actions' and how much
the learning's? Here the expert is rounded to the actions, as ``explore_cost.py`` does, and
its settings searched: the grip it plans its bend speeds with, its pure-pursuit look-ahead,
the braking it plans with, and whether the rounding error of the stick is carried to the next
decision (error diffusion: steering between two of the set's positions by alternating them).
Each setting races seeds 100+ (tuning seeds); the fastest that finishes all of them then races
seeds 0-9, beside the rounded expert with its own settings and the expert itself.

    python benchmarks/action_limit.py                        # all tracks, the paper's actions
    python benchmarks/action_limit.py --tracks raceway --json raceway.json
    python benchmarks/action_limit.py --actions fine         # the fine set's nine positions

It prints, per track: the expert, the rounded expert and the tuned one (its settings), races
finished from seeds 0-9 and their mean time, and the bar.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from kartrl.baselines import ExpertDriver
from kartrl.evaluate.agents import scripted_agent
from kartrl.evaluate.protocol import race
from kartrl.visualize.frames import ExpertOnActions, nearest_action


@dataclass(frozen=True)
class Setting:
    """The expert's settings on a discrete action set (the rounded expert's are the defaults)."""

    grip_margin: float = 0.95
    lookahead: tuple[float, float] = (4.0, 0.4)
    brake_margin: float = 0.8
    dither: bool = False

    def label(self) -> str:
        a, b = self.lookahead
        rounding = "error diffusion" if self.dither else "nearest"
        return (f"grip {self.grip_margin:g}, look-ahead {a:g} + {b:g}·v m, "
                f"braking {self.brake_margin:g}, {rounding}")  # fmt: skip


class ExpertOnSet(ExpertOnActions):
    """A race agent: the expert with ``setting``, its controller rounded to ``actions``.

    It plans its bend speeds for the set's widest steering (half stick for the paper's five).
    With ``setting.dither`` the stick's rounding error is added to the next decision's stick.
    """

    def __init__(self, setting: Setting, actions: str = "paper", frame_skip: int = 4):
        super().__init__(actions, frame_skip)
        self.setting = setting
        self.max_stick = float(np.abs(self.vectors[:, 0]).max()) / 80.0
        self.name = f"expert on the {actions} actions"
        self.carry = 0.0

    def reset(self, env) -> None:
        sim, s = env.unwrapped, self.setting
        self.expert = ExpertDriver(sim.track, sim.params, lookahead=s.lookahead,
                                   grip_margin=s.grip_margin, max_stick=self.max_stick,
                                   brake_margin=s.brake_margin)  # fmt: skip
        self.expert.reset()
        self.carry = 0.0

    def act(self, obs, info) -> int:
        controller = self.expert.act(info["pose"]).copy()
        if not self.setting.dither:
            return nearest_action(controller, self.vectors)
        controller[0] += self.carry
        action = nearest_action(controller, self.vectors)
        widest = 80.0 * self.max_stick
        self.carry = float(np.clip(controller[0] - self.vectors[action, 0], -widest, widest))
        return action


def grid(grips: list[float], lookaheads: list[tuple[float, float]], brakes: list[float]):
    """Every setting of the search, error diffusion on and off."""
    for g, look, b, d in itertools.product(grips, lookaheads, brakes, (False, True)):
        yield Setting(grip_margin=g, lookahead=look, brake_margin=b, dither=d)


def tune(track: str, actions: str, settings, races: int, seed: int) -> tuple[Setting, float]:
    """The fastest setting that finishes all ``races`` from ``seed`` on, and its mean time
    (a setting stops at its first race not finished)."""
    best: tuple[Setting, float] | None = None
    for setting in settings:
        agent, times = ExpertOnSet(setting, actions), []
        for i in range(races):
            record = race(agent, track, episodes=1, seed=seed + i).races[0]
            if not record.finished:
                break
            times.append(record.race_time)
        else:
            if best is None or np.mean(times) < best[1]:
                best = (setting, float(np.mean(times)))
    if best is None:
        raise SystemExit(f"{track}: no setting finished all {races} tuning races")
    return best


def row(agent, track: str, races: int) -> dict:
    summary = race(agent, track, episodes=races, seed=0)
    times = summary.finished_times
    return {"finished": len(times), "races": races,
            "mean_time": round(float(np.mean(times)), 2) if times else None}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default="farm,raceway,mountain")
    parser.add_argument("--actions", default="paper", help="the action set to round to")
    parser.add_argument("--grip", default="0.9,1.0,1.1,1.25,1.4", help="grip margins")
    parser.add_argument("--lookahead", default="4:0.4,3:0.3,5:0.5", help="a:b, look-ahead a + b·v")
    parser.add_argument("--braking", default="0.8,1.0", help="braking margins")
    parser.add_argument("--tune-races", type=int, default=2, help="tuning races, seeds 100+")
    parser.add_argument("--races", type=int, default=10, help="races reported, seeds 0 to N-1")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    lookaheads = [tuple(float(x) for x in la.split(":")) for la in args.lookahead.split(",")]
    settings = list(grid([float(g) for g in args.grip.split(",")], lookaheads,
                         [float(b) for b in args.braking.split(",")]))  # fmt: skip

    out = {"actions": args.actions, "settings_searched": len(settings),
           "tune_races": args.tune_races, "tune_seeds_from": 100, "tracks": {}}  # fmt: skip
    for track in args.tracks.split(","):
        setting, tune_time = tune(track, args.actions, settings, args.tune_races, seed=100)
        expert = row(scripted_agent("expert"), track, args.races)
        rounded = row(ExpertOnSet(Setting(), args.actions), track, args.races)
        tuned = row(ExpertOnSet(setting, args.actions), track, args.races)
        bar = round(1.1 * expert["mean_time"], 2) if expert["mean_time"] else None
        out["tracks"][track] = {"expert": expert, "rounded": rounded, "tuned": tuned, "bar": bar,
                                "tuned_setting": asdict(setting),
                                "tuned_on_tuning_seeds": round(tune_time, 2)}  # fmt: skip
        for name, r in (("expert", expert), ("rounded expert", rounded), ("tuned expert", tuned)):
            time = f"{r['mean_time']:.2f} s" if r["mean_time"] is not None else "-"
            print(f"{track:9s} {name:15s} {r['finished']:2d}/{r['races']} finished  {time}")
        print(f"{track:9s} tuned: {setting.label()}; the bar (expert + 10 %): {bar} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
