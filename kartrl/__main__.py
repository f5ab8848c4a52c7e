"""``python -m kartrl``: the command line (:mod:`kartrl.cli`)."""

from kartrl.cli import app

app()
