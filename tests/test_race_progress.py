"""Per-race progress of ``kartrl race`` and ``kartrl eval``: bars on a terminal, lines in a pipe,
and nothing but JSON on stdout with ``--json``."""

import json
import os
import pty
import re
import select
import subprocess
import sys
import time

from typer.testing import CliRunner

from kartrl.cli import app

runner = CliRunner()
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\r")
RACE = [sys.executable, "-m", "kartrl", "race", "--agent", "straight", "--track", "farm,mountain",
        "--episodes", "2"]  # fmt: skip


def on_a_terminal(cmd: list[str], *, json_out: bool) -> tuple[str, str]:
    """Run ``cmd`` with a terminal as stderr (and as stdout unless ``json_out``):
    ``(stdout, terminal text)``."""
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "120", "OMP_NUM_THREADS": "1"}
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE if json_out else slave, stderr=slave,
                            env=env)  # fmt: skip
    os.close(slave)
    screen, deadline = b"", time.monotonic() + 120
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            screen += chunk
        elif proc.poll() is not None:
            break
    out = proc.stdout.read().decode() if json_out else ""
    proc.wait(timeout=30)
    os.close(master)
    assert proc.returncode == 0, screen.decode(errors="replace")
    return out, ANSI.sub("", screen.decode(errors="replace"))


def test_race_shows_a_bar_per_track_and_agent_on_a_terminal():
    _, screen = on_a_terminal(RACE, json_out=False)
    for track in ("farm", "mountain"):
        assert re.search(rf"{track} · straight .*race 2/2 .*no finish .*0/2 finished", screen)
    assert re.search(r"race 2/2 +last DNF at \d+\.\d\d s", screen)  # the first race's time
    assert "━" in screen and "Mean time (s)" in screen  # bars, then the table


def test_race_json_is_only_json_on_stdout_while_the_terminal_shows_progress():
    out, screen = on_a_terminal([*RACE, "--json"], json_out=True)
    data = json.loads(out)  # nothing else on stdout
    assert [d["track"] for d in data] == ["farm", "mountain"]
    assert "race 2/2" in screen and "farm · straight" in screen


def test_without_a_terminal_each_race_is_one_line():
    result = runner.invoke(app, RACE[3:])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if " · race " in line]
    assert len(lines) == 4 and re.fullmatch(r"farm · straight · race 1/2: DNF at \d+\.\d\d s",
                                             lines[0])  # fmt: skip
    result = runner.invoke(app, [*RACE[3:], "--json"])
    assert json.loads(result.output)  # no progress at all when nothing is a terminal


def test_eval_shows_its_races_too():
    result = runner.invoke(app, ["eval", "--episodes", "2", "--track", "farm"])
    assert result.exit_code == 0, result.output
    assert re.search(r"farm · drqn · race 2/2: (\d+\.\d\d s|DNF)", result.output)
