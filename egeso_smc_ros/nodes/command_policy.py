"""The one-command-source policy: which publisher of ``command`` counts, told by its GID.

Pure (no ROS): the first publisher seen since a release is the source; every other one is
refused and counted. The node side (:mod:`.command_source`) gives it each message's publisher
GID and acts on its answer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum


class Admission(Enum):
    """What :meth:`CommandSource.admit` decided about one message."""

    TAKEN = "taken"  # the first publisher since release: it is the source from now on
    ACCEPTED = "accepted"  # from the source
    REFUSED_NEW = "refused_new"  # another publisher, the first time it is seen
    REFUSED = "refused"  # another publisher, seen before


@dataclass
class CommandSource:
    """The one publisher whose commands count: the first seen since :meth:`release`.

    Attributes
    ----------
    owner
        GID of the accepted publisher, or None before the first command.
    refused
        Commands refused so far, by publisher GID (kept across releases: the run's account).
    """

    owner: bytes | None = None
    refused: dict[bytes, int] = field(default_factory=dict)

    def admit(self, gid: bytes) -> Admission:
        if self.owner is None:
            self.owner = gid
            return Admission.TAKEN
        if gid == self.owner:
            return Admission.ACCEPTED
        first = gid not in self.refused
        self.refused[gid] = self.refused.get(gid, 0) + 1
        return Admission.REFUSED_NEW if first else Admission.REFUSED

    def release(self) -> None:
        """Let the next publisher seen take over."""
        self.owner = None

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())
