"""``run.end_average``: a run that ends with the mean of its last checkpoints as its model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from run_files import load_benchmark
from typer.testing import CliRunner

from kartrl.cli import app
from kartrl.config import build_config
from kartrl.envs.factory import make_env_factory
from kartrl.evaluate.agents import drqn_checkpoint
from kartrl.progress import RecordingProgress
from kartrl.runs import RunStore, average_checkpoints, load_checkpoint
from kartrl.runs.summary import race_checkpoint
from kartrl.train import train
from kartrl.train.keeper import RunKeeper
from kartrl.train.validation import best_evaluated

runner = CliRunner()


def tiny(total: int, *extra: str):
    return build_config("tiny", [f"run.total_steps={total}", "run.checkpoint_every=100",
                                 "run.eval_episodes=2", *extra])  # fmt: skip


def assert_same_network(a, b) -> None:
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture
def later_ranks_higher(monkeypatch):
    """The loop's races, made up: none finishes, and each ranks above the one before by its
    mean reward, so the mean, raced last, ranks first (a real tiny run's ranks are chance)."""
    calls = iter(range(1000))

    def race(self, model, step):
        episodes = self.cfg.run.eval_episodes
        return {**original(self, model, step), "finish_rate": 0.0, "dnf": episodes,
                "reward_mean": float(next(calls))}  # fmt: skip

    original = RunKeeper._race
    monkeypatch.setattr(RunKeeper, "_race", race)


def test_the_run_ends_with_the_mean_of_its_last_checkpoints_as_its_model(
    tmp_path, later_ranks_higher
):
    cfg, plain = tiny(300, "run.end_average=2"), tiny(300)
    progress = RecordingProgress()
    result = train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "a", cfg),
                   progress=progress)  # fmt: skip
    reference = train(plain, make_env_factory(plain), run=RunStore.create(tmp_path / "b", plain))
    wa, wb = result.learner.online.state_dict(), reference.learner.online.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # the training itself is the same

    store = RunStore.open(tmp_path / "a")
    mean = store.checkpoint_dir / "mean_last_2.h5"
    assert store.best_checkpoint() == mean == race_checkpoint(tmp_path / "a")
    assert [p.name for p in store.checkpoints()] == [f"step_{s:08d}.h5" for s in (100, 200, 300)]
    expected = average_checkpoints(store.checkpoints()[-2:], tmp_path / "expected.h5")
    assert_same_network(load_checkpoint(mean), load_checkpoint(expected))
    assert store.latest_checkpoint().name == "step_00000300.h5"  # a resume still starts there
    assert len(store.read_table("evaluations")["step"]) == 3  # the checkpoints' rows only
    said = [m for m in progress.messages if "mean_last_2.h5" in m]
    assert len(said) == 1 and "step_00000200.h5 to step_00000300.h5" in said[0]
    assert "/2 finished" in said[0]
    plain_best = RunStore.open(tmp_path / "b").best_checkpoint()
    assert plain_best.name.startswith("step_")
    # the reports' "best" stays the best evaluated checkpoint, the same as without the mean
    assert best_evaluated(store).name == plain_best.name


def test_a_stopped_run_has_no_end_model_and_a_resume_writes_it_at_the_new_end(
    tmp_path, later_ranks_higher
):
    cfg = tiny(300, "run.end_average=2")
    run = tmp_path / "run"
    train(cfg, make_env_factory(cfg), run=RunStore.create(run, cfg), stop=lambda: True)
    store = RunStore.open(run)
    assert not list(store.checkpoint_dir.glob("mean_last_*"))

    train(cfg, make_env_factory(cfg), run=store, resume=True)
    assert RunStore.open(run).best_checkpoint().name == "mean_last_2.h5"

    longer = tiny(400, "run.end_average=2")
    store = RunStore.open(run)
    store.update_config(longer)
    calls = iter([False] * 3 + [True] * 1000)  # train on a little past 300, then stop
    train(longer, make_env_factory(longer), run=store, resume=True, stop=lambda: next(calls))
    store = RunStore.open(run)
    assert not (store.checkpoint_dir / "mean_last_2.h5").exists()  # it trained on: no end model
    assert store.best_checkpoint().name.startswith("step_")

    train(longer, make_env_factory(longer), run=store, resume=True)
    store = RunStore.open(run)
    assert store.best_checkpoint().name == "mean_last_2.h5"
    last_two = store.checkpoints()[-2:]
    assert load_checkpoint(last_two[-1]).step == 400
    expected = average_checkpoints(last_two, tmp_path / "expected.h5")
    assert_same_network(load_checkpoint(store.best_checkpoint()), load_checkpoint(expected))


