"""The mcap appender (runs/mcap_append.py) writes what rosbags' own ``Writer.write`` writes.

Independent truth: the library itself. One message stream (three topics, stamps out of order,
empty and large messages, enough bytes for several chunks, flushes between) goes into one bag
through ``rosbags.rosbag2.Writer.write`` and into another through :class:`BagWriter` (which uses
the appender); the two mcap files and metadata.yaml files are equal byte for byte.
"""

from __future__ import annotations

import random
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from egeso_smc_ros.runs.bag import BagWriter, jazzy_typestore
from egeso_smc_ros.runs.mcap_append import CHUNK_LIMIT, appender_for

TOPICS = {
    "/measurement": "sensor_msgs/msg/JointState",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def message_stream(seed: int = 7) -> list[tuple[str, int, bytes]]:
    """(topic, stamp, bytes): about 2.5 chunks of data, stamps jittered back and forth."""
    rng = random.Random(seed)
    out, size, k = [], 0, 0
    while size < int(2.5 * CHUNK_LIMIT):
        topic = rng.choice(list(TOPICS))
        data = rng.randbytes(rng.choice((0, 24, 120, 120, 5000)))
        stamp = 1_000_000 * k + rng.randint(-3_000_000, 3_000_000) + 10**18
        out.append((topic, stamp, data))
        size += len(data) + 23
        k += 1
    return out


def flush_points(n: int) -> set[int]:
    return {n // 7, n // 3, n // 3 + 1, n - 2}


def test_a_bag_through_the_appender_equals_the_librarys_byte_for_byte(tmp_path: Path) -> None:
    stream = message_stream()
    flushes = flush_points(len(stream))

    library = Writer(tmp_path / "library" / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    library.open()
    typestore = jazzy_typestore()
    connections = {
        t: library.add_connection(t, m, typestore=typestore, offered_qos_profiles=[])
        for t, m in TOPICS.items()
    }
    for i, (topic, stamp, data) in enumerate(stream):
        library.write(connections[topic], stamp, data)
        if i in flushes and library.storage.chunk.bio.tell():
            library.storage.close_chunk()  # what BagWriter.flush does
    library.close()

    ours = BagWriter(tmp_path / "ours" / "bag")
    assert ours._append is not None  # the fast path is the one under test
    for topic, msgtype in TOPICS.items():
        ours.add_topic(topic, msgtype)
    for i, (topic, stamp, data) in enumerate(stream):
        ours.write(topic, stamp, data)
        if i in flushes:
            ours.flush()
    ours.close()

    for name in ("bag.mcap", "metadata.yaml"):
        theirs = (tmp_path / "library" / "bag" / name).read_bytes()
        mine = (tmp_path / "ours" / "bag" / name).read_bytes()
        assert len(mine) == len(theirs), name
        assert mine == theirs, name
    with Reader(tmp_path / "ours" / "bag") as reader:  # and the library reads it back whole
        got = [(c.topic, stamp, bytes(data)) for c, stamp, data in reader.messages()]
    assert sorted(got) == sorted(stream)


def test_the_appender_declines_what_it_does_not_write(tmp_path: Path) -> None:
    """sqlite3 bags keep the library's own write."""
    sqlite = BagWriter(tmp_path / "sq", storage="sqlite3")
    assert sqlite._append is None
    sqlite.close()
    mcap = BagWriter(tmp_path / "mc")
    assert appender_for(mcap.writer) is not None
    mcap.close()
