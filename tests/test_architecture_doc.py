"""docs/architecture.md draws one run: its run-directory files and result.json's top-level keys are those of a
real run (emulator and reference DUT processes, lockstep, recorded)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import hil

DOC = Path(__file__).resolve().parent.parent / "docs" / "architecture.md"


def _listed(block: str) -> list[str]:
    """The backticked names between ``<!-- block -->`` and ``<!-- /block -->``."""
    m = re.search(rf"<!-- {block} -->(.*?)<!-- /{block} -->", DOC.read_text(), re.S)
    assert m is not None, f"docs/architecture.md has no {block} block"
    return re.findall(r"`([^`]+)`", m.group(1))


def _stated_count(after: str) -> int:
    m = re.search(rf"{after} (\d+) ", DOC.read_text())
    assert m is not None, f"docs/architecture.md states no count after {after!r}"
    return int(m.group(1))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("arch")
    res = hil.run("table1-1", "pid", duration_s=1.5, out=str(out), heartbeat_timeout_s=10.0, lockstep_timeout_s=20.0)
    assert res.outcome != "error", res.reason
    return Path(res.run_dir)


def test_the_doc_lists_the_files_of_a_real_run_directory_and_counts_them(run_dir):
    files = sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*") if p.is_file())
    listed = _listed("run-files")
    assert sorted(listed) == files
    assert _stated_count("The run directory of that run holds these") == len(files) == 11


def test_the_doc_lists_the_top_level_keys_of_a_real_result_json_and_counts_them(run_dir):
    keys = list(json.loads((run_dir / "result.json").read_text()))
    listed = _listed("result-keys")
    assert sorted(listed) == sorted(keys) and len(listed) == len(set(listed))
    assert _stated_count("has these") == len(keys)
    assert "force_window" in keys and "force_error" not in keys  # each figure once: in measurements
