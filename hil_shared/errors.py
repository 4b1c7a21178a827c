"""One exception tree for the whole harness.

Every error the harness raises on purpose is a :class:`HilError`.  Children also
subclass the builtin they resemble, so ``except ValueError`` still works for
callers that do not know about this package.  Messages name the object and the
offending value; wrap lower-level errors with ``raise ... from err``.
"""

from __future__ import annotations


class HilError(Exception):
    """Base class of every error raised by the harness."""


class ConfigError(HilError, ValueError):
    """A configuration file, key, unit or value is wrong (names the file and key)."""


class ProtocolError(HilError, ValueError):
    """A frame cannot be encoded or decoded as the DBC defines it."""


class HilTimeoutError(HilError, TimeoutError):
    """Something the harness waited for did not happen in time."""


class DutError(HilError, RuntimeError):
    """The device under test failed to start, crashed, hung or misbehaved."""


class RecordingError(HilError, OSError):
    """A recording cannot be written or read."""
