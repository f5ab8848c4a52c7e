"""Whether a recipe passes the rule written down before its runs.

Every study of ``docs/training.md`` writes its rule before the runs start: conditions on the
issue's figures of the runs' models, raced from seeds 0-9 by ``benchmarks/recipe_report.py``
(e.g. "the run's model holds in every seed, within 5 % of its run's best in 3 of 3, with a
median race time no higher than the default's 143.52 s"). This script checks such a rule on the
reports' JSON files, so that the verdict is a command anyone can run again, not a sum by hand.

The model judged is ``--model``: ``model``, the run's model (what ``checkpoints/best`` named when
the report was made: the mean of the last checkpoints where the loop ended on it), or
``final``, ``best`` or ``tail_average`` (the report's ``--average K``). Over the reports' runs:

* ``runs``: how many runs;
* ``holds``: runs whose model finishes at least 9 of 10 races (the issue's bar; 9 in 10 of
  ``--races``, the reports' own);
* ``within``: runs whose model holds with a mean race time at most ``--gap`` (5 %) over the
  run's best checkpoint's (over the races that one finished; a best that finished none counts
  as not within);
* ``median``: the median of the models' mean race times, a model that does not hold counting as
  the slowest (``inf``);
* ``under``: runs whose model holds in at most ``--bar`` seconds;
* ``not_fewer``: runs whose model finishes at least as many races as the run's final;
* ``last``, ``last_holding``: races the last K checkpoints finish, and how many of those
  checkpoints hold, over all runs (reports made with ``--last K``).

Each quantity also exists for every other model, as ``final.median``, ``best.holds`` and so on.
A condition is ``QUANTITY OP VALUE``, with OP one of ``>= <= > < =`` and VALUE a number or
another quantity:

    python benchmarks/recipe_rule.py benchmarks/results/offroad-mountain-recipe.json \\
        --require holds=runs within=runs 'median<=143.52' 'last>=217'
    python benchmarks/recipe_rule.py benchmarks/results/endavg-raceway-c-recipe.json \\
        --require holds=runs 'within>=2' 'median<=final.median' not_fewer=runs

It prints each run's figures, every quantity and each condition, then PASS or FAIL (exit code 0
either way; 2 for a condition or a report it cannot read).
"""

from __future__ import annotations

import argparse
import json
import math
import operator
import re
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # the reports' own rule for a model that holds
from recipe_report import holds, within  # noqa: E402

MODELS = ("model", "final", "best", "tail_average")
OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt, "=": operator.eq}
CONDITION = re.compile(r"^\s*([\w.]+)\s*(>=|<=|>|<|==?)\s*([\w.+-]+)\s*$")


def run_model(row: dict, root: Path | None) -> dict | None:
    """The run's model of a report row: its ``model`` entry, or, for a report made before
    reports recorded it, what the run folder's ``checkpoints/best`` names (under ``root``),
    matched to the row's ``best``, ``final`` or ``tail_average``; ``None`` where unknown."""
    if row.get("model"):
        return row["model"]
    pointer = root / row["run"] / "checkpoints" / "best" if root else None
    if pointer is None or not pointer.is_file():
        return None
    name = pointer.read_text().strip()
    if name.startswith("mean_last_"):  # the report's mean, if it is of as many checkpoints
        tail = row.get("tail_average") or {}
        return tail if name == f"mean_last_{len(tail.get('averaged_from', ()))}.h5" else None
    return next((row[k] for k in ("best", "final") if (row.get(k) or {}).get("checkpoint") == name),
                None)  # fmt: skip


def race_time(result: dict | None, races: int = 10) -> float:
    """A raced model's mean race time, ``inf`` where it does not hold (of ``races`` races)."""
    if not result or not holds(result, races) or result["mean_race_time"] is None:
        return math.inf
    return float(result["mean_race_time"])


def _mean_time(result: dict | None) -> float:
    """A raced model's mean race time over the races it finished (``inf``: none)."""
    t = (result or {}).get("mean_race_time")
    return math.inf if t is None else float(t)


def quantities(
    rows: list[dict], models: list[dict], gap: float, bar: float, races: int = 10
) -> dict:
    """The rule's figures of one model per run (``models[i]`` of ``rows[i]``), each raced
    ``races`` times."""
    times = [race_time(m, races) for m in models]
    last = [r["last"] for r in rows if r.get("last")]
    return {
        "runs": len(rows),
        "holds": sum(t < math.inf for t in times),
        "within": sum(
            within(m, r.get("best"), races, gap) for m, r in zip(models, rows, strict=True)
        ),
        "median": statistics.median(times) if times else math.inf,
        "under": sum(t <= bar for t in times if t < math.inf),
        "not_fewer": sum(
            m["finished"] >= (r.get("final") or {}).get("finished", 0)
            for m, r in zip(models, rows, strict=True)
        ),
        "last": sum(t["finished"] for t in last) if len(last) == len(rows) else math.nan,
        "last_holding": sum(t["holding"] for t in last) if len(last) == len(rows) else math.nan,
    }


