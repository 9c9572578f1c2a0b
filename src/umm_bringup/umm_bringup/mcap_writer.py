"""A fast MCAP writer for BagWriter: the same file, byte for byte, as ``mcap.writer.Writer``
(mcap 1.6, uncompressed chunks, every index, summary with repeated schemas and channels,
statistics and summary offsets, chunk CRCs, no data-section CRC), at ~1.5 us a message
instead of ~12 us: a message record is packed with one ``struct`` call and kept in a list until
its chunk is full. The rare records (schemas, channels, chunk, indexes, summary) are written
with mcap's own record classes. Byte identity with mcap's writer is a test (test_bag.py).
"""
from __future__ import annotations

import struct
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

_MESSAGE = struct.Struct("<BQHIQQ")     # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED = 22                      # bytes of a message record after its length, before the data


class McapWriter:
    """The subset of ``mcap.writer.Writer`` BagWriter uses: start, register_schema,
    register_channel, add_message, add_metadata, finish (uncompressed chunks of ``chunk_size``)."""

    def __init__(self, stream, chunk_size: int):
        self._stream = stream
        self._chunk_size = chunk_size
        self._schemas: dict = {}
        self._channels: dict = {}
        self._chunk_indexes: list = []
        self._metadata_indexes: list = []
        self._counts: dict = {}
        self._message_count = 0
        self._metadata_count = 0
        self._start = 0
        self._end = 0
        self._new_chunk()

    # -- the chunk in progress
    def _new_chunk(self) -> None:
        self._parts: list = []
        self._size = 0
        self._indexes: dict = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0

    def _chunk_record(self, record) -> None:
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self._parts.append(data)
        self._size += len(data)
        if self._size > self._chunk_size:
            self._finalize_chunk()

    def _write(self, record) -> int:
        """Write one record to the file; returns its length."""
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self._stream.write(data)
        return len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MCAP0_MAGIC)
        self._write(Header(profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        self._schemas[sid] = schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._chunk_record(schema)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata=None) -> int:
        cid = len(self._channels) + 1
        self._channels[cid] = channel = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                                                schema_id=schema_id, metadata=dict(metadata or {}))
        self._chunk_record(channel)
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if self._message_count == 0:
            self._start = log_time
        elif log_time < self._start:
            self._start = log_time
        if log_time > self._end:
            self._end = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._message_count += 1
        if self._chunk_messages == 0:
            self._chunk_start = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = []
        index.append((log_time, self._size))
        self._chunk_messages += 1
        self._parts.append(_MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence,
                                         log_time, publish_time))
        self._parts.append(data)
        self._size += 9 + _MESSAGE_FIXED + len(data)
        if self._size > self._chunk_size:
            self._finalize_chunk()

    def add_messages(self, items) -> None:
        """add_message for each (channel_id, log_time, data, publish_time) of ``items`` (sequence
        0), in one loop with the counters in local variables: the same file as calling
        add_message one by one (a test)."""
        pack, opcode, fixed, limit = _MESSAGE.pack, Opcode.MESSAGE, _MESSAGE_FIXED, self._chunk_size
        counts = self._counts
        count, start, end = self._message_count, self._start, self._end
        parts, indexes, size = self._parts, self._indexes, self._size
        c_count, c_start, c_end = self._chunk_messages, self._chunk_start, self._chunk_end
        for channel_id, log_time, data, publish_time in items:
            if count == 0 or log_time < start:
                start = log_time
            if log_time > end:
                end = log_time
            counts[channel_id] = counts.get(channel_id, 0) + 1
            count += 1
            if c_count == 0 or log_time < c_start:
                c_start = log_time
            if log_time > c_end:
                c_end = log_time
            index = indexes.get(channel_id)
            if index is None:
                index = indexes[channel_id] = []
            index.append((log_time, size))
            c_count += 1
            n = len(data)
            parts.append(pack(opcode, fixed + n, channel_id, 0, log_time, publish_time))
            parts.append(data)
            size += 9 + fixed + n
            if size > limit:
                self._size, self._chunk_messages, self._chunk_start, self._chunk_end = size, c_count, c_start, c_end
                self._finalize_chunk()
                parts, indexes, size = self._parts, self._indexes, self._size
                c_count, c_start, c_end = self._chunk_messages, self._chunk_start, self._chunk_end
        self._message_count, self._start, self._end = count, start, end
        self._size, self._chunk_messages, self._chunk_start, self._chunk_end = size, c_count, c_start, c_end

    def add_metadata(self, name: str, data: dict) -> None:
        offset = self._stream.tell()
        self._metadata_count += 1
        length = self._write(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def _finalize_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        data = b"".join(self._parts)
        chunk = Chunk(compression="", data=data, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        start = self._stream.tell()
        length = self._write(chunk)
        index = ChunkIndex(message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                           chunk_start_offset=start, chunk_length=length, message_index_offsets={},
                           message_index_length=0, compression="", compressed_size=len(data),
                           uncompressed_size=len(data))
        parts, size = [], 0
        base = start + length
        for cid, records in self._indexes.items():
            index.message_index_offsets[cid] = base + size
            # MessageIndex.write, packed at once: channel, byte length, (log time, offset) pairs
            flat = [v for pair in records for v in pair]
            parts.append(struct.pack(f"<BQHI{len(flat)}Q", Opcode.MESSAGE_INDEX, 6 + 8 * len(flat), cid,
                                     8 * len(flat), *flat))
            size += 9 + 6 + 8 * len(flat)
        index.message_index_length = size
        self._stream.write(b"".join(parts))
        self._chunk_indexes.append(index)
        self._new_chunk()

    def finish(self) -> None:
        self._finalize_chunk()
        self._write(DataEnd(0))
        summary_start = self._stream.tell()
        b = RecordBuilder()
        offsets = []

        def group(opcode, records):
            start = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=b.count - start))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels), channel_message_counts=self._counts,
            chunk_count=len(self._chunk_indexes), message_count=self._message_count,
            metadata_count=self._metadata_count, message_start_time=self._start if self._message_count else 0,
            message_end_time=self._end, schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, 0 if not summary else summary_start,
                                     summary_offset_start), crc)
        self._stream.write(summary)
        self._write(Footer(summary_start=0 if not summary else summary_start,
                           summary_offset_start=summary_offset_start, summary_crc=crc))
        self._stream.write(MCAP0_MAGIC)
