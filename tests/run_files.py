"""Helpers for the tests of run folders: tiny runs, trainer subprocesses, damage, digests.

Not a test module (no ``test_`` prefix): the crash, hostile-file and new-user tests import it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.runs import RunStore
from kartrl.runs.lock import RunLock
from kartrl.train import train

ROOT = Path(__file__).resolve().parents[1]
TABLES = ("episodes", "updates")


def load_benchmark(name: str):
    """The script ``benchmarks/<name>.py`` as a module (the benchmarks are not a package),
    registered under ``name`` as an import would (dataclasses look their module up there)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def tiny_config(total: int, every: int, *extra: str):
    return build_config("tiny", [f"run.total_steps={total}", f"run.checkpoint_every={every}",
                                 *extra])  # fmt: skip


def stopped_run(path: Path, total: int, stop_at: int, every: int, *extra: str) -> Path:
    """A tiny run of ``total`` steps stopped (as by Ctrl-C) after ``stop_at`` steps: its last
    checkpoint is at ``stop_at``, and a trainer has held and released its writer lock."""
    cfg = tiny_config(total, every, *extra)
    calls = {"n": 0}

    def stop() -> bool:
        calls["n"] += 1
        return calls["n"] >= stop_at

    RunLock(path).acquire().release()
    train(cfg, make_env_factory(cfg), run=RunStore.create(path, cfg), stop=stop)
    return path


def folder_digest(path: Path) -> dict[str, str]:
    """sha256 of every file below ``path``, by relative name."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(path).rglob("*"))
        if p.is_file()
    }


def tables_bytes(run: Path) -> dict[tuple[str, str], bytes]:
    """The raw bytes of every column of the episodes and updates tables but ``wall_time``."""
    store = RunStore.open(run)
    out = {}
    for table in TABLES:
        for column, values in store.read_table(table).items():
            if column != "wall_time":
                out[(table, column)] = np.ascontiguousarray(values).tobytes()
    return out


def checkpoint_bytes(path: Path) -> dict[str, bytes]:
    """The raw bytes of every dataset of a checkpoint (networks, optimiser, RNG, actor)."""
    out = {}
    with h5py.File(path, "r", locking=False) as f:

        def keep(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()].tobytes()

        f.visititems(keep)
    return out


def assert_same_runs(a: Path, b: Path, step: int) -> None:
    """Bit-identical tables, and bit-identical checkpoints at ``step``."""
    ta, tb = tables_bytes(a), tables_bytes(b)
    assert ta.keys() == tb.keys()
    different = [key for key in ta if ta[key] != tb[key]]
    assert not different, f"columns differ: {different}"
    name = f"checkpoints/step_{step:08d}.h5"
    ca, cb = checkpoint_bytes(a / name), checkpoint_bytes(b / name)
    assert ca.keys() == cb.keys()
    different = [key for key in ca if ca[key] != cb[key]]
    assert not different, f"checkpoint datasets differ: {different[:5]}"


def one_error_line(output: str) -> str:
    """The output's only line, which must be an ``error:`` line."""
    lines = output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), lines
    return lines[0]


# --- trainer subprocesses -------------------------------------------------------------------
def child_env() -> dict[str, str]:
    """The environment for a ``python -m kartrl`` child: this checkout first, one thread."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def start_trainer(*args: str) -> subprocess.Popen:
    """``kartrl train ARGS`` in a child process (its output discarded)."""
    return subprocess.Popen(
        [sys.executable, "-m", "kartrl", "train", *args],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def wait_for(condition, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Poll ``condition()`` until it holds; fail if ``proc`` ends first or time runs out."""
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            raise AssertionError(f"trainer ended first: {proc.stderr.read().decode()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("timed out waiting for the trainer")
        time.sleep(0.05)


def kill9(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc`` and reap it."""
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL


# --- damage ---------------------------------------------------------------------------------
def chunk_offset(path: Path, dataset: str) -> int:
    """Where in the file the first chunk of ``dataset``'s data starts."""
    with h5py.File(path, "r", locking=False) as f:
        return int(f[dataset].id.get_chunk_info(0).byte_offset)


def flip_bit(path: Path, dataset: str, at: int = 20) -> None:
    """Flip one bit inside the stored data of ``dataset`` (its Fletcher-32 sum then fails)."""
    data = bytearray(path.read_bytes())
    data[chunk_offset(path, dataset) + at] ^= 0x10
    path.write_bytes(bytes(data))


def damage_btree(path: Path) -> None:
    """Overwrite the keys and child addresses of the file's first v1 B-tree node (a group's
    index): opening the group's members then fails inside HDF5."""
    data = bytearray(path.read_bytes())
    at = data.find(b"TREE")
    assert at > 0, "no v1 B-tree node in the file"
    for i in range(at + 8, at + 40):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))
