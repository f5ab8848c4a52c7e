"""The one error class of the run store."""

__all__ = ["RunError"]


class RunError(Exception):
    """A run folder or checkpoint is missing, unreadable, foreign, or does not fit the model."""
