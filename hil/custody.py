"""The harness's own copy of its documents: what it wrote and what the emulator told it, held in memory.

A DUT runs as the same user as the harness and can write any file of its run
(``docs/security.md``).  So the harness never trusts a file it wrote once: it keeps
the bytes of ``spec.json``, ``run_spec.json`` and the emulator's summary (which came
on the emulator's private channel, :mod:`hil_shared.channel`), and once every DUT
process is gone it compares the files with what it holds, names every one that was
changed, and publishes its own copy again (:meth:`~hil_shared.rundir.RunDir.publish`:
nothing planted can redirect the write).  ``result.json`` records the SHA-256 of each,
so ``hil rerun`` runs only a request the harness itself wrote.
"""

from __future__ import annotations

import hashlib
from typing import Any

from hil_shared.rundir import RunDir, json_bytes


def digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class Custody:
    """The documents of one run as the harness wrote them (name -> bytes)."""

    def __init__(self, rd: RunDir) -> None:
        self.rd = rd
        self.held: dict[str, bytes] = {}

    def publish(self, name: str, obj: Any) -> bytes:
        """Write ``obj`` as the document ``name`` now and hold its bytes."""
        data = self.rd.publish_json(name, obj)
        self.held[name] = data
        return data

    def hold(self, name: str, obj: Any) -> None:
        """Hold ``obj`` as the document ``name`` (published by :meth:`restore`)."""
        self.held[name] = json_bytes(obj)

    def restore(self) -> list[str]:
        """Publish every held document again; the names of those found changed on disk (not merely missing)."""
        changed = []
        for name, data in self.held.items():
            on_disk = self.rd.read_held(name, max_bytes=len(data) + 1)
            if on_disk is not None and on_disk != data or on_disk is None and self._planted(name):
                changed.append(name)
            if on_disk != data:
                self.rd.publish(name, data)
        return changed

    def _planted(self, name: str) -> bool:
        """Something that is not a regular file sits under ``name`` (a symlink, a directory, a FIFO)."""
        import os

        try:
            os.stat(self.rd.path / name, follow_symlinks=False)
        except OSError:
            return False
        return True

    def digests(self) -> dict[str, str]:
        return {name: digest(data) for name, data in self.held.items()}
