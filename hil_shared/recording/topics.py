"""What is in ``recording.mcap``: topic names, message layouts, schemas, the format version.

Both sides import this module: the writer builds its messages from the layouts
here and the reader decodes with them, so the file's contract is written once.

Two kinds of topics:

* **Per-step topics** (``/plant/truth``, ``/plant/sensors``, ``/plant/setpoint``,
  ``/plant/command``, ``/timing/tick``): one MCAP message per control step, so
  Foxglove's Plot panel draws them as 1 kHz series against the message time.
  They are fixed-layout ROS 1 messages (message encoding ``ros1``, schema
  encoding ``ros1msg``: little-endian fields packed in order, no padding).  The
  layout is a numpy structured dtype here; the schema text stored in the file
  is generated from the same field list, with a unit line for every field.
* **JSON topics** (``/run/metadata``, ``/run/summary``, ``/events``), encoding
  ``json`` with a JSON Schema.
* ``/can/frames``: the raw frames in batches of columns, binary ROS 1 arrays
  (:mod:`hil_shared.recording.frame_batch`, format 3) when the writer decodes the
  frames with the DBC, JSON columns when the caller gives the signals (and in
  every file of formats 1 and 2).

Every message's MCAP ``log_time`` is on one time base (:mod:`plant_emulator.recording.timebase`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: version of the recording layout; readers accept 1 (JSON column batches), 2 (fixed-layout per-step
#: topics) and 3 (``/can/frames`` as binary column batches)
SCHEMA_VERSION = 3

TOPIC_METADATA = "/run/metadata"
TOPIC_SUMMARY = "/run/summary"
TOPIC_FRAMES = "/can/frames"
TOPIC_TRUTH = "/plant/truth"
TOPIC_SENSORS = "/plant/sensors"
TOPIC_SETPOINT = "/plant/setpoint"
TOPIC_COMMAND = "/plant/command"
TOPIC_TICK = "/timing/tick"
TOPIC_EVENTS = "/events"
#: derived by the writer from truth and set-point rows of the same steps (Foxglove plots no difference of topics)
TOPIC_ERROR = "/plant/error"

#: every topic the recorder writes, in the order it registers them
TOPICS = (
    TOPIC_METADATA,
    TOPIC_FRAMES,
    TOPIC_TRUTH,
    TOPIC_SENSORS,
    TOPIC_SETPOINT,
    TOPIC_COMMAND,
    TOPIC_TICK,
    TOPIC_ERROR,
    TOPIC_EVENTS,
    TOPIC_SUMMARY,
)

METADATA_RECORD_NAME = "hil.run"
#: name of the MCAP attachment holding the DBC the frames are decoded with (``frame_signals="dbc"``)
DBC_ATTACHMENT = "pcds.dbc"


def default_dbc_path() -> Path:
    """The project's DBC file, found without importing the codec (the writer never needs cantools)."""
    import importlib.util

    spec = importlib.util.find_spec("hil_shared.protocol")
    return Path(list(spec.submodule_search_locations)[0]) / "pcds.dbc"

#: the per-step topics whose rows the caller ships as float64 ``[step, t_s, values...]``
STEP_TOPICS = (TOPIC_TRUTH, TOPIC_SENSORS, TOPIC_SETPOINT, TOPIC_COMMAND)

#: value names of the fixed per-step topics (truth's come from the caller)
STEP_NAMES = {
    TOPIC_SENSORS: ("p1_mV", "p2_mV", "ptank_mV", "xL_mV", "motor_speed_rpm"),
    TOPIC_SETPOINT: ("force_ref_N", "x_L_ref_m"),
    TOPIC_COMMAND: ("drive_V", "valve1_V", "valve2_V", "answered_step", "latency_us"),
}

#: per-value descriptions of the fixed topics (the truth topic's come from the name)
_DESCRIPTIONS = {
    "p1_mV": "chamber 1 pressure sensor voltage, mV",
    "p2_mV": "chamber 2 pressure sensor voltage, mV",
    "ptank_mV": "tank pressure sensor voltage, mV",
    "xL_mV": "loading-cylinder position sensor voltage, mV",
    "motor_speed_rpm": "servo-motor encoder speed, rpm",
    "force_ref_N": "force reference F_ref of the condition, N",
    "x_L_ref_m": "loading-cylinder position reference (the disturbance x_L), m",
    "drive_V": "servo-motor drive command as applied in this step, V",
    "valve1_V": "bypass servo valve 1 command as applied, V",
    "valve2_V": "bypass servo valve 2 command as applied, V",
    "answered_step": "sensor step the applied command answers; -1 = none yet",
    "latency_us": "sensor frame to command latency, us; NaN = unknown",
}

