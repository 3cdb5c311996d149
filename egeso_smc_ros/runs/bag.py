"""rosbag2 bags through the pure-Python ``rosbags`` library: writing (recorder) and reading (analysis).

Bags are rosbag2 version 9 (Jazzy), mcap storage by default, with every message definition
stored, so that ``ros2 bag info``/``play``, Foxglove and ``rosbags.highlevel.AnyReader`` open them.
A bag whose recorder was killed has no ``metadata.yaml`` and an mcap file without summary or
footer; :func:`read_bag` reads such a bag up to its last complete record and says it was
truncated. No rclpy here.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ..core.errors import ConfigurationError
from .mcap_append import appender_for

#: What the closed loop publishes, plus /clock and /diagnostics (relative names resolve in the
#: recorder's namespace).
DEFAULT_TOPICS = (
    "measurement",
    "estimate",
    "command",
    "controller_state",
    "setpoint",
    "disturbance",
    "joint_states",
    "ground_truth",
    "/clock",
    "/diagnostics",
)
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagError(ConfigurationError):
    """A bag that cannot be written or read; the message is one line naming the bag."""


def jazzy_typestore() -> Any:
    """The Jazzy message definitions (named explicitly: ``Stores.LATEST`` is a later release)."""
    return get_typestore(Stores.ROS2_JAZZY)


# ---------------------------------------------------------------- writing
class BagWriter:
    """A rosbag2 writer that refuses to overwrite by accident and flushes complete chunks.

    Parameters
    ----------
    path
        The bag folder to create.
    storage
        ``mcap`` (default, what Jazzy's ``ros2 bag record`` writes) or ``sqlite3``.
    overwrite
        Replace an existing bag at ``path`` (only a folder that holds a bag is ever removed).
    """

    def __init__(self, path: Path | str, storage: str = "mcap", overwrite: bool = False) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"bag storage: unknown {storage!r} (known: {', '.join(STORAGES)})")
        if self.path.exists():
            if not overwrite:
                raise BagError(
                    f"bag {self.path} exists already; not overwriting (set overwrite to replace it)"
                )
            if not _holds_bag(self.path):
                raise BagError(f"bag {self.path} exists and is not a bag; not removing it")
            shutil.rmtree(self.path)
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"bag {self.path}: cannot create {parent}: {exc.strerror}") from None
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BagError(f"bag {self.path}: folder {parent} is not writable")
        self.typestore = jazzy_typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        try:
            self.writer.open()
        except OSError as exc:
            raise BagError(f"bag {self.path}: cannot write: {exc.strerror}") from None
        self.storage = storage
        # mcap: each message record in one struct.pack (mcap_append.py; the library's own write
        # costs ~10 us a message, the largest item of a recorded sample).
        self._append = appender_for(self.writer)
        self.counts: dict[str, int] = {}
        self.total = 0  # messages written, all topics
        self.topic_types: dict[str, str] = {}
        self._connections: dict[str, Any] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Declare a topic (its definition comes from the Jazzy typestore)."""
        if msgtype not in self.typestore.types:
            raise BagError(f"bag {self.path}: topic {topic}: type {msgtype} is not a Jazzy standard type")
        self._connections[topic] = self.writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(offered_qos)
        )
        self.counts[topic] = 0
        self.topic_types[topic] = msgtype

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message, untouched, received at ``log_time_ns``."""
        connection = self._connections[topic]
        if self._append is not None:
            self._append.write(connection.id, log_time_ns, data)
        else:
            self.writer.write(connection, log_time_ns, data)
        self.counts[topic] += 1
        self.total += 1

    def set_metadata(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml."""
        self.writer.set_custom_data(key, value)

    def flush(self) -> None:
        """Put everything received so far into a complete mcap chunk on disk, so that a recorder
        killed afterwards loses nothing before this point. (No-op for sqlite3.)"""
        storage = getattr(self.writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if chunk is None:  # sqlite3, or a rosbags without these internals
            return
        if chunk.bio.tell():
            if self._append is not None:
                self._append.close_chunk()
            else:
                storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        """Write the summary and metadata.yaml; the bag is complete afterwards."""
        if not self.closed:
            self.closed = True
            if self._append is not None:
                self.flush()  # the appender's last chunk: its index is the appender's own
            self.writer.close()


def _holds_bag(path: Path) -> bool:
    return path.is_dir() and any(
        p.name == "metadata.yaml" or p.suffix in (".mcap", ".db3") for p in path.iterdir()
    )


def rosbags_qos(reliable: bool, transient_local: bool, depth: int) -> Qos:
    """A rosbags QoS record (for metadata.yaml's offered_qos_profiles)."""
    from rosbags.interfaces import QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    forever = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=forever,
        lifespan=forever,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=forever,
        avoid_ros_namespace_conventions=False,
    )


