"""The code's layout: the import graph of the project's modules has no cycle (type-only and
function-local imports included), the packages import downwards only (bench -> train ->
annotators/pipeline), ``pipeline/`` does not reach into the review tool, no function of the
trainer or the pipeline's stages is longer than a reader holds at once, and a unit id becomes a
file name in one place only."""
from __future__ import annotations

import ast
import re
from pathlib import Path

from conftest import ROOT


PACKAGES = ("pipeline", "annotators", "train", "bench")


def _modules(*packages: str, root: Path = ROOT) -> dict[str, Path]:
    out = {}
    for package in packages:
        for f in sorted((root / package).rglob("*.py")):
            name = ".".join(f.relative_to(root).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = f
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Every module named by an import anywhere in the file: at the top, inside functions and
    under ``if TYPE_CHECKING:`` (a type-only circle is still two modules that need each other)."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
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


def _graph(*packages: str, root: Path = ROOT) -> dict[str, set[str]]:
    mods = _modules(*packages, root=root)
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
                if m in mods and m != name and m not in packages:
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


def test_import_graph_has_no_cycle():
    cycle = _cycle(_graph(*PACKAGES))
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_check_can_fail():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_the_graph_sees_type_only_and_function_local_imports(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n")
    (pkg / "b.py").write_text("def f():\n    from pkg.a import A\n")
    assert _cycle(_graph("pkg", root=tmp_path)) == ["pkg.a", "pkg.b", "pkg.a"]


def test_packages_import_downwards_only():
    """bench may import train, annotators and pipeline; train may not import bench; annotators
    and pipeline import neither."""
    below = {"bench": set(PACKAGES), "train": {"train", "annotators", "pipeline"},
             "annotators": {"annotators", "pipeline"}, "pipeline": {"annotators", "pipeline"}}
    bad = sorted(f"{a} -> {b}" for a, deps in _graph(*PACKAGES).items() for b in deps
                 if b.split(".")[0] not in below[a.split(".")[0]])
    assert not bad, bad


MAX_FUNCTION_LINES = 80


def _long_functions(*folders: str, root: Path = ROOT) -> dict[str, int]:
    out = {}
    for folder in folders:
        for f in sorted((root / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(f.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        out[f"{f.relative_to(root).as_posix()}:{node.name}"] = lines
    return out


def test_no_long_functions_in_the_trainer_or_the_stages():
    long = _long_functions("train", "pipeline/stages")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_the_length_check_can_fail(tmp_path):
    (tmp_path / "m").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "m" / "f.py").write_text(f"def short():\n    pass\n\n\ndef long():\n{body}")
    assert _long_functions("m", root=tmp_path) == {"m/f.py:long": MAX_FUNCTION_LINES + 1}


def test_pipeline_does_not_import_the_review_tool():
    for name, path in _modules("pipeline").items():
        bad = sorted(m for m in _imports(name, path) if m.startswith("annotators.review"))
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_unit_ids_become_file_names_in_one_place():
    pattern = re.compile(r"""replace\((['"])/\1,\s*(['"])__\2\)""")
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sorted(ROOT.glob("*/**/*.py")) if ".venv" not in p.parts
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == ["pipeline/run_folder.py:" + hits[0].rsplit(":", 1)[1]] and len(hits) == 1, hits
