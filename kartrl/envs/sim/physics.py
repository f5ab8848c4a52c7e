"""Kart dynamics on a 30 Hz game clock.

The kart is a point with a heading and a signed speed along it (no side slip), which is how
kart games feel at this scale. One call of :func:`step_kart` advances one game frame:

* **A (gas)** accelerates towards the surface's top speed, less as the kart nears it.
* **B** brakes while the kart rolls forward; once it is (nearly) stopped, holding B reverses.
* **R** (the hop/drift button) tightens the steering and scrubs speed: on its own it is the
  paper's "brake".
* **Stick x** steers; the tightest turn radius grows with speed (``r_min + v²/grip``), so
  steering tightens at low speed and a stopped kart cannot turn.
* **Off-road** lowers the top speed and drags the kart down to it; **walls** stop the kart:
  the part of its motion into the wall is removed, a head-on hit stops it dead, a glancing
  one scrapes along the wall at reduced speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from kartrl.envs.sim.track import SURFACE_OFFROAD, SURFACE_WALL, Track

DT = 1.0 / 30.0  # seconds per game frame
STICK_MAX = 80.0


@dataclass(frozen=True)
class KartParams:
    """Handling constants (SI units)."""

    top_speed: float = 22.0  # m/s on the road
    offroad_top_speed: float = 6.0  # m/s off the road (grass, sand)
    accel: float = 9.0  # m/s² from standstill with full gas
    brake: float = 20.0  # m/s² with B while rolling forwards
    reverse_speed: float = 6.0  # m/s, top speed backwards
    reverse_accel: float = 5.0  # m/s²
    coast_drag: float = 1.2  # m/s² with no pedal
    offroad_drag: float = 30.0  # m/s² while faster than the off-road top speed
    hop_drag: float = 4.0  # m/s² while R is held
    hop_steer: float = 1.35  # steering gain while R is held
    r_min: float = 3.5  # m, tightest radius at walking pace
    grip: float = 20.0  # m/s², lateral grip: radius grows by v²/grip
    wall_scrape: float = 0.3  # fraction of speed kept sliding along a wall


@dataclass
class KartState:
    """The kart's true pose. ``heading`` in radians (0 = +x, counter-clockwise)."""

    x: float
    y: float
    heading: float
    speed: float = 0.0
    steer: float = 0.0  # last stick x as -1..1, for the sprite
    wall_hit: bool = False


def max_curvature(speed: float, params: KartParams) -> float:
    """Tightest curvature (1/m) the kart can hold at ``speed``."""
    return 1.0 / (params.r_min + speed * speed / params.grip)


def step_kart(state: KartState, action, track: Track, params: KartParams) -> int:
    """Advance ``state`` by one game frame under ``action`` = [stick x, stick y, A, B, R].

    Returns the surface code under the kart after the move. Stick y is read only as in
    Mario Kart 64: it does not drive the kart (B reverses).
    """
    stick_x = max(-1.0, min(1.0, float(action[0]) / STICK_MAX))
    gas, brake, hop = float(action[2]) > 0.5, float(action[3]) > 0.5, float(action[4]) > 0.5
    v = state.speed
    surface = track.surface_at(state.x, state.y)
    top = params.offroad_top_speed if surface == SURFACE_OFFROAD else params.top_speed

    if brake:
        if v > 0.5:
            v = max(0.0, v - params.brake * DT)
        else:
            v = max(-params.reverse_speed, v - params.reverse_accel * DT)
    elif gas:
        if v < 0:
            v = min(0.0, v + params.brake * DT)
        else:
            v += params.accel * max(0.0, 1.0 - v / params.top_speed) * DT
    if not gas and not brake:
        v -= math.copysign(min(abs(v), params.coast_drag * DT), v)
    if hop:
        v -= math.copysign(min(abs(v), params.hop_drag * DT), v)
    if v > top:  # off-road (or any surface slower than the kart) drags it down
        v = max(top, v - params.offroad_drag * DT)

    gain = params.hop_steer if hop else 1.0
    # stick right turns right: heading decreases (counter-clockwise is positive)
    yaw_rate = -stick_x * gain * max_curvature(abs(v), params) * v
    heading = state.heading + yaw_rate * DT
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    dx, dy = v * math.cos(heading) * DT, v * math.sin(heading) * DT
    nx, ny = state.x + dx, state.y + dy
    wall_hit = False
    if track.surface_at(nx, ny) == SURFACE_WALL:
        wall_hit = True
        # normal pointing from the wall back towards the centre line
        i = track.nearest_index(state.x, state.y)
        cx, cy = track.centre[i]
        n_x, n_y = cx - state.x, cy - state.y
        norm = math.hypot(n_x, n_y) or 1.0
        n_x, n_y = n_x / norm, n_y / norm
        into = dx * n_x + dy * n_y
        if into < 0:  # remove the motion into the wall
            dx, dy = dx - into * n_x, dy - into * n_y
        nx, ny = state.x + dx, state.y + dy
        moved = math.hypot(dx, dy)
        if track.surface_at(nx, ny) == SURFACE_WALL or moved < 1e-9:
            nx, ny, v = state.x, state.y, 0.0
        else:
            v = math.copysign(moved / DT * params.wall_scrape, v)
    state.x, state.y, state.heading, state.speed = nx, ny, heading, v
    state.steer, state.wall_hit = stick_x, wall_hit
    return track.surface_at(nx, ny)
