"""The training panel on a console that is not a terminal (``kartrl train ... | cat``)."""

from __future__ import annotations

from io import StringIO

from rich.console import Console

from kartrl.console import LivePanel


def test_the_panel_off_a_terminal_prints_messages_as_lines_and_ends_its_own_line():
    out = StringIO()
    console = Console(file=out, force_terminal=False, width=60)
    panel = LivePanel(console, "kartrl train · farm · tiny · runs/x")
    panel.start(100)
    panel.message("resumed from step_00000040.h5 at step 40")
    for step in (50, 100):
        panel.status(step=step, episodes=1, updates=3, epsilon=0.5, steps_per_s=10.0,
                     updates_per_s=1.0, replay_frames=step)  # fmt: skip
        panel.message(f"checkpoint step_{step:08d}.h5")
    panel.episode({"reward": 1.5, "landmarks": 3, "laps": 0, "finished": False})
    panel.finish()
    console.print("done: the next line")
    lines = out.getvalue().splitlines()
    assert lines[:3] == ["resumed from step_00000040.h5 at step 40",
                         "checkpoint step_00000050.h5", "checkpoint step_00000100.h5"]  # fmt: skip
    assert lines[3].startswith("╭─ kartrl train") and lines[-2].startswith("╰")
    assert lines[-2].endswith("╯") and lines[-1] == "done: the next line"
    assert all(len(line) <= 60 for line in lines)
    body = "\n".join(lines[3:-1])
    assert "100/100" in body and "checkpoint" not in body  # the notes were printed already
    assert "\x1b" not in out.getvalue()  # no cursor movement or colour off a terminal