def test_a_run_with_fewer_checkpoints_than_k_averages_them_all_and_with_one_none(
    tmp_path, later_ranks_higher
):
    with pytest.raises(ValueError, match="end_average"):
        tiny(300, "run.end_average=-1")
    cfg = tiny(250, "run.end_average=5")  # checkpoints at 100, 200 and the end, 250
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "r", cfg))
    store = RunStore.open(tmp_path / "r")
    assert [p.name for p in store.checkpoints()] == [f"step_{s:08d}.h5" for s in (100, 200, 250)]
    assert store.best_checkpoint() == store.checkpoint_dir / "mean_last_3.h5"
    expected = average_checkpoints(store.checkpoints(), tmp_path / "expected.h5")
    assert_same_network(load_checkpoint(store.best_checkpoint()), load_checkpoint(expected))

    short = tiny(100, "run.end_average=4")  # one checkpoint: nothing to average
    progress = RecordingProgress()
    train(short, make_env_factory(short), run=RunStore.create(tmp_path / "s", short),
          progress=progress)  # fmt: skip
    store = RunStore.open(tmp_path / "s")
    assert store.best_checkpoint().name == "step_00000100.h5"
    assert not list(store.checkpoint_dir.glob("mean_last_*"))
    assert "run.end_average=4: one checkpoint, no mean" in progress.messages


@pytest.mark.parametrize(
    ("mean", "model"),
    [
        ((0.5, 9.0), "step_00000200.h5"),  # fewer races, whatever its reward
        ((1.0, 1.0), "step_00000200.h5"),  # as many races, a lower reward
        ((1.0, 2.0), "step_00000200.h5"),  # a tie: the checkpoint stays, as between them
        ((1.0, 3.0), "mean_last_2.h5"),  # as many races, a higher reward
    ],
)
def test_the_mean_is_the_model_only_where_it_ranks_above_the_best_evaluated_checkpoint(
    tmp_path, monkeypatch, mean, model
):
    # the loop's evaluations, made up (finish rate, mean reward): the checkpoints at 100, 200
    # and 300, then the mean of the last two
    races = iter([(0.5, 5.0), (1.0, 2.0), (1.0, 1.5), mean])

    def race(self, model, step):
        rate, reward = next(races)
        return {**original(self, model, step), "finish_rate": rate, "reward_mean": reward,
                "dnf": round((1 - rate) * self.cfg.run.eval_episodes)}  # fmt: skip

    original = RunKeeper._race
    monkeypatch.setattr(RunKeeper, "_race", race)
    cfg, progress = tiny(300, "run.end_average=2"), RecordingProgress()
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "r", cfg), progress=progress)
    store = RunStore.open(tmp_path / "r")
    assert store.best_checkpoint().name == model
    assert (store.checkpoint_dir / "mean_last_2.h5").exists()  # written either way
    stays = [m for m in progress.messages if "ranks no higher than" in m]
    if model.startswith("step_"):
        finished = f"{round(mean[0] * 2)}/2 finished, mean reward {mean[1]:.1f}"
        assert len(stays) == 1 and "mean_last_2.h5" in stays[0] and finished in stays[0]
        assert "the run's model stays step_00000200.h5" in stays[0]
        assert "(2/2 finished, mean reward 2.0)" in stays[0]
    else:
        assert not stays
        assert any(m.startswith("the run's model (mean_last_2.h5") for m in progress.messages)


