"""The agents that come with kartrl: ``models/<kind>-<track>.h5`` in the repository.

``kartrl race``, ``kartrl eval`` and ``kartrl visualize`` use them when no checkpoint is given.
Each model has its run log beside it (``models/<kind>-<track>.log.json`` or a run summary) and
the exact command that made it in ``models/README.md``.
"""

from __future__ import annotations

from pathlib import Path

from kartrl.errors import KartrlError

MODELS_DIRS: tuple[Path, ...] = (Path("models"), Path(__file__).resolve().parents[1] / "models")
"""Where shipped models are looked for: the current folder's ``models/``, then the checkout's."""

KINDS = ("drqn", "drqn-fine", "supervised")
"""``drqn-fine``: a DRQN that drives with the ``fine`` action set (``env.action_set=fine``)."""


def shipped_model(kind: str, track: str) -> Path:
    """The shipped ``kind`` model for ``track``; :class:`KartrlError` when there is none."""
    if kind not in KINDS:
        raise KartrlError(f"unknown model kind {kind!r}: choose one of {', '.join(KINDS)}")
    name = f"{kind}-{Path(track).stem}.h5"
    for folder in MODELS_DIRS:
        if (folder / name).is_file():
            return folder / name
    raise KartrlError(
        f"no shipped {kind} model for {track!r} (models/{name}): pass --checkpoint FILE or "
        "RUN_FOLDER, or train one with kartrl train"
    )
