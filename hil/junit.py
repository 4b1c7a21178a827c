"""JUnit XML without pytest: ``hil run --junit FILE`` and ``hil campaign FILE --junit FILE``.

One ``<testsuite>`` per campaign (or run), one ``<testcase>`` per cell: ``fail``
becomes ``<failure>``, ``error`` becomes ``<error>``, and every measurement is a
``<property name="hil_<measurement>" value=...>`` with the outcome, the run
directory, the firmware name and version, as the pytest plugin records them for
``--junitxml`` (``docs/pytest.md``).  CI systems (GitLab, Jenkins, GitHub test
reporters) read it as they read pytest's.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence


@dataclass
class Case:
    """One test case: a cell or a run."""

    name: str
    classname: str
    outcome: str  # pass | fail | error
    reason: str | None = None
    time_s: float = 0.0
    properties: Mapping[str, Any] = field(default_factory=dict)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.9g}"
    return "" if value is None else str(value)


def write_junit(path: str | os.PathLike, suite: str, cases: Sequence[Case]) -> Path:
    """Write the suite to ``path`` (atomically); returns the path."""
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(cases)),
                       failures=str(sum(c.outcome == "fail" for c in cases)),
                       errors=str(sum(c.outcome == "error" for c in cases)), skipped="0",
                       time=f"{sum(c.time_s for c in cases):.3f}")
    for c in cases:
        tc = ET.SubElement(ts, "testcase", classname=c.classname, name=c.name, time=f"{c.time_s:.3f}")
        if c.properties:
            props = ET.SubElement(tc, "properties")
            for k, v in c.properties.items():
                ET.SubElement(props, "property", name=str(k), value=_text(v))
        if c.outcome == "fail":
            ET.SubElement(tc, "failure", message=(c.reason or "failed")[:1000]).text = c.reason or ""
        elif c.outcome == "error":
            ET.SubElement(tc, "error", message=(c.reason or "error")[:1000]).text = c.reason or ""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + f".tmp{os.getpid()}")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, target)
    return target


def run_case(result: Any, classname: str = "hil.run") -> Case:
    """A :class:`~hil_shared.documents.RunResult` as a test case: its measurements as ``hil_*`` properties."""
    props: dict[str, Any] = {"hil_outcome": result.outcome, "hil_run_dir": result.run_dir,
                             "hil_dut_name": result.dut.name or result.dut.label,
                             "hil_firmware_version": result.dut.firmware_version}
    for m in result.measurements:
        if m.value is not None:
            props[f"hil_{m.name}"] = m.value
    name = f"{result.condition} {result.dut.name or result.dut.label or ''}".strip()
    return Case(name=name, classname=classname, outcome=result.outcome, reason=result.reason,
                time_s=float((result.timing or {}).get("run_wall_s") or 0.0), properties=props)
