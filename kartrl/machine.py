"""The machine a command runs on: the torch device and the number of intra-op threads.

Threads: with torch's default (one per core), any other load on a small machine collapses
throughput, since every process then oversubscribes the cores (measured on 2 cores: a farm
training made 2,169 steps in 90 s against 19,937 with one thread, and ``kartrl race --track all
--compare`` took 24 min 42 s against 1 min 4 s). So acting, racing and the single-process
training loop use one thread unless told otherwise (``--threads``, ``run.torch_threads``);
``0`` leaves torch's default, for a learner alone on an idle many-core machine.
"""

from __future__ import annotations

import os

import torch

__all__ = ["describe_threads", "resolve_device", "threads_used", "use_threads"]


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (cuda when available) as a :class:`torch.device`."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda was asked for but no CUDA device is available")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"unknown device {name!r}: choose cpu, cuda or auto")
    return torch.device(name)


def use_threads(threads: int) -> None:
    """Use ``threads`` torch intra-op threads in this process (``0``: torch's default)."""
    if threads < 0:
        raise ValueError(f"threads must be 0 (torch's default) or more, got {threads}")
    if threads > 0:
        torch.set_num_threads(threads)


def threads_used() -> dict[str, int | str | None]:
    """The threads this process computes with, for a benchmark to print beside its figures:
    torch's intra-op and inter-op threads, ``OMP_NUM_THREADS`` (``None`` when unset) and the
    machine's cores."""
    return {
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "cores": os.cpu_count(),
    }


def describe_threads() -> str:
    """:func:`threads_used` in one line."""
    t = threads_used()
    omp = t["omp_num_threads"] or "unset"
    return (f"threads: torch {t['torch_threads']} (inter-op {t['torch_interop_threads']}), "
            f"OMP_NUM_THREADS {omp}, {t['cores']} cores")  # fmt: skip
