"""Faults of a run, from the /diagnostics its bag recorded.

Every node of the package reports on /diagnostics: once a second, and at once when a fault
appears (a safety fault of the bridge or the simulator, a refused command source, a lost
sample). The recorder writes /diagnostics into the bag, so a bag holds the run's faults; this
module turns those statuses into episodes: a node's status at WARN or ERROR with one message,
from the first report that said it to the first report that said something else (or OK).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .bag import BagContents

#: diagnostic_msgs/DiagnosticStatus levels by value.
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


@dataclass
class FaultEpisode:
    """One fault as the bag tells it.

    Attributes
    ----------
    node
        The status's name (``egeso_smc_ros: <namespace>/<role>``, or another node's own name).
    level
        ``WARN``, ``ERROR`` or ``STALE``.
    message
        The status's message (its cause, in the node's words).
    start_s, end_s
        Times of the first report of this fault and of the first report after it (None if the
        bag ends with it), in seconds from ``t0`` (the run's first sample).
    reports
        How many reports said it.
    values
        The key-values of its last report (counters such as ``refused_commands``).
    """

    node: str
    level: str
    message: str
    start_s: float
    end_s: float | None
    reports: int
    values: dict[str, str]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def line(self) -> str:
        until = f"{self.end_s:.3f} s" if self.end_s is not None else "the end"
        return f"{self.start_s:9.3f} s .. {until:<10} {self.level:<5} {self.node}: {self.message}"


def _level(value: Any) -> int:
    return value[0] if isinstance(value, bytes | bytearray) else int(value)


def fault_episodes(contents: BagContents, t0_ns: int | None = None) -> list[FaultEpisode]:
    """The fault episodes of the bag's /diagnostics, ordered by start time.

    Parameters
    ----------
    contents
        A read bag.
    t0_ns
        Stamp of the run's first sample (times count from it); default the first status's stamp.
    """
    reports = [
        (message.stamp_ns, status)
        for message in contents.messages("/diagnostics")
        for status in message.msg.status
    ]
    if not reports:
        return []
    reports.sort(key=lambda item: item[0])  # stable: a node's reports keep their order
    origin = reports[0][0] if t0_ns is None else t0_ns
    open_by_node: dict[str, FaultEpisode] = {}
    episodes: list[FaultEpisode] = []
    for stamp, status in reports:
        t = (stamp - origin) * 1e-9
        level = _level(status.level)
        current = open_by_node.get(status.name)
        changed = current is not None and (
            status.message != current.message or LEVEL_NAMES.get(level, str(level)) != current.level
        )
        if current is not None and (level == 0 or changed):
            current.end_s = t
            del open_by_node[status.name]
            current = None
        if level == 0:
            continue
        if current is None:
            current = FaultEpisode(
                status.name, LEVEL_NAMES.get(level, str(level)), status.message, t, None, 0, {}
            )
            open_by_node[status.name] = current
            episodes.append(current)
        current.reports += 1
        current.values = {kv.key: kv.value for kv in status.values}
    return sorted(episodes, key=lambda e: e.start_s)
