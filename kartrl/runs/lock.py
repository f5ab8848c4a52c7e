"""One writer per run: a lock a trainer holds on its run folder for as long as it runs.

The lock is ``<run>/writer.lock``, taken with ``fcntl.flock`` where it exists. The operating
system drops a flock when its process dies, however it dies, so a lock left by a killed trainer
is simply taken over; a live one is refused. The file holds the holder's pid, host and start
time, which the refusal names. Where ``fcntl`` does not exist (Windows) the file's pid is
checked instead: a holder on this host that is no longer running is taken over.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from kartrl.runs.errors import RunError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: the pid in the file is checked instead
    fcntl = None

__all__ = ["RunLock"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists but is not ours
        return True
    return True


class RunLock:
    """The writer lock of the run folder ``root``. Use as a context manager, or call
    :meth:`acquire` and :meth:`release`.

    Raises:
        RunError: on :meth:`acquire`, when another live process holds the lock.
    """

    FILE = "writer.lock"

    def __init__(self, root: str | Path):
        self.path = Path(root) / self.FILE
        self._file = None

    def holder(self) -> dict:
        """What the lock file says about its holder (``{}`` when unreadable)."""
        try:
            return json.loads(self.path.read_text() or "{}")
        except (OSError, ValueError):
            return {}

    def acquire(self) -> RunLock:
        """Take the lock (see the module docstring)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(self.path, "a+")  # noqa: SIM115 - held open for the lock's life
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise self._busy() from None
            else:  # pragma: no cover - Windows
                held = self.holder()
                mine = held.get("host") == socket.gethostname()
                if held.get("pid") and (not mine or _alive(int(held["pid"]))):
                    raise self._busy()
            handle.seek(0)
            handle.truncate()
            holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
            handle.write(json.dumps(holder))
            handle.flush()
        except BaseException:
            handle.close()
            raise
        self._file = handle
        return self

    def _busy(self) -> RunError:
        held = self.holder()
        since = time.strftime("%Y-%m-%d %H:%M", time.localtime(held.get("since", 0)))
        return RunError(
            f"{self.path.parent} is being trained by pid {held.get('pid', '?')} on "
            f"{held.get('host', '?')} since {since}; stop it first (one writer per run)"
        )

    def release(self) -> None:
        """Let go of the lock (the file stays; an unlocked file is free)."""
        if self._file is not None:
            self._file.seek(0)
            self._file.truncate()
            self._file.flush()
            if fcntl is not None:
                fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
