"""The machine a command runs on: the torch device, the number of intra-op threads, and the
software and processor that a run's numbers depend on.

Threads: with torch's default (one per core), any other load on a small machine collapses
throughput, since every process then oversubscribes the cores (measured on 2 cores: a farm
training made 2,169 steps in 90 s against 19,937 with one thread, and ``kartrl race --track all
--compare`` took 24 min 42 s against 1 min 4 s). So acting, racing and the single-process
training loop use one thread unless told otherwise (``--threads``, ``run.torch_threads``);
``0`` leaves torch's default, for a learner alone on an idle many-core machine.
"""

from __future__ import annotations

import os
import platform
import sys

import numpy as np
import torch

__all__ = [
    "available_memory",
    "bytes_text",
    "compute_platform",
    "describe_platform",
    "describe_threads",
    "resolve_device",
    "threads_used",
    "use_threads",
]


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


def compute_platform(device: torch.device | str = "cpu") -> dict[str, str | int]:
    """What a run's floating point depends on: Python, numpy and torch versions, the CPU kernels
    torch dispatches to (``AVX2``, ``AVX512``, ...), the processor, the intra-op threads, and
    the GPU when ``device`` is one.

    A run repeats bit for bit where all of these are the same. Where one differs, the first
    updates already differ in their last bits, and Q-learning grows that into different greedy
    actions within some ten thousand updates (``docs/runs.md``, "Reproducing a run").
    """
    device = torch.device(device)
    entry: dict[str, str | int] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "processor": _processor(),
        "threads": torch.get_num_threads(),
    }
    if device.type == "cuda":
        entry["gpu"] = torch.cuda.get_device_name(device)
    return entry


def describe_platform(entry: dict) -> str:
    """One line for a :func:`compute_platform` entry (a run's, with its ``from_step``)."""
    gpu = f", {entry['gpu']}" if entry.get("gpu") else ""
    since = f"from step {entry['from_step']:,}: " if "from_step" in entry else ""
    return (f"{since}"
            f"torch {entry.get('torch', '?')} ({entry.get('cpu_capability', '?')}, "
            f"{entry.get('threads', '?')} threads{gpu}) on {entry.get('processor', '?')}, "
            f"numpy {entry.get('numpy', '?')}, Python {entry.get('python', '?')}")  # fmt: skip


def _processor() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else what :mod:`platform` says."""
    if sys.platform.startswith("linux"):
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
                for line in f:
                    if line.startswith("model name"):
                        return line.split(":", 1)[1].strip()
        except OSError:
            pass
    return platform.processor() or platform.machine() or "unknown"


def available_memory() -> int | None:
    """Bytes of memory available to a new process without swapping (``MemAvailable`` in
    ``/proc/meminfo``); ``None`` where that is not known (not Linux, or an old kernel)."""
    try:
        with open("/proc/meminfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def bytes_text(n: int) -> str:
    """``n`` bytes for a message: GiB from a quarter of one, MiB below."""
    return f"{n / 2**30:.2f} GiB" if n >= 2**28 else f"{n / 2**20:.1f} MiB"
