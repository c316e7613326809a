"""The code's layout: the import graph of ``pipeline/`` has no cycle, ``pipeline/`` does not reach
into the review tool, and a unit id becomes a file name in one place only."""
from __future__ import annotations

import ast
import re
from pathlib import Path

from conftest import ROOT


def _modules(package: str) -> dict[str, Path]:
    out = {}
    for f in sorted((ROOT / package).rglob("*.py")):
        name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = f
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Every module named by an import anywhere in the file (functions included), but for those
    under ``if TYPE_CHECKING:``, which the program never runs."""
    is_pkg = path.name == "__init__.py"
    out = set()
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
                   for stmt in node.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name if is_pkg else name.rpartition(".")[0]
                parts = base.split(".")
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module
            subs = {f"{mod}.{a.name}" for a in node.names}
            out.update(subs)
            out.add(mod)
    return out


def _graph(package: str) -> dict[str, set[str]]:
    mods = _modules(package)
    graph = {}
    for name, path in mods.items():
        deps = set()
        found = _imports(name, path)
        for m in found:
            # ``from . import x`` names the package only to reach x: not an edge to the package
            if m in mods and m != name and not any(s.startswith(m + ".") and s in mods for s in found):
                deps.add(m)
            elif m not in mods:
                while "." in m and m not in mods:
                    m = m.rpartition(".")[0]
                if m in mods and m != name and m != package:
                    deps.add(m)
        graph[name] = deps
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v):
        state[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        state[v] = 2
        stack.pop()
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return None


def test_pipeline_import_graph_has_no_cycle():
    cycle = _cycle(_graph("pipeline"))
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_check_can_fail():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_pipeline_does_not_import_the_review_tool():
    for name, path in _modules("pipeline").items():
        bad = sorted(m for m in _imports(name, path) if m.startswith("annotators.review"))
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_unit_ids_become_file_names_in_one_place():
    pattern = re.compile(r"""replace\((['"])/\1,\s*(['"])__\2\)""")
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sorted(ROOT.glob("*/**/*.py")) if ".venv" not in p.parts
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == ["pipeline/run_folder.py:" + hits[0].rsplit(":", 1)[1]] and len(hits) == 1, hits
