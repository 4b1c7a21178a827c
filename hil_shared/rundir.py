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
``emulator.*``         the emulator's output
``dut/``               the DUT's own directory (``HIL_RUN_DIR``, ``HIL_DUT_DIR``): its report
                       (``dut_report.json``), its output (``dut.stdout``, ``dut.stderr``), its scratch
=====================  ==========================================================

The DUT is untrusted (``docs/security.md``): it is told only of ``dut/``, and the
harness writes its own documents so that nothing a DUT plants can redirect them:
through a descriptor of the run directory it opened itself (a renamed or replaced
directory does not move the writes), to a fresh temporary name created with
``O_EXCL | O_NOFOLLOW``, then renamed over the target (a planted symlink is
replaced, never followed).  Readers (:func:`read_json_bounded`) bound size and
nesting and open only regular files, without following symlinks.
"""

from __future__ import annotations

import errno
import json
import math
import os
import secrets
import shutil
import stat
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
#: disk set aside for the end of a run (:meth:`RunDir.reserve`), removed before result.json is written
RESERVE = ".reserve"
#: the DUT's own directory in the run (everything the DUT may write goes there)
DUT_DIR = "dut"
DUT_STDOUT = f"{DUT_DIR}/dut.stdout"
DUT_STDERR = f"{DUT_DIR}/dut.stderr"
DUT_REPORT = f"{DUT_DIR}/dut_report.json"

#: every file name above, for tests and tools that list a run's contents
FILE_NAMES = (SPEC, RUN_SPEC, CONDITION, EMULATOR_SUMMARY, DUT_REPORT, DUT_PID, RESULT, RECORDING, RERUN,
              EMULATOR_STDOUT, EMULATOR_STDERR, DUT_STDOUT, DUT_STDERR)
#: the documents only the harness writes (published again from its own copy at the end of a run)
HARNESS_DOCUMENTS = (SPEC, RUN_SPEC, EMULATOR_SUMMARY, RESULT)

#: environment variables a DUT process is started with (besides the bus and the period, docs/dut.md):
#: both directory variables name the DUT's own directory ``dut/``, never the run directory itself
ENV_RUN_DIR = "HIL_RUN_DIR"
ENV_DUT_DIR = "HIL_DUT_DIR"
ENV_DUT_REPORT = "HIL_DUT_REPORT"


class RunDir:
    """One run directory; ``RunDir(path).result`` etc. are the paths of its files."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._identity: tuple[int, int] | None = None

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
    dut_dir = property(lambda self: self.path / DUT_DIR)

    # -- the harness's hold on its run directory ------------------------------------------------------------

    def hold(self) -> "RunDir":
        """Open the directory itself (``O_DIRECTORY | O_NOFOLLOW``): the harness writes through this descriptor,
        so a DUT that renames the directory or puts a symlink in its place cannot move those writes."""
        if self._fd is None:
            fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
            st = os.fstat(fd)
            self._fd, self._identity = fd, (st.st_dev, st.st_ino)
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def moved(self) -> bool:
        """True when the path no longer names the directory the harness holds (renamed, replaced, a symlink)."""
        if self._identity is None:
            return False
        try:
            st = os.stat(self.path, follow_symlinks=False)
        except OSError:
            return True
        return (st.st_dev, st.st_ino) != self._identity or not stat.S_ISDIR(st.st_mode)

    def publish(self, name: str, data: bytes) -> None:
        """Write one of the harness's files (a top-level name) so that nothing planted can redirect it."""
        if "/" in name or name in ("", ".", ".."):
            raise ValueError(f"{name!r} is not a top-level run-directory file")
        if self._fd is None:
            write_bytes(self.path / name, data)
        else:
            _write_at(self._fd, name, data)

    def publish_json(self, name: str, obj: Any, *, indent: int | None = 2) -> bytes:
        """:meth:`publish` of ``obj`` as JSON; returns the bytes written (what the harness keeps)."""
        data = json_bytes(obj, indent=indent)
        self.publish(name, data)
        return data

    def _open_regular(self, name: str):
        """A top-level regular file opened for reading through the held descriptor (no symlink followed), or None."""
        flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
        try:
            fd = os.open(name, flags, dir_fd=self._fd) if self._fd is not None else os.open(self.path / name, flags)
        except OSError:
            return None
        fh = os.fdopen(fd, "rb")
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            fh.close()
            return None
        return fh

    def read_held(self, name: str, max_bytes: int = 64 * 1024 * 1024) -> bytes | None:
        """The bytes of a top-level regular file (through the held descriptor, no symlink followed); None if none."""
        fh = self._open_regular(name)
        if fh is None:
            return None
        with fh:
            return fh.read(max_bytes + 1)

    def digest_of(self, name: str) -> tuple[int, str] | None:
        """``(size, SHA-256)`` of a top-level regular file (held descriptor, no symlink followed), None if none."""
        import hashlib

        fh = self._open_regular(name)
        if fh is None:
            return None
        with fh:
            sha, size = hashlib.sha256(), 0
            for block in iter(lambda: fh.read(1 << 20), b""):
                sha.update(block)
                size += len(block)
        return size, sha.hexdigest()

    def reserve(self, nbytes: int) -> bool:
        """Set ``nbytes`` of disk aside (a hidden file) so that ``result.json`` still fits when the disk fills up."""
        try:
            fd = os.open(RESERVE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600,
                         dir_fd=self._fd) if self._fd is not None else create_new(self.path / RESERVE)
        except OSError:
            return False
        try:
            os.posix_fallocate(fd, 0, nbytes)
            return True
        except OSError:
            return False
        finally:
            os.close(fd)

    def free_reserve(self) -> None:
        try:
            if self._fd is not None:
                os.unlink(RESERVE, dir_fd=self._fd)
            else:
                os.unlink(self.path / RESERVE)
        except OSError:
            pass

    def make_dut_dir(self) -> Path:
        """Create ``dut/`` (the DUT's own directory) through the held descriptor; its path."""
        try:
            if self._fd is not None:
                os.mkdir(DUT_DIR, 0o755, dir_fd=self._fd)
            else:
                self.dut_dir.mkdir()
        except FileExistsError:
            pass
        return self.dut_dir

    def existing(self) -> dict[str, str]:
        """``{file name: file name}`` of the files present (paths relative to the run directory)."""
        return {name: name for name in FILE_NAMES if (self.path / name).exists()}

    @classmethod
    def create(cls, parent: str | os.PathLike, label: str) -> "RunDir":
        """A fresh directory ``<label>-<YYYYmmdd-HHMMSS>-<n>`` under ``parent`` (made if missing)."""
        parent = Path(parent)
        shown = str(parent) if len(str(parent)) <= 200 else f"{str(parent)[:200]}... ({len(str(parent))} characters)"
        try:
            if parent.exists() and not parent.is_dir():
                raise ConfigError(f"output directory {shown}: exists and is not a directory")
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError(f"output directory {shown}: cannot be created: {err.strerror or err}") from None
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(f"output directory {parent}: not writable")
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
        # a label built from a long DUT command line is cut (with a digest of the whole) to fit a file name
        if len(safe) > MAX_LABEL_CHARS:
            import hashlib

            safe = f"{safe[:MAX_LABEL_CHARS - 13]}-{hashlib.sha256(safe.encode()).hexdigest()[:12]}"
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


