"""The package's import structure: no cycle, stages imported only by later stages, the robot typed everywhere.

Imports are read from the source (every ``import`` statement, the ones inside functions included), so a cycle
cannot hide behind a function-local import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gbc_mj"

# The layers, in run order; a module may import its own layer and the ones before it, never a later one.
# base: conventions, containers, numerics, files; robot and human: the two bodies every stage shares; then the
# stages; app: configuration, the pipeline that runs the stages, review of outputs, the command line.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("errors", "conventions", "rowops", "transforms", "types", "atomic", "lock", "derivatives",
              "smpl_joints")),
    ("robot", ("robot",)),
    ("human", ("human",)),
    ("load", ("load",)),
    ("retarget", ("retarget",)),
    ("post", ("post",)),
    ("sim", ("sim",)),
    ("checks", ("validate",)),
    ("export", ("export",)),
    ("viz", ("viz",)),
    ("app", ("config", "pipeline", "converter", "review", "samples", "_sample_planner", "cli", "__init__",
             "__main__")),
)


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__" and len(parts) > 2:
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the gbc_mj modules it imports anywhere in its source."""

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = {}
    for mod, path in mods.items():
        pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                subs = [f"{base}.{a.name}" for a in node.names]
                names = [n for n in subs if n in mods] or [base]
            else:
                continue
            for n in names:
                if n.split(".")[0] == "gbc_mj" and (r := resolve(n)) and r != mod:
                    found.add(r)
        edges[mod] = found
    return edges


def _layer(mod: str) -> int:
    parts = mod.split(".")
    first = parts[1] if len(parts) > 1 else "__init__"
    for i, (_, members) in enumerate(LAYERS):
        if first in members:
            return i
    raise AssertionError(f"{mod}: in no layer of LAYERS; add it where it belongs in the run order")


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return _imports(_modules())


def test_no_import_cycle(graph: dict[str, set[str]]) -> None:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_stages_import_only_earlier_layers(graph: dict[str, set[str]]) -> None:
    bad = [f"{m} ({LAYERS[_layer(m)][0]}) imports {d} ({LAYERS[_layer(d)][0]})"
           for m, deps in sorted(graph.items()) for d in sorted(deps) if _layer(d) > _layer(m)]
    assert not bad, "imports against the run order:\n" + "\n".join(bad)


def test_robot_imports_no_stage(graph: dict[str, set[str]]) -> None:
    base = {f"gbc_mj.{m}" for m in LAYERS[0][1]}
    bad = [f"{m} imports {d}" for m, deps in graph.items() if m.startswith("gbc_mj.robot")
           for d in deps if not (d.startswith("gbc_mj.robot") or d in base)]
    assert not bad, bad


def test_the_robot_is_typed() -> None:
    """Every parameter named ``robot`` is annotated, not with ``Any``, and optional only where it says so."""
    bad = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                a = node.args
                pos = [*a.posonlyargs, *a.args]
                defaults = dict(zip([x.arg for x in pos[len(pos) - len(a.defaults):]], a.defaults, strict=True))
                defaults.update({x.arg: d for x, d in zip(a.kwonlyargs, a.kw_defaults, strict=True) if d})
                for arg in (*pos, *a.kwonlyargs):
                    if arg.arg != "robot":
                        continue
                    ann = "" if arg.annotation is None else ast.unparse(arg.annotation)
                    none_default = isinstance(defaults.get("robot"), ast.Constant) and defaults["robot"].value is None
                    if not ann or "Any" in ann or (none_default and "None" not in ann):
                        bad.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name}: {ann or '-'}")
    assert not bad, bad


def test_the_checker_sees_function_local_imports(tmp_path: Path) -> None:
    """The graph counts an import inside a function (the way cycles used to hide)."""
    pkg = tmp_path / "gbc_mj"
    (pkg / "a").mkdir(parents=True)
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("from gbc_mj.a import y\n")
    (pkg / "a" / "y.py").write_text("def f():\n    from gbc_mj.a.x import g  # hidden\n")
    mods = {"gbc_mj.a": pkg / "a" / "__init__.py", "gbc_mj.a.x": pkg / "a" / "x.py", "gbc_mj.a.y": pkg / "a" / "y.py"}
    edges = _imports(mods)
    assert edges["gbc_mj.a.x"] == {"gbc_mj.a.y"} and edges["gbc_mj.a.y"] == {"gbc_mj.a.x"}