def test_kartrl_train_says_the_mean_is_the_runs_model_and_race_takes_it(
    tmp_path, monkeypatch, later_ranks_higher
):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["train", "--preset", "tiny", "--steps", "200",
                                 "--checkpoint-every", "100", "--run-dir", "runs/t",
                                 "--set", "run.eval_episodes=1",
                                 "--set", "run.end_average=2"])  # fmt: skip
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert "the run's model: mean_last_2.h5, the mean of its last checkpoints" in said
    assert "best by its greedy evaluations" not in said
    result = runner.invoke(app, ["race", "--agent", "drqn", "--checkpoint", "latest-run",
                                 "--episodes", "1", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    source, _ = drqn_checkpoint("farm", "latest-run")
    assert Path(source).name == "mean_last_2.h5"
    shown = runner.invoke(app, ["runs", "show", "runs/t", "--json"])
    assert shown.exit_code == 0, shown.output
    info = json.loads(shown.output)  # the mean is the run's model, not its best checkpoint
    assert info["model"] == "mean_last_2.h5"
    assert info["best_checkpoint"] == best_evaluated(RunStore.open("runs/t")).name
    assert info["best_checkpoint"].startswith("step_")


def test_learn_benchmark_races_the_mean_beside_best_and_final(tmp_path, monkeypatch, capsys):
    learn = load_benchmark("learn")
    monkeypatch.setattr("sys.argv", ["learn.py", "--preset", "tiny", "--steps", "300",
                                     "--set", "run.checkpoint_every=100",
                                     "--set", "run.eval_episodes=1", "--set", "run.end_average=2",
                                     "--races", "1", "--run-dir", str(tmp_path / "r")])  # fmt: skip
    learn.main()
    report = json.loads(capsys.readouterr().out)
    assert report["final"]["checkpoint"] == "step_00000300.h5"
    assert report["best"]["checkpoint"].startswith("step_")  # the best evaluated checkpoint
    assert report["end_average"]["checkpoint"] == "mean_last_2.h5"
    assert report["model"] == RunStore.open(tmp_path / "r").best_checkpoint().name
    assert all(report[k]["finished"] + report[k]["dnf"] == 1 for k in ("final", "best"))


def test_end_guard_races_the_mean_as_the_loop_does_and_scores_each_rule(tmp_path):
    end_guard = load_benchmark("end_guard")
    cfg, progress = tiny(300, "run.end_average=2"), RecordingProgress()
    train(cfg, make_env_factory(cfg), run=RunStore.create(tmp_path / "runs" / "r", cfg),
          progress=progress)  # fmt: skip
    model = lambda step, finished: {"step": step, "finished": finished,  # noqa: E731
                                    "mean_race_time": 90.0 if finished else None}  # fmt: skip
    report = tmp_path / "x-recipe.json"
    report.write_text(json.dumps([
        {"run": "r", "track": "farm", "seed": 0, "best": model(200, 10), "final": model(300, 3),
         "tail_average": model(300, 7)},
        {"run": "gone", "track": "farm", "seed": 1, "best": model(200, 10),
         "final": model(300, 10), "tail_average": model(300, 10)},  # no folder: left out
    ]))  # fmt: skip
    (run,) = end_guard.study([report], tmp_path / "runs", last=2)
    mean = run["evaluation"]["mean"]
    # the same races as the loop's own evaluation of the mean at the run's end
    said = " ".join(m for m in progress.messages if "mean_last_2.h5" in m)
    assert mean["races"] == 2 and f"{mean['finished']}/2 finished, mean reward " \
        f"{mean['reward']:.1f}" in said  # fmt: skip
    assert run["picks"]["mean"] == {"model": "tail_average", "finished": 7, "mean_race_time": 90.0}

    # the summary: holds, races, holds within 5 % of the run's report's best, fell back
    rows = {rule: row for rule, *row in end_guard.summary([run], [report])}
    assert rows["mean"] == [0, 7, 0, 0] and rows["mean|final"][1] in (3, 7)
    far = {**run, "picks": {**run["picks"], "mean": {**model(300, 10), "mean_race_time": 95.0,
                                                     "model": "tail_average"}}}  # fmt: skip
    assert end_guard.summary([far], [report])[0] == ("mean", 1, 10, 0, 0)  # 5.6 % over the best
    near = {**far["picks"]["mean"], "mean_race_time": 94.5}  # 5.0 % over: within
    assert end_guard.within(near, model(200, 10), 10) and not end_guard.within(near, None, 10)

    fewer, more = {"finished": 3, "reward": 9.0}, {"finished": 5, "reward": 1.0}
    assert end_guard.choose(fewer, more, more) == {
        "mean": "tail_average", "mean|final": "final", "mean|best": "best",
        "best of all": "best"}  # fmt: skip
    same = {"finished": 5, "reward": 2.0}  # as many races, a higher reward: only ranks differ
    assert end_guard.choose(same, fewer, more)["best of all"] == "tail_average"
    assert end_guard.choose(more, fewer, same) == {  # the mean holds its races: kept but by rank
        "mean": "tail_average", "mean|final": "tail_average", "mean|best": "tail_average",
        "best of all": "best"}  # fmt: skip


def test_end_guard_counts_the_runs_from_a_report_on_apart(tmp_path, monkeypatch, capsys):
    end_guard = load_benchmark("end_guard")
    pick = {"model": "best", "finished": 10, "mean_race_time": 90.0}
    picks = {rule: pick for rule in end_guard.RULES}
    saved = [{"report": f"{n}-recipe", "run": n, "track": "farm", "picks": picks} for n in "abc"]
    (tmp_path / "saved.json").write_text(json.dumps(saved))
    (tmp_path / "none.json").write_text("[]")  # no report: no best to be within 5 % of
    argv = ["end_guard.py", str(tmp_path / "none.json"), "--saved", str(tmp_path / "saved.json")]
    monkeypatch.setattr("sys.argv", [*argv, "--from", "b-recipe"])
    end_guard.main()
    out = capsys.readouterr().out
    assert "\n3 runs | rule" in out and "\n2 runs from b-recipe | rule" in out
    assert out.count("best of all | 3 | 30/30 | 0") == 1
    assert out.count("best of all | 2 | 20/20 | 0") == 1
    monkeypatch.setattr("sys.argv", [*argv, "--from", "d-recipe"])
    with pytest.raises(SystemExit) as stop:
        end_guard.main()
    assert stop.value.code == 2 and "no run of that report" in capsys.readouterr().err
