"""The spool file between the recording caller and its writer process: length-prefixed pickled records.

The caller appends records with :func:`append_record` (one ``write`` to a file
opened ``O_APPEND``: it lands in the page cache and never waits for the writer);
the writer tails the file with :func:`read_records`.  A record is a 4-byte
little-endian length and a pickle (protocol 5) of a dict with a ``kind``:
``init`` (recorder settings), ``block`` (buffered rows) or ``stop`` (``close``
was called: summary and the caller's counts).  A record cut short by a crash is
ignored; everything before it is read.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Iterator

_LEN = 4


def encode_record(obj) -> bytes:
    """One record's bytes (raises what ``pickle`` raises for an object it cannot pickle)."""
    payload = pickle.dumps(obj, protocol=5)
    return len(payload).to_bytes(_LEN, "little") + payload


def append_record(fd: int, obj) -> None:
    """Append one record to the spool file descriptor ``fd`` (raises OSError on a full disk, ...)."""
    data = memoryview(encode_record(obj))
    while data:
        n = os.write(fd, data)
        data = data[n:]


def read_records(spool, caller_alive: Callable[[], bool], chunk: int = 1 << 20) -> Iterator[dict | None]:
    """Records from the binary file object ``spool`` as the caller appends them.

    Yields ``None`` whenever it has caught up (the writer may then flush); ends once
    ``caller_alive()`` is False and everything written before is read.
    """
    buf = bytearray()
    while True:
        data = spool.read(chunk)
        if not data and not caller_alive():
            data = spool.read()  # the caller is gone: whatever it wrote last
            if not data:
                return
        if data:
            buf += data
            pos = 0
            while len(buf) - pos >= _LEN:
                n = int.from_bytes(buf[pos:pos + _LEN], "little")
                if len(buf) - pos - _LEN < n:
                    break
                yield pickle.loads(buf[pos + _LEN:pos + _LEN + n])
                pos += _LEN + n
            del buf[:pos]
            continue
        yield None
