"""Errors a user can cause: the CLI shows them as one line and exits with code 2."""

__all__ = ["KartrlError", "first_line"]


class KartrlError(Exception):
    """Bad input: an unknown name, a missing or unreadable file, a missing dependency."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's text (its type's name when it has none)."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
