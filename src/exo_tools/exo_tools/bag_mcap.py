"""Low-level MCAP writing and reading for exo_tools.bag (MCAP format version 0); the records
written: docs/BAGS.md (Layout). Schemas, channels and each closed chunk go to the file at once
(an unbuffered file descriptor), so a process killed with SIGKILL leaves every closed chunk
readable by `scan()`, which walks any file, complete or cut short, and keeps what is complete.
"""
from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
import time
import zlib
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap import records as mcap_records
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Metadata, Schema, Statistics
from mcap.stream_reader import get_chunk_data_stream

__all__ = ["MAGIC", "McapFormatError", "McapTruncatedError", "McapWriter", "McapFile", "ScanResult", "scan"]

MAGIC = b"\x89MCAP0\r\n"

OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x08, 0x0B, 0x0C, 0x0D

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<BQHIQQ")      # opcode, length, channel, sequence, log, publish
_INDEX_HEAD = struct.Struct("<BQHI")      # message index: opcode, length, channel, entries' bytes
_CHUNK_HEAD = struct.Struct("<QQQII")     # start, end, uncompressed size, crc, compression length
MSG_HEAD_SIZE = _MSG_HEAD.size            # 31: message data starts 31 bytes after the opcode


class McapFormatError(Exception):
    """Bytes that are not (valid) MCAP."""


class McapTruncatedError(McapFormatError):
    """An MCAP file without its footer/summary: cut short (e.g. a killed recorder)."""


def _records(*records) -> bytes:
    """Records serialized by mcap's record classes (all but the chunks and message indexes)."""
    builder = RecordBuilder()
    for rec in records:
        rec.write(builder)
    return builder.end()


