"""What every command shares: the consoles, one-line errors, track names, option types."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated

import typer
from rich.console import Console
from typer.core import TyperCommand, TyperGroup

from kartrl.envs import TRACKS
from kartrl.errors import KartrlError

__all__ = [
    "AsJson",
    "Command",
    "Group",
    "Preset",
    "SweepPreset",
    "Track",
    "Threads",
    "console",
    "err_console",
    "fail",
    "fmt_time",
    "parse_tracks",
    "say",
    "user_errors",
]

console = Console()
err_console = Console(stderr=True)

Track = Annotated[
    str | None,
    typer.Option(metavar="TRACK", show_default="farm",
                 help="farm, raceway, mountain or a track .json file."),
]  # fmt: skip
_PRESETS_HELP = (
    "fast (the CPU recipe), paper (the paper's numbers, for a GPU), cpu (the first CPU recipe, "
    "one env at a time) or tiny"
)
Preset = Annotated[
    str | None,
    typer.Option(
        metavar="NAME",
        show_default="fast; cpu with an --env other than kart",
        help=f"{_PRESETS_HELP}; with --algo supervised: cpu (its default) or tiny.",
    ),
]
SweepPreset = Annotated[
    str | None,
    typer.Option(metavar="NAME", show_default="fast", help=f"{_PRESETS_HELP}."),
]
AsJson = Annotated[bool, typer.Option("--json", metavar="", help="Print JSON instead of a table.")]
Threads = Annotated[
    int | None,
    typer.Option(
        min=0,
        metavar="N",
        show_default="1",
        help="torch intra-op threads (0: torch's default, one per core; more than one slows "
        "a busy small machine down).",
    ),
]


def say(text: str) -> None:
    """Print ``text`` as one plain line that the terminal's width never wraps: a command or a
    path for the user to copy (no markup, no highlighting)."""
    console.print(text, highlight=False, markup=False, soft_wrap=True)


def fail(message: str) -> typer.Exit:
    """Print one error line and return the exit to raise (code 2)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True,
                      markup=True)  # fmt: skip
    return typer.Exit(code=2)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn the errors a user can cause into one line and exit code 2."""
    try:
        yield
    except (KartrlError, ValueError) as exc:
        raise fail(_escape(str(exc))) from None


def _escape(text: str) -> str:
    return text.replace("[", r"\[")


_USAGE_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
"""click's ``UsageError`` (typer may vendor its own click): what a bad option raises."""


def _quiet_help(option):
    """``--help`` takes no value: show no ``<bool>`` type beside it."""
    if option is not None:
        option.metavar = ""
    return option


class Command(TyperCommand):
    """A kartrl command: a bad option or value is one error line and exit code 2, like every
    other bad input, and ``--help`` shows no type."""

    def get_help_option(self, ctx):
        return _quiet_help(super().get_help_option(ctx))

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except _USAGE_ERROR as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # pragma: no cover - none use it
                raise
            where = exc.ctx.command_path if exc.ctx is not None else info_name
            raise fail(f"{_escape(exc.format_message())} (see {where} --help)") from None


class Group(TyperGroup):
    """A kartrl command group: ``--help`` shows no type, an unknown command is one line."""

    def get_help_option(self, ctx):
        return _quiet_help(super().get_help_option(ctx))

    def resolve_command(self, ctx, args):
        try:
            return super().resolve_command(ctx, args)
        except _USAGE_ERROR as exc:
            raise fail(f"{_escape(exc.format_message())} (see {ctx.command_path} --help)") from None


def parse_tracks(track: str) -> list[str]:
    """``all`` or a comma-separated list of track names (or track JSON files)."""
    if track == "all":
        return list(TRACKS)
    names = [t.strip() for t in track.split(",") if t.strip()]
    for name in names:
        if name not in TRACKS and not name.endswith(".json"):
            raise fail(
                f"unknown track {name!r}: choose one of {', '.join(TRACKS)}, all, "
                "or a track .json file"
            )
    return names


def fmt_time(seconds: float | None) -> str:
    return "—" if seconds is None else f"{seconds:.2f}"
