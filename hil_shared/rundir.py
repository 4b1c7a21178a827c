"""The run directory: every file name in it, the environment that points processes at it, atomic JSON.

A run is a directory (``docs/results.md``).  This module is the only place that
spells its file names; everything else asks :class:`RunDir` for a path.  The
documents in it are typed and versioned in :mod:`hil_shared.documents`.

=====================  ==========================================================
file                   written by
=====================  ==========================================================
``spec.json``          the harness: what the emulator runs (:class:`~hil_shared.documents.EmulatorSpec`)
``run_spec.json``      the harness: the whole run as asked (settings and DUT), for ``hil rerun``
``condition.toml``     the harness, when the condition came as an object
``emulator.json``      the emulator at its end (:class:`~hil_shared.documents.EmulatorSummary`)
``dut_report.json``    the DUT at its exit (:class:`~hil_shared.documents.DutReport`), optional
``dut.pid``            the harness: the DUT process's pid, for the emulator's starvation watch (realtime)
``result.json``        the harness, last (:class:`~hil_shared.documents.RunResult`)
``recording.mcap``     the emulator's recorder
``recording.rrd``      ``hil view`` / reports (rerun)
``report/``            ``hil report RUN_DIR``
``*.stdout/.stderr``   each process's output
=====================  ==========================================================
"""

from __future__ import annotations

import json
import math
import os
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping

from hil_shared.errors import ConfigError

SPEC = "spec.json"
RUN_SPEC = "run_spec.json"
CONDITION = "condition.toml"
EMULATOR_SUMMARY = "emulator.json"
DUT_REPORT = "dut_report.json"
DUT_PID = "dut.pid"
RESULT = "result.json"
RECORDING = "recording.mcap"
RERUN = "recording.rrd"
REPORT_DIR = "report"
EMULATOR_STDOUT = "emulator.stdout"
EMULATOR_STDERR = "emulator.stderr"
DUT_STDOUT = "dut.stdout"
DUT_STDERR = "dut.stderr"

#: every file name above, for tests and tools that list a run's contents
FILE_NAMES = (SPEC, RUN_SPEC, CONDITION, EMULATOR_SUMMARY, DUT_REPORT, DUT_PID, RESULT, RECORDING, RERUN,
              EMULATOR_STDOUT, EMULATOR_STDERR, DUT_STDOUT, DUT_STDERR)

#: environment variables a DUT process is started with (besides the bus and the period, docs/dut.md)
ENV_RUN_DIR = "HIL_RUN_DIR"
ENV_DUT_REPORT = "HIL_DUT_REPORT"


class RunDir:
    """One run directory; ``RunDir(path).result`` etc. are the paths of its files."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def __fspath__(self) -> str:
        return str(self.path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def file(self, name: str) -> Path:
        if name not in FILE_NAMES and name != REPORT_DIR:
            raise ValueError(f"{name!r} is not a run-directory file")
        return self.path / name

    spec = property(lambda self: self.path / SPEC)
    run_spec = property(lambda self: self.path / RUN_SPEC)
    condition = property(lambda self: self.path / CONDITION)
    emulator_summary = property(lambda self: self.path / EMULATOR_SUMMARY)
    dut_report = property(lambda self: self.path / DUT_REPORT)
    dut_pid = property(lambda self: self.path / DUT_PID)
    result = property(lambda self: self.path / RESULT)
    recording = property(lambda self: self.path / RECORDING)
    rerun = property(lambda self: self.path / RERUN)
    report_dir = property(lambda self: self.path / REPORT_DIR)
    emulator_stdout = property(lambda self: self.path / EMULATOR_STDOUT)
    emulator_stderr = property(lambda self: self.path / EMULATOR_STDERR)
    dut_stdout = property(lambda self: self.path / DUT_STDOUT)
    dut_stderr = property(lambda self: self.path / DUT_STDERR)

    def existing(self) -> dict[str, str]:
        """``{file name: file name}`` of the files present (paths relative to the run directory)."""
        return {name: name for name in FILE_NAMES if (self.path / name).exists()}

    @classmethod
    def create(cls, parent: str | os.PathLike, label: str) -> "RunDir":
        """A fresh directory ``<label>-<YYYYmmdd-HHMMSS>-<n>`` under ``parent`` (made if missing)."""
        parent = Path(parent)
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"output directory {parent}: exists and is not a directory")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError(f"output directory {parent}: cannot be created: {err.strerror or err}") from None
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(f"output directory {parent}: not writable")
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
        for n in range(1, 10_000):
            path = parent / f"{safe}-{stamp}-{n}"
            try:
                path.mkdir()
                return cls(path.resolve())
            except FileExistsError:
                continue
            except OSError as err:
                raise ConfigError(f"output directory {parent}: cannot create a run directory: {err}") from None
        raise ConfigError(f"cannot create a fresh run directory under {parent}")  # pragma: no cover


def jsonable(obj: Any) -> Any:
    """``obj`` with non-finite floats as None, tuples as lists, numpy scalars/arrays and paths as plain values."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    item = getattr(obj, "item", None)  # numpy scalar
    if callable(item) and getattr(obj, "shape", None) == ():
        return jsonable(item())
    tolist = getattr(obj, "tolist", None)  # numpy array
    if callable(tolist):
        return jsonable(tolist())
    return str(obj)


def write_json(path: str | os.PathLike, obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON atomically (temp file + rename); non-finite floats become null."""
    target = Path(path)
    tmp = target.with_name(target.name + f".tmp{os.getpid()}")
    text = json.dumps(jsonable(obj), indent=indent, allow_nan=False)
    tmp.write_text(text + "\n")
    os.replace(tmp, target)
    return target


#: the most a process-written document may be (a DUT's report is read with this bound)
MAX_DOCUMENT_BYTES = 16 * 1024 * 1024


def read_json_bounded(path: str | os.PathLike, max_bytes: int = MAX_DOCUMENT_BYTES) -> tuple[Any, str | None]:
    """``(value, None)``, or ``(None, why)`` for a missing, oversized, non-regular, non-UTF-8 or non-JSON file.

    Never blocks on a FIFO or device (only regular files are opened) and never
    raises: documents written by other processes (a DUT's report above all) are
    untrusted input.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        return None, f"{p.name}: missing"
    except OSError as err:
        return None, f"{p.name}: cannot be read: {err.strerror or err}"
    import stat as _stat

    if not _stat.S_ISREG(st.st_mode):
        return None, f"{p.name}: not a regular file"
    if st.st_size > max_bytes:
        return None, f"{p.name}: {st.st_size} bytes, more than the {max_bytes} allowed"
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as err:
        return None, f"{p.name}: cannot be read: {err.strerror or err}"
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        return None, f"{p.name}: not UTF-8 (byte {err.start})"
    text = text.strip()
    if not text:
        return None, f"{p.name}: empty"
    try:
        return json.loads(text), None
    except ValueError as err:
        return None, f"{p.name}: not valid JSON: {err}"
