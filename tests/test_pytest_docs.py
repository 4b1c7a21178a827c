"""docs/pytest.md names exactly the fixtures `pytest --fixtures` shows for the plugin, with their scopes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _documented() -> dict[str, str]:
    text = (ROOT / "docs" / "pytest.md").read_text()
    section = text.split("## Fixtures", 1)[1].split("\n## ", 1)[0]
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `([a-z_]+)` \| (function|session) \|", section, re.M)}


def _listed(tmp_path: Path) -> dict[str, str]:
    proc = subprocess.run([sys.executable, "-m", "pytest", "--fixtures", "-p", "no:cacheprovider"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 5), proc.stderr[-2000:]
    block = proc.stdout.split("fixtures defined from hil.pytest_plugin", 1)[1].split("\n---", 1)[0]
    block = block.split("\n====", 1)[0]
    out = {}
    for m in re.finditer(r"^([a-z_]+)( \[session scope\])? -- ", block, re.M):
        out[m.group(1)] = "session" if m.group(2) else "function"
    return out


def test_docs_pytest_md_lists_every_fixture_of_the_plugin_with_its_scope(tmp_path):
    listed = _listed(tmp_path)
    assert {"hil_run", "hil_result", "hil_run_cell", "hil_out"} <= set(listed)
    assert _documented() == listed
