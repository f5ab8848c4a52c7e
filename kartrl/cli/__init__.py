"""The ``kartrl`` command line: parses options, builds a config, calls the core.

One module per group of commands (:mod:`~kartrl.cli.train`, :mod:`~kartrl.cli.race`,
:mod:`~kartrl.cli.runs`, :mod:`~kartrl.cli.sweep`, :mod:`~kartrl.cli.visualize`), registered
here. Heavy libraries (torch, the simulator) are imported inside the commands, marked
``# lazy: CLI start-up``, so ``kartrl --help`` answers at once. Bad input is reported as one
line on stderr with exit code 2 (:func:`kartrl.cli.common.user_errors`).
"""

from __future__ import annotations

from typing import Annotated

import typer

from kartrl import __version__
from kartrl.cli.common import Command, Group, console
from kartrl.cli.race import eval_command, race
from kartrl.cli.runs import runs_app
from kartrl.cli.sweep import sweep
from kartrl.cli.train import train
from kartrl.cli.visualize import visualize

__all__ = ["app", "main"]

app = typer.Typer(
    name="kartrl",
    cls=Group,
    help="Deep recurrent Q-learning for kart racing from raw pixels.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        console.print(f"kartrl {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", metavar="", callback=_version, is_eager=True, help="Print the version."
        ),
    ] = False,
):
    """Train and race a deep recurrent Q-network that drives a kart from the screen alone."""


app.command(cls=Command)(train)
app.command(cls=Command)(race)
app.command("eval", cls=Command)(eval_command)
app.command(cls=Command)(visualize)
app.command(cls=Command)(sweep)
app.add_typer(runs_app, name="runs", cls=Group)


def main() -> None:  # pragma: no cover - console entry point
    app()
