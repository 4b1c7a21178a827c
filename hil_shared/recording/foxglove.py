"""The Foxglove layout shipped for ``recording.mcap``: force, error, pressures, commands and decoded frames.

``foxglove_layout.json`` beside this module is what :func:`layout` returns,
written out (``python -m hil_shared.recording.foxglove [FILE]`` writes it anew;
``tests/test_recording.py`` checks the two agree and that every path it plots
is a field of a real recording).  In Foxglove: Layouts, Import from file.
Every series is one MCAP message per sample on the recording's time base, so
the Plot panels draw 1 kHz lines against simulated time in lockstep.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hil_shared.recording.dbc_topics import decoded_topic
from hil_shared.recording.topics import (TOPIC_COMMAND, TOPIC_ERROR, TOPIC_EVENTS, TOPIC_FRAMES, TOPIC_SETPOINT,
                                         TOPIC_TRUTH)

LAYOUT_FILE = Path(__file__).with_name("foxglove_layout.json")

#: panel id -> (title, series paths): one Plot panel each
PLOTS = {
    "Plot!force": ("Force: reference and true force, N", (f"{TOPIC_SETPOINT}.force_ref_N", f"{TOPIC_TRUTH}.force_N")),
    "Plot!error": ("Force error F_ref - F, N", (f"{TOPIC_ERROR}.force_error_N",)),
    "Plot!pressures": ("Chamber pressures p1, p2, Pa", (f"{TOPIC_TRUTH}.p1_Pa", f"{TOPIC_TRUTH}.p2_Pa")),
    "Plot!commands": ("Commands as applied, V", tuple(f"{TOPIC_COMMAND}.{n}" for n in ("drive_V", "valve1_V",
                                                                                         "valve2_V"))),
    "Plot!decoded": ("DutCommand as sent on the bus (DBC-decoded), mV",
                     tuple(f"{decoded_topic('DutCommand')}.{n}" for n in ("DriveCmd", "Valve1Cmd", "Valve2Cmd"))),
    "Plot!sensors": ("PlantAnalog as sent on the bus (DBC-decoded), mV",
                     tuple(f"{decoded_topic('PlantAnalog')}.{n}" for n in ("P1Voltage", "P2Voltage"))),
}
#: panel id -> topic shown as raw messages
RAW = {"RawMessages!frames": TOPIC_FRAMES, "RawMessages!events": TOPIC_EVENTS}


def _plot(title: str, paths: tuple[str, ...]) -> dict:
    return {"title": title, "paths": [{"value": p, "enabled": True, "timestampMethod": "receiveTime"} for p in paths],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
            "isSynced": True, "xAxisVal": "timestamp"}


def _row(first, second, split: float = 50) -> dict:
    return {"direction": "row", "first": first, "second": second, "splitPercentage": split}


def layout() -> dict:
    """The layout as Foxglove stores it: panel configs by id, the mosaic that places them."""
    config = {pid: _plot(title, paths) for pid, (title, paths) in PLOTS.items()}
    config.update({pid: {"topicPath": topic, "diffEnabled": False} for pid, topic in RAW.items()})
    mosaic = {"direction": "column", "splitPercentage": 66,
              "first": {"direction": "column", "splitPercentage": 50,
                        "first": _row(_row("Plot!force", "Plot!error"), "Plot!pressures", 66),
                        "second": _row(_row("Plot!commands", "Plot!decoded"), "Plot!sensors", 66)},
              "second": _row("RawMessages!frames", "RawMessages!events", 60)}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1}, "layout": mosaic}


def plotted_paths() -> list[str]:
    """Every ``/topic.field`` the layout plots."""
    return [p for _, paths in PLOTS.values() for p in paths]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else LAYOUT_FILE
    out.write_text(json.dumps(layout(), indent=2) + "\n")
    print(f"Foxglove layout written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
