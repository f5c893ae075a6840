"""The layout of the package: no import cycle anywhere, the study's report apart from its
running, no module over 800 lines, and docs/layout.md naming every folder and module of
scrnn_lite/ and data_tools/."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scrnn_lite", "data_tools")
MAX_LINES = 800
TOO_LONG_FOR_NOW: set[str] = set()  # none: every module is held to MAX_LINES


def _module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the packages (``pkg.__init__`` as
    ``pkg``)."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _imported(name: str, path: Path, modules: set[str]) -> set[str]:
    """The modules of the packages that ``name`` imports, at its top or inside functions."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            base = ".".join(p for p in (base if node.level else "", node.module or "") if p)
            # "from . import threads" imports a module; "from .viz import plot_pose" a name
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                       for a in node.names]  # fmt: skip
        else:
            continue
        out |= {t for t in targets if t in modules and t != name}
    return out


def import_graph() -> dict[str, set[str]]:
    files = _module_files()
    return {name: _imported(name, path, set(files)) for name, path in files.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph``, each as the path from a module back to itself."""
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                found.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


@pytest.mark.parametrize("package", ["scrnn_lite.teaching", "scrnn_lite.viz"])
def test_no_import_cycle_among_the_modules_of(package):
    graph = import_graph()
    inside = {n: {m for m in graph[n] if m.startswith(package)}
              for n in graph if n.startswith(package)}  # fmt: skip
    assert len(inside) > 5
    assert cycles(inside) == []


def test_no_import_cycle_in_either_package():
    graph = import_graph()
    assert len(graph) > 60
    assert cycles(graph) == []


def test_the_report_depends_on_the_runs_records_not_on_their_running():
    graph = import_graph()
    running = {"scrnn_lite.study.running", "scrnn_lite.study.jobs", "scrnn_lite.study.start"}
    for name in ("scores", "plots", "report", "runs", "presets"):
        assert not graph[f"scrnn_lite.study.{name}"] & running, name
    # nothing of the model, training or evaluation knows the study
    outside = {n for n in graph if n.startswith("scrnn_lite.") and ".study" not in n}
    users = {n for n in outside if any(m.startswith("scrnn_lite.study") for m in graph[n])}
    assert users == {"scrnn_lite.cli"}


def test_the_fast_model_imports_the_reference_model_alone():
    graph = import_graph()
    reference = {f"scrnn_lite.{m}" for m in
                 ("attention", "cells", "config", "errors", "predictor", "scrnn")}  # fmt: skip
    for name in (n for n in graph if n.startswith("scrnn_lite.fast")):
        outside = {m for m in graph[name] if m.startswith("scrnn_lite.")
                   and not m.startswith("scrnn_lite.fast")}  # fmt: skip
        assert outside <= reference, (name, outside - reference)


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_is_over_800_lines():
    long = {
        str(path.relative_to(ROOT)): n
        for path in _module_files().values()
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert set(long) <= TOO_LONG_FOR_NOW, long


@pytest.mark.parametrize("package", ["scrnn_lite.teaching", "scrnn_lite.viz"])
def test_the_package_re_exports_every_public_name_of_its_modules(package):
    """``teaching.NAME`` / ``viz.NAME``: what the notebooks and the library call."""
    pkg = importlib.import_module(package)
    missing = []
    for name, path in _module_files().items():
        if not name.startswith(package + "."):
            continue
        module = importlib.import_module(name)
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef | ast.ClassDef):
                names = [node.name]
            elif isinstance(node, ast.Assign):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names = [node.target.id]
            else:
                names = []
            for public in (n for n in names if not n.startswith("_")):
                if getattr(pkg, public, None) is not getattr(module, public):
                    missing.append(f"{name}.{public}")
                elif public not in pkg.__all__:
                    missing.append(f"{name}.{public} (not in __all__)")
    assert not missing


# --- docs/layout.md against the tree ---------------------------------------------------

LAYOUT = ROOT / "docs" / "layout.md"


def _documented(doc: Path = LAYOUT) -> list[str]:
    """The paths of the tree in docs/layout.md: its one ``text`` block, an entry a line,
    indented two spaces per level below its folder (a name ending in "/")."""
    block = re.search(r"^```text\n(.*?)^```", doc.read_text(), re.S | re.M)
    assert block, "docs/layout.md has no ```text block with the tree"
    paths, folders = [], []
    for line in block.group(1).splitlines():
        depth, rest = divmod(len(line) - len(line.lstrip(" ")), 2)
        assert not rest and depth <= len(folders), f"indentation of {line!r}"
        name = line.split()[0]
        folders[depth:] = []
        paths.append("".join(folders) + name)
        if name.endswith("/"):
            folders.append(name)
    return paths


def _existing() -> set[str]:
    """The folders and modules of the packages, as docs/layout.md names them."""
    out = set()
    for package in PACKAGES:
        out.add(f"{package}/")
        for path in (ROOT / package).rglob("*"):
            rel = path.relative_to(ROOT).as_posix()
            if "__pycache__" in rel or path.name.startswith("."):
                continue
            if path.is_dir():
                out.add(rel + "/")
            elif path.suffix == ".py":
                out.add(rel)
    return out


def test_layout_md_names_every_folder_and_module_and_nothing_else():
    documented = _documented()
    assert len(documented) == len(set(documented)), "a path is named twice"
    existing = _existing()
    assert sorted(set(documented) - existing) == [], "named in docs/layout.md, not in the tree"
    assert sorted(existing - set(documented)) == [], "in the tree, not in docs/layout.md"


def test_layout_md_tree_reader_nests_by_indentation(tmp_path):
    doc = tmp_path / "layout.md"
    doc.write_text("```text\na/   x\n  b.py   y\n  c/\n    d.py\ne.py\n```\n")
    assert _documented(doc) == ["a/", "a/b.py", "a/c/", "a/c/d.py", "e.py"]
