"""Errors a user can cause: the CLI shows them as one line and exits with code 2."""


class KartrlError(Exception):
    """Bad input: an unknown name, a missing or unreadable file, a missing dependency."""
