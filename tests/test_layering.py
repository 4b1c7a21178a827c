"""The architecture's import rules, checked on the source:

* ``hil.kernel`` imports nothing from the plant, the DUT side, the reports or
  the orchestration (no arrow runs from the kernel up);
* the plant emulator and the DUT side never import each other (the DUT knows
  only the protocol, which is what makes it swappable for real firmware).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RULES = {
    "hil/kernel": ("plant_emulator", "dut_adapters", "reports", "hil.orchestration"),
    "plant_emulator": ("dut_adapters", "reports", "hil.orchestration"),
    "dut_adapters": ("plant_emulator", "reports", "hil.orchestration"),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", sorted(RULES))
def test_package_does_not_import_forbidden_layers(package):
    forbidden = RULES[package]
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no sources under {package}"
    offences = [
        f"{f.relative_to(ROOT)} imports {name}"
        for f in files
        for name in _imports(f)
        if any(name == bad or name.startswith(bad + ".") for bad in forbidden)
    ]
    assert offences == []
