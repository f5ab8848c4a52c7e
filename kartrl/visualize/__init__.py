"""Pictures of a trained DRQN and its training (``kartrl visualize``).

* :mod:`~kartrl.visualize.deconv` — Zeiler-Fergus deconvolution on the model's conv layers;
* :mod:`~kartrl.visualize.channels` — which channels to show: the strongest that differ;
* :mod:`~kartrl.visualize.frames` — the checkpoint and the frames a drive yields;
* :mod:`~kartrl.visualize.sheet` — feature maps, deconvolutions and overlays per frame, and a
  contact sheet;
* :mod:`~kartrl.visualize.curves` — training curves from (live) run folders;
* :mod:`~kartrl.visualize.compare` — greedy-evaluation curves of arms across seeds, with bands
  (``kartrl runs compare --plot``);
* :mod:`~kartrl.visualize.streams` — A, V and Q of the paper head over one race;
* :mod:`~kartrl.visualize.report` — all of it into a folder with ``index.html``.

How to read the pictures: ``docs/visualize.md``.
"""

from kartrl.visualize.channels import DISTINCT, distinct_reconstructions
from kartrl.visualize.deconv import (
    LAYERS,
    Trace,
    activation_signal,
    project,
    record,
    strongest_channels,
    top_reconstructions,
)
from kartrl.visualize.report import VisualizeResult, make_report, parse_layers

__all__ = [
    "DISTINCT",
    "LAYERS",
    "Trace",
    "VisualizeResult",
    "activation_signal",
    "distinct_reconstructions",
    "make_report",
    "parse_layers",
    "project",
    "record",
    "strongest_channels",
    "top_reconstructions",
]
