"""benchmarks/recipe_rule.py: a study's rule checked on its recipe reports."""

from __future__ import annotations

import json
import math
import sys

import pytest
from run_files import load_benchmark

recipe_rule = load_benchmark("recipe_rule")


def raced(name: str, finished: int, time: float | None) -> dict:
    return {"checkpoint": name, "step": 0, "finished": finished, "mean_race_time": time}


def row(seed: int, model: dict | None, best: dict, final: dict, last: int = 70) -> dict:
    mean = {**raced("mean of 4", 10, 140.0), "averaged_from": ["w.h5", "x.h5", "y.h5", "z.h5"]}
    return {"run": f"study/arm/seed-{seed}", "seed": seed, "best": best, "final": final,
            "tail_average": mean, "model": model,
            "last": {"holding": 5, "finished": last, "races": 80}}  # fmt: skip


ROWS = [
    row(0, raced("mean_last_4.h5", 10, 130.9), raced("a.h5", 10, 129.9), raced("f.h5", 10, 129.9)),
    row(1, raced("mean_last_4.h5", 10, 145.7), raced("b.h5", 10, 131.8), raced("f.h5", 9, 155.8)),
    row(2, raced("c.h5", 9, 140.6), raced("c.h5", 9, 140.6), raced("f.h5", 6, 145.6)),
]


def test_the_quantities_of_the_runs_models_and_of_every_other_model():
    q = recipe_rule.all_quantities(ROWS, "model", None, gap=0.05, bar=141.0)
    assert q["runs"] == 3 and q["holds"] == 3 and q["within"] == 2  # seed 1 is 10.5 % over
    assert q["median"] == 140.6 and q["under"] == 2 and q["not_fewer"] == 3
    assert q["last"] == 210 and q["last_holding"] == 15
    # the final of seed 2 does not hold: it counts as the slowest
    assert q["final.holds"] == 2 and q["final.median"] == 155.8 and q["final.within"] == 1
    assert q["tail_average.median"] == 140.0 and q["best.within"] == 3
    assert recipe_rule.all_quantities(ROWS, "final", None, 0.05, 141.0)["holds"] == 2
    # with no bar, 'under' counts the models that hold: seed 2's final does not
    assert recipe_rule.all_quantities(ROWS, "final", None, 0.05, math.inf)["under"] == 2


@pytest.mark.parametrize(
    "condition, verdict",
    [("holds=runs", True), ("within=runs", False), ("median<=143.52", True),
     ("median < final.median", True), ("last>=217", False), ("not_fewer == 3", True)],
)  # fmt: skip
def test_a_condition_compares_a_quantity_with_a_number_or_another(condition, verdict):
    values = recipe_rule.all_quantities(ROWS, "model", None, 0.05, math.inf)
    assert recipe_rule.check(condition, values)[2] is verdict


@pytest.mark.parametrize("condition", ["holds>>2", "median", "speed<=3", "holds>=many"])
def test_a_condition_it_cannot_read_is_an_error(condition):
    values = recipe_rule.all_quantities(ROWS, "model", None, 0.05, math.inf)
    with pytest.raises(ValueError, match=r"QUANTITY OP VALUE|no quantity"):
        recipe_rule.check(condition, values)


def test_an_older_report_finds_the_runs_model_by_the_run_folders_pointer(tmp_path):
    old = [{**r, "model": None} for r in ROWS]
    assert "model.runs" not in recipe_rule.all_quantities(old, "final", None, 0.05, math.inf)
    for r, name in zip(old, ("mean_last_4.h5", "b.h5", "f.h5"), strict=True):
        (tmp_path / r["run"] / "checkpoints").mkdir(parents=True)
        (tmp_path / r["run"] / "checkpoints" / "best").write_text(name + "\n")
    picks = [recipe_rule.run_model(r, tmp_path) for r in old]
    assert picks == [old[0]["tail_average"], old[1]["best"], old[2]["final"]]
    # a mean of another number of checkpoints than the report's is not the report's mean
    (tmp_path / old[0]["run"] / "checkpoints" / "best").write_text("mean_last_3.h5\n")
    assert recipe_rule.run_model(old[0], tmp_path) is None


def test_the_script_prints_each_condition_and_the_verdict(tmp_path, monkeypatch, capsys):
    report = tmp_path / "study-recipe.json"
    report.write_text(json.dumps(ROWS))
    argv = ["recipe_rule.py", str(report), "--require", "holds=runs", "median<=143.52"]
    monkeypatch.setattr(sys, "argv", argv)
    recipe_rule.main()
    out = capsys.readouterr().out
    assert "holds=runs: 3 vs 3: yes" in out and out.rstrip().endswith("PASS")
    monkeypatch.setattr(sys, "argv", [*argv, "within=runs"])
    recipe_rule.main()
    assert capsys.readouterr().out.rstrip().endswith("FAIL")
    old = tmp_path / "old-recipe.json"  # a report from before reports recorded the model
    old.write_text(json.dumps([{**r, "model": None} for r in ROWS]))
    for path, condition in ((report, "speed>1"), (old, "holds>=1")):
        monkeypatch.setattr(sys, "argv", ["recipe_rule.py", str(path), "--require", condition])
        with pytest.raises(SystemExit) as exit_:
            recipe_rule.main()
        assert exit_.value.code == 2 and "|" not in capsys.readouterr().out  # nothing printed
