"""An MCAP file writer that adds many fixed-size messages of one channel in one numpy operation.

``mcap.writer.Writer`` spends ~10-20 us of Python per ``add_message`` (a record
object, struct packs, index bookkeeping); at five per-step messages per control
step that is more than the emulator's own step.  Here a whole run of per-step
messages of one channel becomes one structured array: the record headers
(opcode, length, channel, sequence, log/publish time) and the payload fields
are filled column-wise and written with one ``tobytes``; the Message Index of
the chunk is built the same way.  The other records (header, schemas,
channels, metadata, chunk, chunk index, statistics, summary offsets, footer)
are serialised by the ``mcap`` package's own record classes, so the file is
what ``mcap`` writes, record for record.

Layout: magic, Header, Schema and Channel records (outside chunks, so a reader
of a cut-off file knows every channel), Metadata, then zstd chunks, each
followed by its Message Index records and flushed to the operating system;
``finish`` adds DataEnd (with the data-section CRC), the summary section and the
footer.  Chunk CRCs are always written.

``indexed=False`` leaves out the Message Index records and the Chunk Index of the
summary (the MCAP specification makes both optional): 16 bytes a message that are
never compressed, a quarter of a lean lockstep recording.  Readers then read the
file front to back (this project's reader always does; ``mcap``'s seeking reader
and Foxglove fall back to that when a file has no chunk index).
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict

import numpy as np

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MSG_HEAD_DTYPE = [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
_INDEX_ENTRY = np.dtype([("log", "<u8"), ("off", "<u8")])


class McapFile:
    """Write one MCAP file: ``start``, schemas/channels, messages, ``flush_chunk`` now and then, ``finish``."""

    def __init__(self, stream, *, compression: str = "zstd", level: int = 3, indexed: bool = True) -> None:
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"McapFile: compression {compression!r} must be 'zstd', 'lz4' or ''")
        self.stream = stream
        self.compression = compression
        self.indexed = indexed
        if compression == "zstd":
            import zstandard

            self._compress = zstandard.ZstdCompressor(level=level).compress
        elif compression == "lz4":
            import lz4.frame

            self._compress = lz4.frame.compress
        else:
            self._compress = bytes
        self._crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._meta_index: list[MetadataIndex] = []
        self._attach_index: list[AttachmentIndex] = []
        self._chunk_index: list[ChunkIndex] = []
        self.chunk_count = 0
        self._seq: dict[int, int] = defaultdict(int)
        self.channel_counts: dict[int, int] = defaultdict(int)
        self.message_count = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self._reset_chunk()

    # -- low level ------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._crc = zlib.crc32(data, self._crc)
        self.stream.write(data)

    def _record(self, rec) -> bytes:
        b = RecordBuilder()
        rec.write(b)
        return b.end()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0
        self._index: dict[int, list[np.ndarray]] = defaultdict(list)
        self._chunk_start: int | None = None
        self._chunk_end = 0

    def _note_times(self, lo: int, hi: int, n: int, channel_id: int) -> None:
        self._chunk_start = lo if self._chunk_start is None else min(self._chunk_start, lo)
        self._chunk_end = max(self._chunk_end, hi)
        self._start_ns = lo if self._start_ns is None else min(self._start_ns, lo)
        self._end_ns = max(self._end_ns, hi)
        self.channel_counts[channel_id] += n
        self.message_count += n

    # -- file structure -----------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._write(MAGIC)
        self._write(self._record(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(self._record(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels.append(channel)
        self._write(self._record(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self.stream.tell()
        raw = self._record(Metadata(name=name, metadata=data))
        self._write(raw)
        self._meta_index.append(MetadataIndex(offset=offset, length=len(raw), name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        offset = self.stream.tell()
        att = Attachment(log_time=0, create_time=0, name=name, media_type=media_type, data=data)
        raw = self._record(att)
        self._write(raw)
        self._attach_index.append(AttachmentIndex(offset=offset, length=len(raw), log_time=0, create_time=0,
                                                  data_size=len(data), name=name, media_type=media_type))

    # -- messages -------------------------------------------------------------
    def add_message(self, channel_id: int, log_ns: int, publish_ns: int, data: bytes) -> None:
        """One message of any size (JSON topics)."""
        seq = self._seq[channel_id]
        self._seq[channel_id] = seq + 1
        head = _MSG_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, seq & 0xFFFFFFFF, log_ns, publish_ns)
        self._index[channel_id].append(np.array([(log_ns, self._size)], dtype=_INDEX_ENTRY))
        self._parts.append(head)
        self._parts.append(data)
        self._size += len(head) + len(data)
        self._note_times(log_ns, log_ns, 1, channel_id)

    def add_fixed(self, channel_id: int, log_ns: np.ndarray, payload: np.ndarray) -> None:
        """Many messages of one channel at once: ``payload`` is a packed structured array, one row a message."""
        n = len(payload)
        if n == 0:
            return
        rec_dtype = np.dtype(_MSG_HEAD_DTYPE + [("p", payload.dtype)])
        rec = np.empty(n, dtype=rec_dtype)
        rec["op"] = Opcode.MESSAGE
        rec["len"] = rec_dtype.itemsize - 9
        rec["ch"] = channel_id
        seq0 = self._seq[channel_id]
        rec["seq"] = (np.arange(seq0, seq0 + n, dtype=np.uint64) & 0xFFFFFFFF).astype(np.uint32)
        self._seq[channel_id] = seq0 + n
        log = np.asarray(log_ns, dtype=np.uint64)
        rec["log"] = log
        rec["pub"] = log
        rec["p"] = payload
        idx = np.empty(n, dtype=_INDEX_ENTRY)
        idx["log"] = log
        idx["off"] = self._size + np.arange(n, dtype=np.uint64) * rec_dtype.itemsize
        self._index[channel_id].append(idx)
        data = rec.tobytes()
        self._parts.append(data)
        self._size += len(data)
        self._note_times(int(log.min()), int(log.max()), n, channel_id)

    @property
    def chunk_bytes(self) -> int:
        """Uncompressed size of the chunk being built."""
        return self._size

    @property
    def chunk_span_ns(self) -> int:
        """Log-time span of the chunk being built (0 when empty)."""
        return 0 if self._chunk_start is None else self._chunk_end - self._chunk_start

    def flush_chunk(self) -> None:
        """Close the chunk being built (if any), write it and its message indexes, flush to the OS."""
        if self._size:
            data = b"".join(self._parts)
            packed = self._compress(data)
            chunk = Chunk(compression=self.compression, data=packed, message_start_time=self._chunk_start or 0,
                          message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                          uncompressed_size=len(data))
            start = self.stream.tell()
            raw = self._record(chunk)
            self._write(raw)
            index_start = self.stream.tell()
            offsets = {}
            pieces = []
            pos = index_start
            for channel_id, parts in (self._index.items() if self.indexed else ()):
                entries = parts[0] if len(parts) == 1 else np.concatenate(parts)
                entries = entries[np.argsort(entries["log"], kind="stable")]
                body = entries.tobytes()
                head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body))
                offsets[channel_id] = pos
                pieces.append(head)
                pieces.append(body)
                pos += len(head) + len(body)
            self._write(b"".join(pieces))
            if self.indexed:
                self._chunk_index.append(ChunkIndex(
                    message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                    chunk_start_offset=start, chunk_length=len(raw), message_index_offsets=offsets,
                    message_index_length=pos - index_start, compression=self.compression,
                    compressed_size=len(packed), uncompressed_size=len(data)))
            self.chunk_count += 1
            self._reset_chunk()
        self.stream.flush()

    def finish(self) -> None:
        """Last chunk, DataEnd, summary (schemas, channels, statistics, chunk and metadata indexes), footer."""
        self.flush_chunk()
        self._write(self._record(DataEnd(self._crc)))
        summary_start = self.stream.tell()
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode, records) -> None:
            begin = builder.count
            for r in records:
                r.write(builder)
            if records:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                             group_length=builder.count - begin))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=len(self._attach_index), metadata_count=len(self._meta_index), chunk_count=self.chunk_count,
            message_start_time=self._start_ns or 0, message_end_time=self._end_ns,
            channel_message_counts=dict(self.channel_counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_index)
        group(Opcode.ATTACHMENT_INDEX, self._attach_index)
        group(Opcode.METADATA_INDEX, self._meta_index)
        offset_start = summary_start + builder.count
        for o in offsets:
            o.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), crc)
        self.stream.write(summary)
        self.stream.write(self._record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                              summary_crc=crc)))
        self.stream.write(MAGIC)
        self.stream.flush()