_TOPIC_TEXT = {
    TOPIC_TRUTH: ("hil/PlantTruth", "True plant states, flows and forces of one step (not visible to the DUT)."),
    TOPIC_SENSORS: ("hil/PlantSensors", "Emulated sensor values as sent to the DUT in one step."),
    TOPIC_SETPOINT: ("hil/PlantSetpoint", "Condition set-points of one step."),
    TOPIC_COMMAND: ("hil/PlantCommand", "DUT commands as the plant applied them in one step."),
    TOPIC_TICK: ("hil/Tick", "Timing of one emulator tick."),
    TOPIC_ERROR: ("hil/ForceError", "Force error of one step: reference minus true force."),
}

# ros1msg type -> numpy little-endian type
_ROS1 = {"uint8": "u1", "bool": "u1", "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8",
         "float32": "<f4", "float64": "<f8"}


def unit_of(name: str) -> str:
    """Unit from the project's suffix convention (``force_N``, ``p1_Pa``, ``x_p_m_s``)."""
    suffixes = [
        ("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_m3_s", "m^3/s"),
        ("_mV", "mV"), ("_rpm", "rpm"), ("_bar", "bar"), ("_Pa", "Pa"), ("_Nm", "N m"), ("_N", "N"),
        ("_A", "A"), ("_V", "V"), ("_m3", "m^3"), ("_mm", "mm"),
        ("_m", "m"), ("_rad", "rad"), ("_s", "s"), ("_us", "us"), ("_ns", "ns"),
    ]
    for suffix, unit in suffixes:
        if name.endswith(suffix):
            return unit
    return "SI (see the emulator's documentation)"


class Layout:
    """One fixed-layout per-step topic: its fields (ros1 type, name, description) and numpy dtype."""

    def __init__(self, topic: str, fields: Sequence[tuple[str, str, str]], schema_name: str | None = None,
                 description: str | None = None, per: str = "control step") -> None:
        self.topic = topic
        self.schema_name, self.description = (schema_name, description) if schema_name else _TOPIC_TEXT[topic]
        self.per = per
        self.fields = tuple(fields)
        self.dtype = np.dtype([(name, _ROS1[typ]) for typ, name, _ in self.fields])  # packed: no padding
        self.names = tuple(name for _, name, _ in self.fields)

    def schema_text(self) -> str:
        """The ``ros1msg`` schema stored in the file: one comment line with the meaning and unit per field."""
        lines = [f"# {self.schema_name}: {self.description}",
                 f"# One message per {self.per}; the MCAP log_time is its time on the recording's",
                 "# time base (simulated time in lockstep, the run clock in realtime)."]
        for typ, name, desc in self.fields:
            lines.append(f"# {name}: {desc}")
            lines.append(f"{typ} {name}")
        return "\n".join(lines) + "\n"


_STEP_FIELDS = (("uint32", "step", "emulator step number (0 = first control period)"),
                ("float64", "t_s", "simulated time of the step, s"))


#: how ``/plant/truth`` stores its values: float64 (the ``full`` recording profile) or float32 (``lean``)
TRUTH_TYPES = ("float64", "float32")


def step_layouts(truth_names: Sequence[str], truth_type: str = "float64") -> dict[str, Layout]:
    """The layouts of the per-step topics for a recorder with these truth names (values as ``truth_type``)."""
    if truth_type not in TRUTH_TYPES:
        raise ValueError(f"truth_type {truth_type!r} is not one of {TRUTH_TYPES}")
    out = {TOPIC_TRUTH: Layout(TOPIC_TRUTH, _STEP_FIELDS + tuple(
        (truth_type, n, f"true plant value, unit {unit_of(n)}") for n in truth_names))}
    for topic in (TOPIC_SENSORS, TOPIC_SETPOINT, TOPIC_COMMAND):
        fields = []
        for n in STEP_NAMES[topic]:
            fields.append(("int32" if n == "answered_step" else "float64", n, _DESCRIPTIONS[n]))
        out[topic] = Layout(topic, _STEP_FIELDS + tuple(fields))
    out[TOPIC_ERROR] = Layout(TOPIC_ERROR, _STEP_FIELDS + (
        ("float64", "force_error_N", "force reference F_ref minus true force F of the step, N"),))
    out[TOPIC_TICK] = Layout(TOPIC_TICK, (
        ("uint32", "step", "emulator step number"),
        ("int64", "planned_ns", "planned start of the tick, ns on the time base"),
        ("int64", "actual_ns", "actual start of the tick, ns on the run clock (wall time)"),
        ("int64", "lateness_ns", "actual - planned start in realtime (0 in lockstep), ns"),
        ("bool", "overrun", "1 = the tick's work did not fit in the period"),
    ))
    return out


