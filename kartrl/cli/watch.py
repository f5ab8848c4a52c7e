"""``kartrl runs export --tensorboard``: a run's tables as TensorBoard event files."""

from __future__ import annotations

from kartrl.cli.common import console, fail, user_errors

__all__ = ["export_tensorboard_command"]


def export_tensorboard_command(
    run: str, out: str | None, checkpoint: str | None, force: bool
) -> None:
    """Export ``run`` (a run folder or a run.h5 file) to ``out`` (default ``RUN/tb``)."""
    if checkpoint is not None:
        raise fail("--tensorboard exports the run's tables: it takes --out DIR and --force, "
                   "not --checkpoint")  # fmt: skip
    with user_errors():
        from kartrl.runs.tensorboard import check_tensorboard  # lazy: CLI start-up
        from kartrl.runs.tensorboard_export import export_tensorboard  # lazy: CLI start-up

        check_tensorboard(True)
        folder = export_tensorboard(run, out, force=force)
    console.print(f"TensorBoard scalars of {run}: {folder}")
    console.print(f"watch them: tensorboard --logdir {folder.parent}", highlight=False)
