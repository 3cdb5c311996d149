"""A one-line progress report for long runs: simulated time against the horizon, samples/s.

Written to a terminal only: a stream that is not a terminal (a pipe, a file, a CI log) or a set
``CI`` variable keeps it silent, so scripted and ``--json`` use see only the results.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO


def wanted(stream: TextIO) -> bool:
    """True where a progress line helps: an interactive terminal, not CI."""
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty()) and not os.environ.get("CI")


class StatusLine:
    """One line of text redrawn in place (carriage return) by :meth:`show`, cleared by
    :meth:`close`; on ``stream`` (default stderr) only where ``enabled`` (default :func:`wanted`)."""

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = wanted(self.stream) if enabled is None else enabled
        self._width = 0

    def show(self, text: str) -> None:
        if not self.enabled:
            return
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def close(self) -> None:
        """Clear the line (the results follow on a clean line)."""
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0


class Progress(StatusLine):
    """``update(sim_time, steps)`` redraws ``label  sim 3.2 / 14.0 s  23 %  2804 samples/s`` in
    place (carriage return); ``close()`` clears it. ``enabled`` defaults to :func:`wanted`."""

    def __init__(
        self, horizon: float, label: str = "", stream: TextIO | None = None, enabled: bool | None = None
    ) -> None:
        super().__init__(stream, enabled)
        self.horizon = float(horizon)
        self.label = label
        self._first: tuple[float, int] | None = None  # (wall, steps) at the first report

    def update(self, sim_time: float, steps: int, wall: float | None = None) -> None:
        if not self.enabled:
            return
        now = time.monotonic() if wall is None else wall
        if self._first is None:
            self._first = (now, steps)
        elapsed = now - self._first[0]
        rate = (steps - self._first[1]) / elapsed if elapsed > 0 else 0.0
        share = 100.0 * sim_time / self.horizon if self.horizon > 0 else 0.0
        text = f"{self.label}  sim {sim_time:.1f} / {self.horizon:.1f} s  {share:3.0f} %"
        if rate > 0:
            text += f"  {rate:.0f} samples/s"
        self.show(text)
