"""Named discrete action sets: controller vectors ``[stick x, stick y, A, B, R]``.

* ``paper`` — the 5 actions of Chen et al.: left, right, backwards, straight, brake.
* ``mk64`` — the 12 of gym-mupen64plus' discrete Mario Kart env (``DiscreteActions.ACTION_MAP``).
* ``fine`` — 9 steering positions with gas, plus straight braking (B) and backwards (B + stick
  back): finer steering than the paper, whose coarse set it names as a reason for its times.
"""

from __future__ import annotations

import numpy as np

ACTION_SETS: dict[str, list[tuple[str, list[float]]]] = {
    "paper": [
        ("left", [-40, 0, 1, 0, 0]),
        ("right", [40, 0, 1, 0, 0]),
        ("backwards", [0, 0, 0, 1, 0]),
        ("straight", [0, 0, 1, 0, 0]),
        ("brake", [0, 0, 0, 0, 1]),
    ],
    "mk64": [
        ("no_op", [0, 0, 0, 0, 0]),
        ("straight", [0, 0, 1, 0, 0]),
        ("brake", [0, 0, 0, 1, 0]),
        ("back_up", [0, -80, 0, 1, 0]),
        ("soft_left", [-20, 0, 1, 0, 0]),
        ("left", [-40, 0, 1, 0, 0]),
        ("hard_left", [-60, 0, 1, 0, 0]),
        ("extreme_left", [-80, 0, 1, 0, 0]),
        ("soft_right", [20, 0, 1, 0, 0]),
        ("right", [40, 0, 1, 0, 0]),
        ("hard_right", [60, 0, 1, 0, 0]),
        ("extreme_right", [80, 0, 1, 0, 0]),
    ],
    "fine": [(f"steer_{x:+d}", [x, 0, 1, 0, 0]) for x in range(-80, 81, 20)]
    + [("brake", [0, 0, 0, 1, 0]), ("backwards", [0, -80, 0, 1, 0])],
}


def action_set(name: str) -> tuple[list[str], np.ndarray]:
    """Names and an ``(n, 5)`` float32 array of controller vectors for a named set."""
    if name not in ACTION_SETS:
        raise ValueError(f"unknown action set {name!r}: choose one of {', '.join(ACTION_SETS)}")
    names = [n for n, _ in ACTION_SETS[name]]
    return names, np.array([v for _, v in ACTION_SETS[name]], np.float32)