def all_quantities(
    rows: list[dict], judged: str, root: Path | None, gap: float, bar: float, races: int = 10
) -> dict[str, float]:
    """Every quantity (:func:`quantities`): the judged model's by name, every model's as
    ``MODEL.NAME`` (the run's model only where every run's is known)."""
    out: dict[str, float] = {}
    for name in MODELS:
        picks = [run_model(r, root) if name == "model" else r.get(name) for r in rows]
        if any(p is None for p in picks):
            continue
        q = quantities(rows, picks, gap, bar, races)
        out.update({f"{name}.{k}": v for k, v in q.items()})
        if name == judged:
            out.update(q)
    return out


def check(condition: str, values: dict) -> tuple[float, float, bool]:
    """A condition's left value, right value and whether it holds.

    Raises:
        ValueError: not ``QUANTITY OP VALUE``, or a quantity these reports do not have.
    """
    match = CONDITION.match(condition)
    if not match:
        raise ValueError(f"{condition!r}: need QUANTITY OP VALUE, e.g. 'median<=143.52'")
    left, op, right = match.groups()

    def value(text: str) -> float:
        if text in values:
            return values[text]
        try:
            return float(text)
        except ValueError:
            known = ", ".join(sorted(values))
            raise ValueError(f"{condition!r}: no quantity {text!r} (known: {known})") from None

    a, b = value(left), value(right)
    return a, b, OPS["=" if op == "==" else op](a, b)


def _raced(result: dict | None, races: int) -> str:
    if not result:
        return "—"
    t = result["mean_race_time"]
    return f"{result['finished']}/{races} {'—' if t is None else f'{t:.2f} s'}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path, help="recipe_report.py JSON files")
    parser.add_argument("--require", nargs="+", default=[], metavar="CONDITION")
    parser.add_argument(
        "--model", choices=MODELS, default="model", help="the model judged (model: the run's)"
    )
    parser.add_argument(
        "--root", type=Path, default=None, help="the run folders (reports without a model)"
    )
    parser.add_argument("--gap", type=float, default=0.05, help="'within' of the best: 0.05")
    parser.add_argument("--bar", type=float, default=math.inf, help="'under': seconds")
    parser.add_argument("--races", type=int, default=10, help="the reports' --races")
    args = parser.parse_args()
    rows = []
    for path in args.reports:
        try:
            loaded = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            parser.exit(2, f"recipe_rule.py: {path}: {err}\n")
        if not isinstance(loaded, list) or not all(isinstance(r, dict) for r in loaded):
            parser.exit(2, f"recipe_rule.py: {path}: not a recipe_report.py JSON list\n")
        rows += loaded
    values = all_quantities(rows, args.model, args.root, args.gap, args.bar, args.races)
    if "runs" not in values:
        known = "a report made before it recorded the run's model needs --root"
        parser.exit(2, f"recipe_rule.py: --model {args.model}: not known for every run ({known})\n")
    try:  # every condition read before anything is printed
        verdicts = [(condition, *check(condition, values)) for condition in args.require]
    except ValueError as err:
        parser.exit(2, f"recipe_rule.py: {err}\n")
    print(
        f"run | seed | run's model | best | final | {args.model} vs best | last: holding, finished"
    )
    for r in rows:
        m, b, last = run_model(r, args.root), r.get("best"), r.get("last") or {}
        judged = r.get(args.model) if args.model != "model" else m
        t, bt = race_time(judged, args.races), _mean_time(b)
        gap = f"{100 * (t / bt - 1):+.1f} %" if math.isfinite(t) and math.isfinite(bt) else "—"
        print(f"{r['run']} | {r['seed']} | {(m or {}).get('checkpoint', 'unknown')} "
              f"{_raced(m, args.races)} | {_raced(b, args.races)} | "
              f"{_raced(r.get('final'), args.races)} | {gap} | "
              f"{last.get('holding', '—')}, {last.get('finished', '—')}")  # fmt: skip
    print(
        f"\n{args.model}: "
        + ", ".join(
            f"{k} {values[k]:g}"
            for k in (
                "runs",
                "holds",
                "within",
                "median",
                "under",
                "not_fewer",
                "last",
                "last_holding",
            )
        )
    )
    for condition, a, b, ok in verdicts:
        print(f"{condition}: {a:g} vs {b:g}: {'yes' if ok else 'no'}")
    if verdicts:
        print("PASS" if all(ok for *_, ok in verdicts) else "FAIL")


if __name__ == "__main__":
    main()
