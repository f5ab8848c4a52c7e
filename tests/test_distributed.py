"""Actors on Ray: a tiny run with 2 actor processes, one killed mid-run; a resume after kill -9
of the learner's process; the replay-ratio limiter; ``--actors`` without Ray."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.progress import RecordingProgress
from kartrl.runs import RunStore, load_checkpoint
from kartrl.train import train

ray = pytest.importorskip("ray")
from kartrl.train.distributed import _Actors  # noqa: E402 (needs ray)

runner = CliRunner()


def tiny(**sets):
    base = {"run.actors": 2, "run.num_envs": 2, "run.total_steps": 1200, "run.chunk_steps": 8,
            "run.checkpoint_every": 400, "learner.replay_ratio": 2.0,
            "learner.weight_sync_every": 5}  # fmt: skip
    base.update(sets)
    return build_config("tiny", [f"{k}={v}" for k, v in base.items()])


@pytest.fixture(scope="module")
def cluster():
    """One local Ray for the module (the loop joins a running Ray and leaves it running)."""
    ray.init(num_cpus=4, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


class KillsAnActor(RecordingProgress):
    """Kills the first actor process (SIGKILL) once the first episode has come in."""

    def __init__(self):
        super().__init__()
        self.killed = None

    def episode(self, row):
        super().episode(row)
        if self.killed is None:
            pids = [m for m in self.messages if m.startswith("actor processes:")][0]
            self.killed = int(pids.split("[")[1].split(",")[0])
            os.kill(self.killed, signal.SIGKILL)


def test_two_actors_one_killed_mid_run_and_the_replay_ratio_held(cluster, tmp_path):
    cfg = tiny()
    store = RunStore.create(tmp_path / "run", cfg)
    progress = KillsAnActor()
    result = train(cfg, make_env_factory(cfg), progress=progress, run=store)
    store.close()
    assert result.steps >= 1200 and not result.stopped
    assert any(m.startswith("actor 0 died: restarted") for m in progress.messages)
    episodes = store.read_table("episodes")
    assert set(episodes["actor"]) == {0, 1} and set(episodes["env"]) == {0, 1}
    assert np.all(np.diff(episodes["step"]) >= 0)
    # an actor's call is 8 steps of 2 envs, so the steps reach every checkpoint step exactly
    assert [p.name for p in store.checkpoints()] == [f"step_{s:08d}.h5" for s in (400, 800, 1200)]
    throughput = store.read_table("throughput")
    assert throughput["replay_ratio"][-1] == pytest.approx(2.0, rel=0.10)
    assert throughput["actors"][-1] == 2 and throughput["envs"][-1] == 4
    assert load_checkpoint(tmp_path / "run").counters["updates"] == result.updates


def test_an_actors_results_are_taken_in_call_order(cluster):
    """Only an actor's oldest call is waited on, so its chunks reach the replay in the order its
    envs made them, even when a later call's result is ready first on Ray's side."""
    actors = _Actors(tiny(), epoch=0)
    try:
        weights = ray.put(None)
        actors.launch(0, weights, 0, 0)
        actors.launch(0, weights, 0, 0)
        first, second = actors.calls[0]
        assert actors.free() == [1]
        ray.wait([second], timeout=60)  # both are done now; the second must still wait
        assert list(actors.oldest()) == [first]
        actors.done(0)
        assert list(actors.oldest()) == [second]
        a, b = ray.get([first, second])
        assert a["chunk"]["episode_start"][:2].all()  # the first call began the episodes
        assert not b["chunk"]["episode_start"][:2].any()
        actors.restart(0)
        assert actors.oldest() == {} and actors.free() == [0, 1]
    finally:
        actors.close()


def test_a_ray_run_resumes_after_kill_9_of_the_learner(cluster, tmp_path):
    path = tmp_path / "run"
    script = tmp_path / "learner.py"
    sets = ["run.actors=2", "run.num_envs=2", "run.chunk_steps=8", "run.total_steps=100000",
            "run.checkpoint_every=300", "learner.replay_ratio=2.0"]  # fmt: skip
    script.write_text(
        textwrap.dedent(f"""
        import sys
        from kartrl.config import build_config
        from kartrl.envs.factory import make_env_factory
        from kartrl.runs import RunStore
        from kartrl.train import train
        cfg = build_config("tiny", {sets!r})
        train(cfg, make_env_factory(cfg), run=RunStore.create(sys.argv[1], cfg))
        """)
    )
    env = {**os.environ, "RAY_ADDRESS": cluster, "OMP_NUM_THREADS": "1"}
    child = subprocess.Popen([sys.executable, str(script), str(path)], env=env)
    deadline = time.monotonic() + 300  # a loaded two-core machine took over 120 s
    while len(list(path.glob("checkpoints/step_*.h5"))) < 2:
        assert child.poll() is None, "the learner ended before it was killed"
        if time.monotonic() > deadline:
            child.kill()
            pytest.fail("the learner wrote fewer than two checkpoints in 300 s")
        time.sleep(0.2)
    child.send_signal(signal.SIGKILL)
    child.wait()
    store = RunStore.open(path)
    done = store.progress()
    assert done >= 300
    cfg = store.config.with_overrides([f"run.total_steps={done + 600}"])
    store.update_config(cfg)
    progress = RecordingProgress()
    result = train(cfg, make_env_factory(cfg), run=store, progress=progress, resume=True)
    store.close()
    assert result.steps >= done + 600
    assert any(m.startswith(f"resumed from step_{done:08d}.h5") for m in progress.messages)
    assert store.read_table("episodes")["step"].max() <= result.steps


def test_actors_without_ray_installed_say_what_to_install(monkeypatch, tmp_path):
    find_spec = importlib.util.find_spec

    def no_ray(name, *args):
        return None if name == "ray" else find_spec(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", no_ray)
    result = runner.invoke(app, ["train", "--preset", "tiny", "--actors", "2",
                                 "--run-dir", str(tmp_path / "r")])  # fmt: skip
    assert result.exit_code == 2
    assert "pip install 'kartrl[ray]'" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "r").exists()