def parse_ros1_schema(text: str) -> np.dtype:
    """The packed numpy dtype of a flat ``ros1msg`` schema of primitive fields (what this module writes).

    Raises ValueError for anything else (arrays, strings, nested types), so a reader
    can say which topic it does not understand.
    """
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or parts[0] not in _ROS1 or "=" in line:
            raise ValueError(f"unsupported ros1msg line {raw!r}")
        fields.append((parts[1], _ROS1[parts[0]]))
    if not fields:
        raise ValueError("empty ros1msg schema")
    return np.dtype(fields)


# ---------------------------------------------------------------------------
# JSON topics


def _arr(item_type: str | list, description: str) -> dict:
    return {"type": "array", "items": {"type": item_type}, "description": description}


def json_schemas() -> dict[str, tuple[str, dict]]:
    """JSON Schemas of the JSON topics: ``topic -> (schema name, schema)``."""
    draft = "https://json-schema.org/draft/2020-12/schema"
    frame_cols = {
        "t_ns": _arr("integer", "time of each frame on the recording's time base, ns (simulated in lockstep)"),
        "wall_ns": _arr("integer", "receive/send time of each frame on the run clock (wall), ns"),
        "step": _arr("integer", "step during which the frame was seen; -1 = before the first step"),
        "direction": _arr("string", "'rx' = received by the plant (from the DUT), 'tx' = sent by the plant"),
        "arbitration_id": _arr("integer", "CAN arbitration id"),
        "is_extended": _arr("boolean", "29-bit id"),
        "dlc": _arr("integer", "data length code"),
        "data_hex": _arr("string", "payload bytes as lowercase hex"),
        "name": _arr(["string", "null"], "DBC message name, null if unknown"),
        "signals": _arr(["object", "null"], "decoded DBC signals (physical values), null if not decoded"),
        "status": _arr("string", "ok, bad_crc, bad_length, unknown_id, lost, repeated, stale, send_error, ..."),
    }
    return {
        TOPIC_METADATA: ("hil.RunMetadata", {
            "$schema": draft, "title": "hil.RunMetadata", "type": "object",
            "description": "Run metadata as given by the emulator (condition, mode, period, parameters, "
                           "versions, ...) plus the recorder's schema_version, truth_names, time_base, "
                           "period_s, chunk_seconds, batch_seconds.",
        }),
        TOPIC_SUMMARY: ("hil.RunSummary", {
            "$schema": draft, "title": "hil.RunSummary", "type": "object",
            "description": "Written once at the end: the caller's summary (metrics, verdict) under "
                           "'summary', the recorder's own counts under 'recorder'.",
            "properties": {"summary": {"type": ["object", "null"]}, "recorder": {"type": "object"}},
        }),
        TOPIC_FRAMES: ("hil.CanFrames", {
            "$schema": draft, "title": "hil.CanFrames", "type": "object",
            "description": "CAN frames as seen by the plant, in batches of columns: every property is an "
                           "array with one entry per frame, all of the same length.",
            "properties": frame_cols, "required": list(frame_cols),
        }),
        TOPIC_EVENTS: ("hil.Event", {
            "$schema": draft, "title": "hil.Event", "type": "object",
            "description": "One discrete event: DUT state change, safe stop, injected fault, ...",
            "properties": {
                "t_ns": {"type": "integer", "description": "event time on the recording's time base, ns"},
                "wall_ns": {"type": "integer", "description": "event time on the run clock (wall), ns"},
                "kind": {"type": "string", "description": "event kind, e.g. dut_ready, safe_stop, fault"},
                "detail": {"type": "object", "description": "free-form details"},
            },
            "required": ["t_ns", "kind", "detail"],
        }),
    }


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _sanitize(obj: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN/inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_sanitize(v) for v in obj]
    if isinstance(obj, np.generic):
        return _sanitize(obj.item())
    if isinstance(obj, np.ndarray):
        return _sanitize(obj.tolist())
    return obj


def dumps(obj: Any) -> bytes:
    """Compact JSON bytes; non-finite floats become null."""
    try:
        return json.dumps(obj, allow_nan=False, default=_json_default, separators=(",", ":")).encode()
    except ValueError:  # NaN or inf somewhere: slow path
        return json.dumps(_sanitize(obj), allow_nan=False, default=_json_default,
                          separators=(",", ":")).encode()
