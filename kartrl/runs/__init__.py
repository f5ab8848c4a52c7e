"""HDF5 run store: run folders with tables and atomic, pickle-free checkpoints.

See :mod:`kartrl.runs.schema` for the on-disk layout.
"""

from kartrl.runs.checkpoint import (
    Checkpoint,
    average_checkpoints,
    load_checkpoint,
    mean_weights,
    resolve_checkpoint,
    save_checkpoint,
)
from kartrl.runs.errors import RunError
from kartrl.runs.schema import EPISODE_FIELDS, EVAL_FIELDS, SCHEMA_VERSION, UPDATE_FIELDS
from kartrl.runs.store import RunStore

__all__ = [
    "Checkpoint",
    "EPISODE_FIELDS",
    "EVAL_FIELDS",
    "RunError",
    "RunStore",
    "SCHEMA_VERSION",
    "UPDATE_FIELDS",
    "average_checkpoints",
    "load_checkpoint",
    "mean_weights",
    "resolve_checkpoint",
    "save_checkpoint",
]
