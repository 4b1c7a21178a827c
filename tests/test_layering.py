"""The architecture's import rules (docs/architecture.md), checked on the source.

The floors, bottom to top, as the tree shows them:

1. ``hil_shared`` (the shared floor: protocol, bus, settings, conditions, limits,
   the fault format, the run-directory documents, the recording format) imports
   nothing of the project above it;
2. ``plant_emulator``, ``dut_adapters`` and ``hil_reports`` (directory ``reports/``) stand on ``hil_shared`` only
   and never import each other (the DUT knows only the protocol: that is what makes
   it swappable for real firmware), nor ``hil``;
3. ``hil`` (run supervision, verdicts, campaigns, CLI, pytest plugin) is the top
   floor and the only package that imports the others.

No module imports itself back through a circle of imports, at any depth.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil_shared", "plant_emulator", "dut_adapters", "hil_reports", "hil")
#: import name -> its directory in the tree, where they differ (pyproject.toml's package-dir)
DIRECTORY = {"hil_reports": "reports"}

#: package -> the project packages it may import (besides itself)
ALLOWED = {
    "hil_shared": (),
    "plant_emulator": ("hil_shared",),
    "dut_adapters": ("hil_shared",),
    "hil_reports": ("hil_shared",),
    "hil": ("hil_shared", "plant_emulator", "dut_adapters", "hil_reports"),
}


def _imports(path: Path, top_level_only: bool = False) -> set[str]:
    """The modules ``path`` imports (relative imports resolved), at any depth or at module level only."""
    tree = ast.parse(path.read_text(), filename=str(path))
    module = _module_name(path) if path.resolve().is_relative_to(ROOT) else path.stem
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    nodes = ast.iter_child_nodes(tree) if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            if base:
                names.add(base)
                names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def _package_of(name: str) -> str | None:
    top = name.split(".")[0]
    return top if top in PACKAGES else None


def _module_name(path: Path) -> str:
    parts = list(path.resolve().relative_to(ROOT).with_suffix("").parts)
    parts[0] = {d: name for name, d in DIRECTORY.items()}.get(parts[0], parts[0])
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _all_modules() -> dict[str, Path]:
    return {_module_name(f): f for pkg in PACKAGES for f in _sources(pkg)}


def _sources(package: str) -> list[Path]:
    """The ``.py`` files of a package, found in its directory (``reports/`` for ``hil_reports``)."""
    return sorted((ROOT / DIRECTORY.get(package, package)).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_package_imports_only_the_floors_below_it(package):
    files = _sources(package)
    assert files, f"no sources under {package}"
    allowed = set(ALLOWED[package]) | {package}
    offences = sorted({f"{f.relative_to(ROOT).as_posix()} imports {name}" for f in files for name in _imports(f)
                       if _package_of(name) and _package_of(name) not in allowed})
    assert offences == []


def _import_graph(top_level_only: bool = True) -> dict[str, set[str]]:
    """Module -> the project modules it imports: when it is imported (module level), or anywhere in it."""
    modules = _all_modules()
    graph = {}
    for name, path in modules.items():
        targets = set()
        for imported in _imports(path, top_level_only=top_level_only):
            # "from a.b import c" names a.b and a.b.c: keep whichever is a module
            if imported in modules and imported != name:
                targets.add(imported)
        graph[name] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _without_packages(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Drop a package's arrows to its own sub-modules (an ``__init__`` re-exporting is not a circle)."""
    return {v: {w for w in ws if not w.startswith(v + ".")} for v, ws in graph.items()}


def test_no_circle_of_module_level_imports():
    assert _cycles(_without_packages(_import_graph(top_level_only=True))) == []


def test_no_circle_of_imports_at_any_level():
    """Function-level and TYPE_CHECKING imports count too: two modules that need each other are one module."""
    assert _cycles(_without_packages(_import_graph(top_level_only=False))) == []


def test_the_import_finder_sees_function_level_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "hil_shared" / "sub"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from .b import g\n    from ..top import h\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert {"hil_shared.sub.b", "hil_shared.sub.b.g", "hil_shared.top.h"} <= _imports(pkg / "a.py")
    assert _imports(pkg / "a.py", top_level_only=True) == set()


def test_the_cycle_finder_finds_a_circle():
    graph = {"a.x": {"a.y"}, "a.y": {"a.z"}, "a.z": {"a.x"}, "a.w": {"a.x"}}
    assert _cycles(graph) == [["a.x", "a.y", "a.z"]]


def test_the_rule_catches_an_upward_import(tmp_path):
    """The checker itself: a shared-floor file importing the plant or the top floor is an offence."""
    bad = tmp_path / "bad.py"
    bad.write_text("from plant_emulator.model.plant import Plant\nimport hil.cli\n")
    names = _imports(bad)
    assert {"plant_emulator.model.plant", "hil.cli"} <= names
    assert {_package_of(n) for n in names} - set(ALLOWED["hil_shared"]) == {"plant_emulator", "hil"}


def test_the_emulator_and_dut_sides_load_no_top_floor():
    """Importing the shared floor, the plant and the DUT runtime loads nothing of ``hil`` or ``hil_reports``."""
    code = ("import sys; import hil_shared.bus, hil_shared.run_settings, plant_emulator.session, "
            "dut_adapters.runtime; print(sorted({m.split('.')[0] for m in sys.modules} & {'hil', 'hil_reports', 'reports'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.strip() == "[]"


def test_no_source_imports_the_directory_name_reports():
    """``reports/`` is installed as ``hil_reports``: ``import reports`` works only from inside a checkout."""
    files = [f for f in sorted(ROOT.rglob("*.py")) if ".git" not in f.parts]
    offences = sorted(f"{f.relative_to(ROOT).as_posix()} imports {name}" for f in files
                      for name in _imports(f) if name.split(".")[0] == "reports")
    assert offences == []


def test_the_module_names_follow_the_package_dir_mapping():
    assert _module_name(ROOT / "reports" / "rerun_view.py") == "hil_reports.rerun_view"
    assert _module_name(ROOT / "reports" / "__init__.py") == "hil_reports"
    assert _module_name(ROOT / "hil" / "cli" / "view.py") == "hil.cli.view"
    assert "hil_reports.rerun_view" in _all_modules()