class McapWriter:
    """Append-only MCAP writer (see the module doc). Not thread-safe."""

    def __init__(self, path: str | os.PathLike, *, chunk_size: int, chunk_interval_s: float,
                 profile: str = "ros2", library: str = ""):
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0
        self._chunk_size = int(chunk_size)
        self._chunk_interval = float(chunk_interval_s)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self.statistics = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                     metadata_count=0, chunk_count=0, message_start_time=0,
                                     message_end_time=0, channel_message_counts={})
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[mcap_records.MetadataIndex] = []
        self._reset_chunk()
        self._write(MAGIC + _records(mcap_records.Header(profile=profile, library=library)))

    # -- low level
    def _write(self, *parts: bytes) -> None:
        total = sum(len(p) for p in parts)
        written = os.writev(self._fd, parts)
        while written < total:  # short write: write the rest
            written += os.write(self._fd, b"".join(parts)[written:])
        self._pos += total

    def _reset_chunk(self) -> None:
        self._chunk = bytearray()
        self._chunk_index: dict[int, array] = {}   # per channel: log time, offset, log time, ...
        self._chunk_opened = 0.0

    # -- records
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._schemas.append(Schema(id=len(self._schemas) + 1, name=name, encoding=encoding,
                                    data=bytes(data)))
        self._write(_records(self._schemas[-1]))
        return self._schemas[-1].id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        cid = len(self._channels) + 1
        self._channels.append(Channel(id=cid, schema_id=schema_id, topic=topic,
                                      message_encoding=message_encoding, metadata=dict(metadata)))
        self.statistics.channel_message_counts[cid] = 0
        self._write(_records(self._channels[-1]))
        return cid

    def add_message(self, channel_id: int, log_time: int, publish_time: int, data: bytes,
                    sequence: int = 0) -> None:
        chunk = self._chunk
        offset = len(chunk)
        chunk += _MSG_HEAD.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
        chunk += data
        idx = self._chunk_index.get(channel_id)
        if idx is None:
            if not self._chunk_index:
                self._chunk_opened = time.monotonic()
            idx = self._chunk_index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(offset)
        st = self.statistics
        st.message_count += 1
        st.channel_message_counts[channel_id] += 1
        if len(chunk) >= self._chunk_size:
            self.flush()

    def flush_if_due(self) -> None:
        """Close the open chunk if it has been open for chunk_interval_s."""
        if self._chunk_index and time.monotonic() - self._chunk_opened >= self._chunk_interval:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (if it has messages); everything so far is then in the file."""
        if not self._chunk_index:
            return
        times = np.concatenate([np.frombuffer(e, np.uint64)[::2] for e in self._chunk_index.values()])
        t0, t1 = int(times.min()), int(times.max())
        records = bytes(self._chunk)
        body_head = (_CHUNK_HEAD.pack(t0, t1, len(records), zlib.crc32(records), 0)   # compression ""
                     + _U64.pack(len(records)))
        head = _REC.pack(OP_CHUNK, len(body_head) + len(records)) + body_head
        ci = ChunkIndex(message_start_time=t0, message_end_time=t1, chunk_start_offset=self._pos,
                        chunk_length=len(head) + len(records), message_index_offsets={},
                        message_index_length=0, compression="", compressed_size=len(records),
                        uncompressed_size=len(records))
        pos = ci.chunk_start_offset + ci.chunk_length
        indexes = []
        for cid, entries in self._chunk_index.items():   # (hand-written: the hot path)
            size = len(entries) * 8
            indexes.append(_INDEX_HEAD.pack(OP_MESSAGE_INDEX, 6 + size, cid, size) + entries.tobytes())
            ci.message_index_offsets[cid] = pos + ci.message_index_length
            ci.message_index_length += len(indexes[-1])
        self._write(head, records, *indexes)
        self._chunk_indexes.append(ci)
        st = self.statistics
        st.message_start_time = min(st.message_start_time, t0) if st.chunk_count else t0
        st.message_end_time = max(st.message_end_time, t1)
        st.chunk_count += 1
        self._reset_chunk()

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        self.flush()
        rec = _records(Metadata(name=name, metadata=metadata))
        self._metadata_indexes.append(mcap_records.MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._write(rec)
        self.statistics.metadata_count += 1

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file; again: nothing."""
        if self._fd < 0:
            return
        self.flush()
        self._write(_records(mcap_records.DataEnd(data_section_crc=0)))
        summary_start = self._pos
        st = self.statistics
        st.schema_count = len(self._schemas)
        st.channel_count = len(self._channels)
        groups = [(OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels), (OP_STATISTICS, [st]),
                  (OP_CHUNK_INDEX, self._chunk_indexes), (OP_METADATA_INDEX, self._metadata_indexes)]
        summary = b""
        offsets = []
        for op, records in groups:
            if records:
                data = _records(*records)
                offsets.append(mcap_records.SummaryOffset(
                    group_opcode=op, group_start=summary_start + len(summary), group_length=len(data)))
                summary += data
        offsets_start = summary_start + len(summary)
        summary += _records(*offsets)
        footer_head = _REC.pack(OP_FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(offsets_start)
        crc = zlib.crc32(summary + footer_head)
        self._write(summary, footer_head, _U32.pack(crc), MAGIC)
        os.close(self._fd)
        self._fd = -1   # a later write fails (EBADF), never reaching a file that reused the number


# ---------------------------------------------------------------------------- reading
def _parse(record: type, buf, pos: int, length: int):
    """A Schema, Channel or Metadata record from its content buf[pos:pos + length], by mcap."""
    try:
        return record.read(ReadDataStream(io.BytesIO(buf[pos:pos + length])))
    except (McapError, UnicodeDecodeError) as err:
        why = str(err) or "a field overruns it"
        raise McapFormatError(f"malformed {record.__name__} record ({why})") from None


_DECOMPRESSORS = {"zstd": "zstandard", "lz4": "lz4"}   # chunk compression -> the module mcap uses


def _chunk_view(fbuf, pos: int, length: int, verify_crc: bool = False) -> tuple[object, int, int]:
    """The records of the chunk whose content is fbuf[pos:pos + length]: (buf, start, end),
    buf[start:end] (buf = fbuf when uncompressed, else the decompressed bytes)."""
    _t0, _t1, usize, crc, clen = _CHUNK_HEAD.unpack_from(fbuf, pos)
    p = pos + _CHUNK_HEAD.size + clen
    if p + 8 > pos + length:
        raise McapFormatError("the compression name overruns the chunk record")
    comp = bytes(fbuf[p - clen:p]).decode("utf-8")
    (rlen,) = _U64.unpack_from(fbuf, p)
    start, end = p + 8, p + 8 + rlen
    if end > pos + length:
        raise McapFormatError("chunk records overrun the chunk record")
    buf = fbuf
    if comp:   # a foreign writer's compressed chunk: decompressed by mcap
        if comp not in _DECOMPRESSORS:
            raise McapFormatError(f"unknown chunk compression {comp!r}")
        chunk = Chunk(compression=comp, data=bytes(fbuf[start:end]), message_start_time=_t0,
                      message_end_time=_t1, uncompressed_crc=crc, uncompressed_size=usize)
        try:
            buf = get_chunk_data_stream(chunk)[0].read(usize)
        except UnsupportedCompressionError:
            raise McapFormatError(f"the bag has {comp}-compressed chunks; pip install "
                                  f"{_DECOMPRESSORS[comp]}") from None
        start, end = 0, len(buf)
    if verify_crc and crc and zlib.crc32(buf[start:end]) != crc:
        raise McapFormatError("chunk CRC mismatch")
    return buf, start, end


class McapFile:
    """A complete MCAP file, memory-mapped, with its summary read."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            with open(self.path, "rb") as fh:
                size = os.fstat(fh.fileno()).st_size
                if size == 0:
                    raise McapTruncatedError(f"{self.path} is empty")
                self.buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except OSError as err:
            raise McapFormatError(f"cannot read {self.path}: {err.strerror}") from err
        buf = self.buf
        if buf[:8] != MAGIC:
            raise McapFormatError(f"{self.path} is not an MCAP file (bad magic)")
        if size < 8 + 9 + 20 + 8 or buf[size - 8:] != MAGIC:
            raise McapTruncatedError(f"{self.path} has no MCAP footer: the file was cut short")
        op, length, summary_start = struct.unpack_from("<BQQ", buf, size - 8 - 29)
        if op != OP_FOOTER or length != 20 or summary_start == 0:
            raise McapTruncatedError(f"{self.path}: no valid MCAP footer or no summary section")
        try:   # the summary (schemas, channels, statistics, indexes) through mcap's reader
            reader = SeekingReader(buf)
            self.profile = reader.get_header().profile
            summary = reader.get_summary()
            self.metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        except (McapError, struct.error, ValueError) as err:
            raise McapFormatError(f"{self.path}: unreadable MCAP summary ({err})") from None
        self.schemas: dict[int, Schema] = dict(summary.schemas)
        self.channels: dict[int, Channel] = dict(summary.channels)
        self.chunk_indexes: list[ChunkIndex] = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        self.statistics: Statistics | None = summary.statistics
        self._scanned: ScanResult | None = None
        if (self.statistics is None or not self.chunk_indexes and self.statistics.message_count
                or not all(ci.message_index_offsets for ci in self.chunk_indexes)):
            # no statistics or no (message) indexes: a foreign writer; every record read
            result = self._scanned = scan(buf)
            self.schemas.update(result.schemas)
            self.channels.update(result.channels)
            cids, n = np.unique(result.message_channels, return_counts=True)
            times = result.message_log_times
            self.statistics = Statistics(
                message_count=len(times), schema_count=len(self.schemas),
                channel_count=len(self.channels), attachment_count=0, metadata_count=len(self.metadata),
                chunk_count=0, message_start_time=int(times.min()) if len(times) else 0,
                message_end_time=int(times.max()) if len(times) else 0,
                channel_message_counts=dict(zip(cids.tolist(), n.tolist())))

    def message_locations(self, channel_ids: set[int]):
        """(buffer, record offsets (int64), channel ids (uint16)) of the messages on `channel_ids`,
        in file order; the offsets point at the opcode bytes in `buffer` (the file map when the
        chunks are uncompressed, else the decompressed chunks joined)."""
        if (scanned := self._scanned) is not None:
            sel = np.isin(scanned.message_channels, list(channel_ids))
            return scanned.buf, scanned.message_offsets[sel], scanned.message_channels[sel]
        compressed = any(ci.compression for ci in self.chunk_indexes)
        parts_off: list[np.ndarray] = []
        parts_ch: list[np.ndarray] = []
        joined: list[bytes] = []
        base = 0
        for ci in self.chunk_indexes:
            wanted = [c for c in channel_ids if c in ci.message_index_offsets]
            if not wanted:
                continue
            _op, length = _REC.unpack_from(self.buf, ci.chunk_start_offset)
            vbuf, start, end = _chunk_view(self.buf, ci.chunk_start_offset + 9, length)
            origin = start
            if compressed:
                origin = base - start
                joined.append(bytes(vbuf[start:end]))
                base += end - start
            for cid in wanted:
                ipos = ci.message_index_offsets[cid]
                op, _length, _cid, n = _INDEX_HEAD.unpack_from(self.buf, ipos)
                if op != OP_MESSAGE_INDEX:
                    raise McapFormatError(f"{self.path}: bad message index offset")
                entries = np.frombuffer(self.buf, dtype="<u8", count=n // 8, offset=ipos + _INDEX_HEAD.size)
                parts_off.append(entries[1::2].astype(np.int64) + origin)
                parts_ch.append(np.full(n // 16, cid, dtype=np.uint16))
        return (b"".join(joined) if compressed else self.buf,
                np.concatenate([np.zeros(0, np.int64), *parts_off]),
                np.concatenate([np.zeros(0, np.uint16), *parts_ch]))

    def close(self) -> None:
        with contextlib.suppress(BufferError, ValueError):  # views still alive: the map goes with them
            self.buf.close()


_MSG_HEAD_DTYPE = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                            ("log_time", "<u8"), ("publish_time", "<u8")])
assert _MSG_HEAD_DTYPE.itemsize == MSG_HEAD_SIZE


def gather(buf, offsets, length: int) -> np.ndarray:
    """The `length` bytes at each offset of buf, as an (N, length) uint8 matrix."""
    joined = b"".join([buf[o:o + length] for o in np.asarray(offsets).tolist()])
    if len(joined) != len(offsets) * length:
        raise McapFormatError("a message record overruns its buffer")
    return np.frombuffer(joined, dtype=np.uint8).reshape(len(offsets), length)


def message_fields(buf, offsets: np.ndarray):
    """Vectorised header fields of message records at `offsets` (opcode bytes):
    (log_time int64, publish_time int64, sequence uint32, data offsets, data lengths)."""
    head = gather(buf, offsets, MSG_HEAD_SIZE).reshape(-1).view(_MSG_HEAD_DTYPE)
    if np.any(head["op"] != OP_MESSAGE):
        raise McapFormatError("a message index points at a record that is not a message")
    return (head["log_time"].astype(np.int64), head["publish_time"].astype(np.int64), head["sequence"].copy(),
            np.asarray(offsets, np.int64) + MSG_HEAD_SIZE, head["length"].astype(np.int64) - 22)


@dataclass
class ScanResult:
    """What a lenient walk over an MCAP file found."""

    buf: object
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    metadata: dict[str, dict[str, str]]
    message_offsets: np.ndarray          # into buf (record opcode)
    message_channels: np.ndarray
    message_log_times: np.ndarray
    complete: bool                       # a footer and the closing magic were found
    bytes_total: int
    bytes_read: int                      # up to the end of the last complete record
    chunks_complete: int
    messages_from_partial: int           # the whole messages of an incomplete last chunk
    bad_chunks: int                      # CRC mismatch or unreadable: skipped
    problem: str = ""


def scan(data) -> ScanResult:
    """Walk every record of an MCAP file (bytes or a map), keeping the messages of all complete
    chunks and the whole message records of an uncompressed last chunk cut short. Never raises
    for a file cut short; McapFormatError for bytes that are not MCAP at all."""
    total = len(data)
    if total < 8 or bytes(data[:8]) != MAGIC:
        raise McapFormatError("not an MCAP file (bad magic)")
    joined = bytearray()
    offsets, chans, times = [], [], []   # of each message kept: offset in joined, channel, log time
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    complete = False
    chunks_complete = from_partial = bad = 0
    problem = ""
    pos = read_to = 8

    def take_messages(buf, start, end, lenient: bool) -> int:
        before = len(offsets)
        p = start
        while p + 9 <= end:
            op, length = _REC.unpack_from(buf, p)
            if p + 9 + length > end:
                if lenient:
                    break
                raise McapFormatError("record overruns its chunk")
            if op == OP_MESSAGE and length >= 22:
                cid, _seq, lt = struct.unpack_from("<HIQ", buf, p + 9)
                offsets.append(len(joined) + (p - start))
                chans.append(cid)
                times.append(lt)
            elif op == OP_SCHEMA:
                s = _parse(Schema, buf, p + 9, length)
                schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse(Channel, buf, p + 9, length)
                channels[c.id] = c
            p += 9 + length
        joined.extend(bytes(buf[start:p]))
        return len(offsets) - before

    while pos < total:
        if pos + 9 > total:
            problem = f"{total - pos} trailing bytes: a record header cut short"
            break
        op, length = _REC.unpack_from(data, pos)
        cstart = pos + 9
        if op == 0 or op > 0x0F and op < 0x80:
            problem = f"unknown opcode 0x{op:02x} at byte {pos}: stopped reading there"
            break
        if cstart + length > total:
            records = cstart + _CHUNK_HEAD.size + 8   # after the header and the records' length
            if op == OP_CHUNK and records <= total and _CHUNK_HEAD.unpack_from(data, cstart)[4] == 0:
                # the last chunk, cut short, uncompressed (compression ""): keep its whole messages
                from_partial += take_messages(data, records, total, lenient=True)
            problem = (f"the last record (opcode 0x{op:02x}, {length} bytes at byte {pos}) is "
                       f"cut short: {total - pos} bytes unreadable")
            break
        try:
            if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):   # outside chunks: the same as inside
                take_messages(data, pos, cstart + length, lenient=False)
            elif op == OP_CHUNK:
                try:
                    take_messages(*_chunk_view(data, cstart, length, verify_crc=True), lenient=False)
                    chunks_complete += 1
                except (McapFormatError, struct.error):
                    bad += 1
            elif op == OP_METADATA:
                m = _parse(Metadata, data, cstart, length)
                metadata[m.name] = m.metadata
            elif op == OP_FOOTER:
                complete = bytes(data[cstart + length:cstart + length + 8]) == MAGIC
                read_to = cstart + length + (8 if complete else 0)
                break
        except struct.error:
            problem = f"record (opcode 0x{op:02x}) at byte {pos} is malformed"
            break
        pos = cstart + length
        read_to = pos
    return ScanResult(
        buf=bytes(joined), schemas=schemas, channels=channels, metadata=metadata,
        message_offsets=np.array(offsets, dtype=np.int64),
        message_channels=np.array(chans, dtype=np.uint16),
        message_log_times=np.array(times, dtype=np.int64),
        complete=complete, bytes_total=total, bytes_read=read_to, chunks_complete=chunks_complete,
        messages_from_partial=from_partial, bad_chunks=bad, problem=problem)
