"""The one error class of the run store."""

from kartrl.errors import KartrlError

__all__ = ["RunError"]


class RunError(KartrlError):
    """A run folder or checkpoint is missing, unreadable, foreign, or does not fit the model."""