#: the longest label a run directory's name takes (the rest of a file name is its time stamp)
MAX_LABEL_CHARS = 160


def json_bytes(obj: Any, *, indent: int | None = 2) -> bytes:
    """``obj`` as the UTF-8 JSON text the harness writes (non-finite floats as null, a final newline)."""
    return (json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n").encode()


def write_json(path: str | os.PathLike, obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON atomically (:func:`write_bytes`); non-finite floats become null."""
    return write_bytes(path, json_bytes(obj, indent=indent))


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and without following anything planted there.

    A fresh temporary name is created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` (a symlink
    or file planted under any name cannot receive the bytes), then renamed over the
    target (a symlink there is replaced, not followed; a directory there is removed).
    On a failed write (a full disk) the temporary file is removed and OSError raised.
    """
    target = Path(path)
    fd = os.open(target.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        _write_at(fd, target.name, data)
    finally:
        os.close(fd)
    return target


def _write_at(dir_fd: int, name: str, data: bytes) -> None:
    tmp = f".{name}.{secrets.token_hex(8)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644, dir_fd=dir_fd)
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
        try:
            os.rename(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        except OSError as err:
            if err.errno not in (errno.EISDIR, errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                raise
            _remove_at(dir_fd, name)  # something planted under the name (a directory): it goes
            os.rename(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        try:
            os.unlink(tmp, dir_fd=dir_fd)
        except OSError:
            pass
        raise


def create_new(path: str | os.PathLike) -> int:
    """A write descriptor of a new, empty regular file at ``path``; whatever was there goes first (not followed).

    For files a process writes as it goes (the recording, a process's output): a symlink or
    hard link planted under the name is removed, never written through, and the file is
    created with ``O_EXCL | O_NOFOLLOW``, so a second plant in between makes this fail.
    """
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    except IsADirectoryError:
        shutil.rmtree(path)
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)


def _remove_at(dir_fd: int, name: str) -> None:
    st = os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    if stat.S_ISDIR(st.st_mode):
        shutil.rmtree(name, dir_fd=dir_fd)
    else:
        os.unlink(name, dir_fd=dir_fd)


#: the most a process-written document may be (a DUT's report is read with this bound)
MAX_DOCUMENT_BYTES = 16 * 1024 * 1024
#: the deepest nesting of objects and lists a document may have (the harness's own go 6 deep)
MAX_DOCUMENT_DEPTH = 32


def nesting_problem(value: Any, max_depth: int = MAX_DOCUMENT_DEPTH) -> str | None:
    """None, or why ``value`` (parsed JSON or TOML) nests deeper than ``max_depth`` (walked without recursion)."""
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, dict):
            children = v.values()
        elif isinstance(v, list):
            children = v
        else:
            continue
        if depth > max_depth:
            return f"nested more than {max_depth} levels deep"
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return None


def parse_json_bounded(raw: bytes, name: str, max_bytes: int = MAX_DOCUMENT_BYTES) -> tuple[Any, str | None]:
    """``(value, None)`` or ``(None, why)`` for bytes that are too many, not UTF-8, not JSON or nested too deep."""
    if len(raw) > max_bytes:
        return None, f"{name}: more than the {max_bytes} bytes allowed"
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        return None, f"{name}: not UTF-8 (byte {err.start})"
    text = text.strip()
    if not text:
        return None, f"{name}: empty"
    try:
        value = json.loads(text)
    except RecursionError:
        return None, f"{name}: nested more than {MAX_DOCUMENT_DEPTH} levels deep"
    except ValueError as err:
        return None, f"{name}: not valid JSON: {err}"
    problem = nesting_problem(value)
    if problem is not None:
        return None, f"{name}: {problem}"
    return value, None


def read_json_bounded(path: str | os.PathLike, max_bytes: int = MAX_DOCUMENT_BYTES) -> tuple[Any, str | None]:
    """``(value, None)``, or ``(None, why)`` for a missing, oversized, non-regular, non-UTF-8, non-JSON or too
    deeply nested file.

    Never blocks on a FIFO or device (only regular files are opened), never follows a
    symlink at the last component and never raises: documents written by other
    processes (a DUT's report above all) are untrusted input.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return None, f"{p.name}: missing"
    except OSError as err:
        if err.errno == errno.ELOOP:
            return None, f"{p.name}: a symbolic link, not a regular file"
        return None, f"{p.name}: cannot be read: {err.strerror or err}"
    try:
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                return None, f"{p.name}: not a regular file"
            if st.st_size > max_bytes:
                return None, f"{p.name}: {st.st_size} bytes, more than the {max_bytes} allowed"
            raw = fh.read(max_bytes + 1)
    except OSError as err:
        return None, f"{p.name}: cannot be read: {err.strerror or err}"
    return parse_json_bounded(raw, p.name, max_bytes)


def read_tail(path: str | os.PathLike, max_bytes: int) -> bytes | None:
    """The last ``max_bytes`` of a regular file (opened without following a symlink), None if it is not one."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                return None
            fh.seek(max(0, st.st_size - max_bytes))
            return fh.read(max_bytes)
    except OSError:
        return None