# ---------------------------------------------------------------- reading
@dataclass
class BagMessage:
    """One message: header stamp (or the log time for messages without one), log time, content."""

    stamp_ns: int
    log_ns: int
    msg: Any


@dataclass
class BagContents:
    """Everything read from one bag, by topic, in log-time order."""

    path: Path
    topics: dict[str, list[BagMessage]] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    truncated: bool = False
    notes: list[str] = field(default_factory=list)

    def messages(self, topic: str) -> list[BagMessage]:
        """The messages of ``topic`` (a relative name: at the root first), else of the one topic
        whose last name component matches (so a namespaced bag reads like a root one)."""
        for name in (topic, "/" + topic):
            if name in self.topics:
                return self.topics[name]
        base = topic.rstrip("/").rsplit("/", 1)[-1]
        found = [name for name in self.topics if name.rsplit("/", 1)[-1] == base]
        return self.topics[found[0]] if len(found) == 1 else []

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.topics.values())


def read_bag(path: Path | str, topics: Iterable[str] | None = None) -> BagContents:
    """Read a rosbag2 bag (a folder, or one .mcap/.db3 file), ours or ``ros2 bag record``'s.

    ``topics``: only these (full names, or last name components such as ``ground_truth``).
    A bag whose writer never closed it (no metadata.yaml, mcap without footer) is read up to its
    last complete record and marked ``truncated``.

    Raises
    ------
    BagError
        The path does not exist or holds nothing readable as a bag.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path}: no such file or folder")
    wanted = set(topics) if topics is not None else None
    contents = BagContents(path)
    source = path
    if path.is_dir() and not (path / "metadata.yaml").exists():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise BagError(f"bag {path}: no metadata.yaml and no .mcap file: not a bag")
        source = files[0]
        contents.truncated = True
        contents.notes.append("no metadata.yaml: the recorder did not close the bag")
    contents.metadata = _custom_data(path / "metadata.yaml") if path.is_dir() else {}
    with tempfile.TemporaryDirectory(prefix="egeso_bag_") as tmp:
        if source.is_file() and source.suffix == ".mcap":
            repaired = _repair_mcap(source, Path(tmp))
            if repaired is not None:
                source, note = repaired
                contents.truncated = True
                contents.notes.append(note)
        try:
            _read_into(contents, source, wanted)
        except BagError:
            raise
        except Exception as exc:  # rosbags raises several types for corrupt files
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise BagError(f"bag {path}: cannot be read: {text}") from None
    return contents


def _read_into(contents: BagContents, source: Path, wanted: set[str] | None) -> None:
    with AnyReader([source], default_typestore=jazzy_typestore()) as reader:
        connections = [
            c
            for c in reader.connections
            if wanted is None or c.topic in wanted or c.topic.rsplit("/", 1)[-1] in wanted
        ]
        for conn in connections:
            contents.types[conn.topic] = conn.msgtype
            contents.topics.setdefault(conn.topic, [])
        if not connections:  # rosbags reads every topic for an empty list
            return
        for conn, log_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, conn.msgtype)
            contents.topics[conn.topic].append(BagMessage(_stamp_ns(msg, log_ns), log_ns, msg))


def _custom_data(metadata_file: Path) -> dict[str, str]:
    """metadata.yaml's custom_data (rosbag2 version >= 6), {} where there is none."""
    try:
        info = yaml.safe_load(metadata_file.read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}
    custom = info.get("custom_data") if isinstance(info, dict) else None
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _stamp_ns(msg: Any, log_ns: int) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None) or getattr(msg, "clock", None)
    if stamp is None:
        return log_ns
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _repair_mcap(source: Path, folder: Path) -> tuple[Path, str] | None:
    """A readable copy of an mcap file that lacks its footer, cut after the last complete record;
    None if the file is complete."""
    data = source.read_bytes()
    if len(data) < len(MCAP_MAGIC) or not data.startswith(MCAP_MAGIC):
        raise BagError(f"bag {source}: not an mcap file (bad magic)")
    if data.endswith(MCAP_MAGIC) and len(data) > 2 * len(MCAP_MAGIC) + 29:
        return None
    end = pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if data[pos] in (0x02, 0x0F) or pos + 9 + length > len(data):
            break  # footer/data end (a summary follows) or the record the kill cut short
        pos += 9 + length
        end = pos
    footer = bytes([0x02]) + struct.pack("<QQQI", 20, 0, 0, 0) + MCAP_MAGIC
    repaired = folder / source.name
    repaired.write_bytes(data[:end] + footer)
    return repaired, f"mcap file not closed: read up to byte {end} of {len(data)}"
