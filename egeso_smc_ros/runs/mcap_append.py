"""Message records appended to an open ``rosbags`` mcap writer with one ``struct.pack``.

``rosbags``' :class:`~rosbags.rosbag2.storage_mcap.McapWriter` builds each Message record (mcap
opcode 0x05) field by field through ``BytesIO`` objects and ``int.to_bytes``: about 10 µs a
message here, the largest item of a recorded 1 kHz sample (ten records a sample). This module
writes the same record, byte for byte, with one precompiled :class:`struct.Struct`, and keeps the
writer's own account the way its ``write`` does (chunk and bag time ranges, the chunk's message
index, the channel and connection counts, the bag's first and last stamp), so ``close_chunk``
and ``close`` finish the file as ``rosbags`` would. The test writes one message stream both
ways and compares the files' bytes.

It relies on the writer's internals (``storage.chunk``, ``channel_stats``, ``counts``), checked by
:func:`appender_for` at open; a ``rosbags`` whose internals differ gets ``None`` and the caller
keeps the library's own ``write``.
"""

from __future__ import annotations

import struct
import sys
from array import array
from collections import defaultdict
from io import BytesIO
from typing import Any

from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk

#: Message record header: opcode, record length, channel id, sequence, log time, publish time.
MESSAGE_HEADER = struct.Struct("<BQHIQQ")
MESSAGE_OPCODE = 0x05
#: The record length counts the fields after it: channel id (2), sequence (4), two times (16).
MESSAGE_FIELDS = 22
#: rosbags closes a chunk once its buffer holds more than this many bytes.
CHUNK_LIMIT = 2**20
CHUNK_OPCODE, MESSAGE_INDEX_OPCODE = 0x06, 0x07
RECORD_HEADER = struct.Struct("<BQ")  # opcode, record length
INDEX_HEADER = struct.Struct("<HI")  # Message Index: channel id, bytes of (log time, offset) pairs


class McapAppender:
    """``write(connection_id, timestamp, data)``: one Message record into the open chunk."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.storage: McapWriter = writer.storage
        # The open chunk's message index, channel by channel, as the (log time, offset) uint64
        # pairs its Message Index record holds, packed as they come: packing them all at the
        # flush cost ~0.17 us a message, a 0.1 s flush at 1 kHz about 170 us on the loop thread.
        # (rosbags keeps its own in chunk.msgs; the appender closes every chunk it wrote into:
        # BagWriter.flush and close call close_chunk.)
        self.index: dict[int, array[int]] = {}

    def write(self, connection_id: int, timestamp: int, data: bytes | memoryview) -> None:
        storage = self.storage
        chunk = storage.chunk
        bio = chunk.bio
        offset = bio.tell()
        # rosbags writes sequence 0 and the log time as the publish time.
        bio.write(
            MESSAGE_HEADER.pack(
                MESSAGE_OPCODE, MESSAGE_FIELDS + len(data), connection_id, 0, timestamp, timestamp
            )
        )
        bio.write(data)
        entries = self.index.get(connection_id)
        if entries is None:
            entries = self.index[connection_id] = array("Q")
        entries.append(timestamp)
        entries.append(offset)
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        if timestamp < storage.message_start_time:
            storage.message_start_time = timestamp
        if timestamp > storage.message_end_time:
            storage.message_end_time = timestamp
        storage.channel_stats[connection_id] += 1
        writer = self.writer  # its account gives metadata.yaml's counts, start and duration
        writer.counts[connection_id] += 1
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp
        if bio.tell() > CHUNK_LIMIT:
            self.close_chunk()

    def close_chunk(self) -> None:
        """``McapWriter.close_chunk`` with each record packed at once: the chunk, a message index
        per channel (two uint64 a message, ~0.5 us each through ``int.to_bytes``; here packed
        already) and the chunk index kept for the summary. A flush every 0.1 s at 1 kHz closes
        a chunk of ~1000 messages."""
        storage = self.storage
        chunk = storage.chunk
        records = chunk.bio.getvalue()
        compressed = storage.compressor(records)
        compression = storage.compression.encode()
        start, end = chunk.message_start_time, chunk.message_end_time
        head = b"".join(
            (
                struct.pack("<QQQII", start, end, len(records), 0, len(compression)),
                compression,
                struct.pack("<Q", len(compressed)),
            )
        )
        bio = storage.bio
        chunk_start = bio.tell()
        bio.write(RECORD_HEADER.pack(CHUNK_OPCODE, len(head) + len(compressed)))
        bio.write(head)
        bio.write(compressed)  # not joined to the head: a copy of the whole chunk saved
        chunk_end = bio.tell()
        offsets = []
        for channel, entries in self.index.items():
            offsets.append((channel, bio.tell()))
            pairs = entries.tobytes()
            bio.write(RECORD_HEADER.pack(MESSAGE_INDEX_OPCODE, 6 + len(pairs)))
            bio.write(INDEX_HEADER.pack(channel, len(pairs)))
            bio.write(pairs)
        summary = BytesIO()
        summary.write(
            struct.pack("<QQQQI", start, end, chunk_start, chunk_end - chunk_start, 10 * len(offsets))
        )
        for channel, offset in offsets:
            summary.write(struct.pack("<HQ", channel, offset))
        summary.write(struct.pack("<QI", bio.tell() - chunk_end, len(compression)))
        summary.write(compression)
        summary.write(struct.pack("<QQ", len(compressed), len(records)))
        storage.chunks.append(summary)
        storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self.index = {}


def appender_for(writer: Any) -> McapAppender | None:
    """An appender for ``writer`` (an open ``rosbags.rosbag2.Writer``), or None where it would not
    write what the writer writes: another storage, per-message compression, or internals that
    differ from the ones this module was written against, or a big-endian machine."""
    storage = getattr(writer, "storage", None)
    if (
        type(storage) is not McapWriter
        or getattr(writer, "compression_mode", None) == CompressionMode.MESSAGE
    ):
        return None
    chunk = getattr(storage, "chunk", None)
    needed = (
        all(
            hasattr(storage, a)
            for a in (
                "message_start_time",
                "message_end_time",
                "channel_stats",
                "bio",
                "chunks",
                "compressor",
            )
        )
        and isinstance(getattr(storage, "compression", None), str)
        and all(hasattr(chunk, a) for a in ("bio", "msgs", "message_start_time", "message_end_time"))
        and isinstance(getattr(writer, "counts", None), dict)
        and all(hasattr(writer, a) for a in ("min_timestamp", "max_timestamp"))
        and sys.byteorder == "little"  # the index's uint64 as mcap writes them
        and array("Q").itemsize == 8
    )
    return McapAppender(writer) if needed else None
