"""A run directory sent back by a dask worker is untrusted: the unpacker bounds it and refuses what is not one.

Each archive goes through :func:`hil.campaign.executors.unpack_run`, the function the dask
executor calls on every archive a worker returns.  A refused archive raises a HilError
naming why and leaves the runs root as it was: nothing written, inside or outside it.
The bombs are real gzip streams; the one past the default bound declares its size in
its tar header and carries only the start of its data, which is all a bounded reader
may ever look at.
"""

from __future__ import annotations

import gzip
import io
import tarfile
from pathlib import Path

import pytest

from hil.campaign.cells import CellRun
from hil.campaign.executors import MAX_RUN_ARCHIVE_BYTES, _pack, unpack_run
from hil_shared.documents import RunResult
from hil_shared.errors import HilError
from hil_shared.rundir import MAX_DOCUMENT_BYTES

MiB = 1 << 20


def _cell() -> CellRun:
    return CellRun(condition="table1-1", controller="pid", outcome="pass", reason=None)


def _archive(members: list[tuple[str, bytes | None]], *, cut_at: int | None = None) -> bytes:
    """A gzip tar of ``(name, data)`` members (data None: a directory); ``cut_at``: keep only that many tar bytes."""
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w") as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            if data is None:
                info.type, info.mode = tarfile.DIRTYPE, 0o755
                tar.addfile(info)
            else:
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
    body = raw.getvalue() if cut_at is None else raw.getvalue()[:cut_at]
    out = io.BytesIO()
    with gzip.GzipFile(fileobj=out, mode="wb", compresslevel=1) as gz:
        gz.write(body)
    return out.getvalue()


def _declared_bomb(name: str, declared: int) -> bytes:
    """An archive whose member's header declares ``declared`` bytes, followed by only 1 MiB of its zeros."""
    info = tarfile.TarInfo(name)
    info.size = declared
    head = tarfile.TarInfo("run-1")
    head.type, head.mode = tarfile.DIRTYPE, 0o755
    tar_bytes = head.tobuf() + info.tobuf() + bytes(MiB)
    out = io.BytesIO()
    with gzip.GzipFile(fileobj=out, mode="wb", compresslevel=1) as gz:
        gz.write(tar_bytes)
    return out.getvalue()


def _refused(archive: bytes, root: Path, match: str, **kw) -> None:
    root.mkdir()
    with pytest.raises(HilError, match=match) as caught:
        unpack_run(_cell(), archive, root, **kw)
    assert "nothing was unpacked" in str(caught.value)
    assert list(root.iterdir()) == [], "a refused archive left something behind"


def test_a_packed_run_directory_unpacks_whole_and_its_result_points_at_the_new_place(tmp_path):
    run = tmp_path / "worker" / "table1-1-pid-1"
    (run / "dut").mkdir(parents=True)
    (run / "recording.mcap").write_bytes(bytes(range(256)) * 4096)
    (run / "dut" / "dut_report.json").write_text('{"format": "x"}')
    RunResult(outcome="pass", exit_code=0, run_dir=str(run), condition="table1-1").write(run / "result.json")
    root = tmp_path / "client"
    cell = unpack_run(_cell(), _pack(run), root)
    assert cell.run_dir == root / "table1-1-pid-1"
    assert sorted(p.name for p in root.iterdir()) == ["table1-1-pid-1"]
    assert (cell.run_dir / "recording.mcap").read_bytes() == (run / "recording.mcap").read_bytes()
    assert (cell.run_dir / "dut" / "dut_report.json").read_text() == '{"format": "x"}'
    assert RunResult.load(cell.run_dir / "result.json").run_dir == str(cell.run_dir)


def test_a_member_declaring_more_than_the_default_bound_is_refused_before_its_data_is_read(tmp_path):
    bomb = _declared_bomb("run-1/recording.mcap", MAX_RUN_ARCHIVE_BYTES + 1)
    assert len(bomb) < 64 * 1024  # a small archive that would have written more than a GiB
    _refused(bomb, tmp_path / "root", f"declares {MAX_RUN_ARCHIVE_BYTES + 1} bytes, more than the "
                                      f"{MAX_RUN_ARCHIVE_BYTES} allowed")


def test_a_compressed_document_bomb_is_refused_at_the_bounded_readers_size(tmp_path):
    bomb = _archive([("run-1", None), ("run-1/result.json", bytes(MAX_DOCUMENT_BYTES + 1))])
    assert len(bomb) < MAX_DOCUMENT_BYTES // 100
    _refused(bomb, tmp_path / "root", f"'run-1/result.json' declares {MAX_DOCUMENT_BYTES + 1} bytes")


def test_files_that_together_exceed_the_bound_are_refused(tmp_path):
    members = [("run-1", None)] + [(f"run-1/part{i}.bin", bytes(3 * MiB)) for i in range(4)]
    _refused(_archive(members), tmp_path / "root", "more than the 10485760 bytes a run directory may hold",
             max_bytes=10 * MiB)


@pytest.mark.parametrize("members, match", [
    ([("run-1", b"a plain file, not a run directory")], "first member 'run-1' is not a run directory"),
    ([("run-1", None), ("run-2", None)], "'run-2' is outside the run directory 'run-1'"),
    ([("run-1", None), ("run-1/../escape.txt", b"x")], "refusing 'run-1/../escape.txt'"),
    ([("/abs", None)], "refusing '/abs'"),
    ([], "it is empty"),
], ids=["plain-file", "two-directories", "dot-dot", "absolute", "empty"])
def test_an_archive_that_is_not_one_run_directory_is_refused(tmp_path, members, match):
    _refused(_archive(members), tmp_path / "root", match)


def test_a_link_member_is_refused(tmp_path):
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w:gz") as tar:
        head = tarfile.TarInfo("run-1")
        head.type = tarfile.DIRTYPE
        tar.addfile(head)
        link = tarfile.TarInfo("run-1/result.json")
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(link)
    _refused(raw.getvalue(), tmp_path / "root", "refusing 'run-1/result.json'")


def test_bytes_that_are_not_an_archive_are_a_clear_error(tmp_path):
    _refused(b"\x1f\x8b" + b"not gzip at all" * 10, tmp_path / "root", "cannot be read or unpacked")


def test_a_hostile_result_document_inside_is_read_through_the_bounded_reader(tmp_path):
    deep = "[" * 5000 + "]" * 5000
    archive = _archive([("run-1", None), ("run-1/result.json", deep.encode())])
    cell = unpack_run(_cell(), archive, tmp_path / "root")
    # refused by the bounded reader (no RecursionError), and left as the worker sent it
    assert (cell.run_dir / "result.json").read_text() == deep
    with pytest.raises(HilError, match="nested more than"):
        RunResult.load(cell.run_dir / "result.json")
