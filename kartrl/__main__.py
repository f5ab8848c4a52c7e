"""``python -m kartrl``: the ``kartrl`` command line (what :mod:`kartrl.sweep` runs its children
with, so they use the same interpreter and the same kartrl as the sweep)."""

from kartrl.cli import app

if __name__ == "__main__":  # pragma: no cover - exercised through subprocesses
    app(prog_name="kartrl")
