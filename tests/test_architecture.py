"""The shape of the codebase: no import cycle, small modules, lazy imports only where said.

These read kartrl's source with :mod:`ast`; they import nothing of it.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "kartrl"
MAX_LINES = 400
LAZY = "# lazy:"


def modules() -> dict[str, Path]:
    """``kartrl.x.y`` -> its file, for every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports(path: Path, name: str, known: dict[str, Path]) -> list[tuple[str, ast.AST, bool]]:
    """``(module imported, node, at module level)`` for every kartrl import in ``path``,
    ``if TYPE_CHECKING:`` blocks left out (they never run)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            inner = top and not isinstance(
                child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
            )
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append((alias.name, child, top))
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - child.level + 1]
                                    + ([base] if base else []))  # fmt: skip
                for alias in child.names:
                    full = f"{base}.{alias.name}"
                    found.append((full if full in known else base, child, top))
            visit(child, inner)

    visit(tree, True)
    return [(m, n, t) for m, n, t in found if m == "kartrl" or m.startswith("kartrl.")]


def graph() -> dict[str, set[str]]:
    """Module -> the modules importing it runs. Importing ``a.b.c`` also runs the packages
    ``a.b`` and ``a`` (their ``__init__``), so those count as imported too; the root package
    ``kartrl`` (which only registers the env) is left out."""
    known = modules()
    edges: dict[str, set[str]] = {name: set() for name in known}
    for name, path in known.items():
        for target, _, _ in imports(path, name, known):
            while target not in known and "." in target:
                target = target.rpartition(".")[0]
            while target in known and target != "kartrl":
                if target != name and not name.startswith(target + "."):
                    edges[name].add(target)
                target = target.rpartition(".")[0]
    return edges


def test_no_import_cycle_function_level_imports_included():
    edges = graph()
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt) :] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)


def test_no_module_over_400_lines():
    long = {str(p.relative_to(PACKAGE.parent)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}  # fmt: skip
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def function_level_imports() -> list[str]:
    """Imports inside functions that do not say why with ``# lazy: <reason>``."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for inner in ast.walk(node):
                if isinstance(inner, ast.Import | ast.ImportFrom):
                    here = lines[inner.lineno - 1]
                    above = lines[inner.lineno - 2] if inner.lineno > 1 else ""
                    if LAZY not in here and not above.strip().startswith(LAZY):
                        bad.append(f"{path.relative_to(PACKAGE.parent)}:{inner.lineno}")
    return bad


def test_function_level_imports_are_only_the_documented_lazy_ones():
    bad = function_level_imports()
    assert not bad, f"function-level imports without '{LAZY} <why>': {bad}"


def test_a_new_env_kind_and_a_new_priority_rule_are_one_module_and_one_line_each(
    monkeypatch, tmp_path
):
    """What docs/architecture.md promises, with throw-away ones: a builder module plus its line
    in ENV_KINDS, a rule class plus its line in PRIORITIES, and `kartrl train` takes both."""
    import numpy as np
    from typer.testing import CliRunner

    from kartrl.cli import app
    from kartrl.envs.registry import ENV_KINDS, EnvKind
    from kartrl.replay.priorities import PRIORITIES, PriorityRule
    from kartrl.runs import RunStore

    class LatestFirst(PriorityRule):
        """Newer sequences are likelier: the priority is the start's write number."""

        def refresh(self, store, slots, mask, new, current):
            return 1.0 + store.step_id[slots[:, 0]].astype(np.float64)

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    monkeypatch.setitem(
        ENV_KINDS,
        "corridor",
        EnvKind("corridor", "throwaway_kind:make_corridor", "a test corridor"),
    )
    monkeypatch.setitem(PRIORITIES, "latest", LatestFirst)
    result = CliRunner().invoke(app, [
        "train", "--env", "corridor", "--preset", "tiny", "--steps", "200",
        "--set", "replay.priority=latest", "--run-dir", str(tmp_path / "run"),
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    store = RunStore.open(tmp_path / "run")
    assert store.config.env.kind == "corridor" and store.config.replay.priority == "latest"
    episodes = store.read_table("episodes")
    assert len(episodes["step"]) > 3 and episodes["finished"].any()
    assert len(store.read_table("updates")["loss"]) > 10
    listing = CliRunner().invoke(app, ["runs", "list", str(tmp_path), "--json"])
    assert '"track": "corridor"' in listing.output  # labelled by its env, not a track
