"""When a command reaches the actuator in real time: a constant delay of whole samples.

In real time the command answering sample k comes back after the loop's latency, which jitters.
Forwarded as it arrives, it reaches the driver before or after the driver's next tick by
chance, so the voltage over a period is the latest command or the one before, at random. With a
quantized theta (a 4096-count encoder) that random choice alone made the SLFM loop overshoot
8-11 % where the core's sampled-data loop overshoots 0.5 % with the delay held constant
(bench/actuation_jitter.py, bench/bench_bridge_actuation.py).

:class:`ActuationDelay` holds each command until the driver's sample ``delay`` samples after the
one it answers arrives, and releases it then: the driver applies every command the same number
of periods after its sample, as long as the loop answers within ``delay`` periods (minus one
delivery). A command later than that is released at once and counted late.
"""

from __future__ import annotations

from collections import deque

from .errors import ConfigurationError


class ActuationDelay:
    """Release the command answering sample k with the arrival of sample k + ``delay``.

    ``delay = 0``: every command is released as it arrives (no holding). Samples and commands
    are identified by the stamps [ns] of the samples (a command carries the stamp of the sample
    it answers).
    """

    def __init__(self, delay: int) -> None:
        if delay < 0:
            raise ConfigurationError(f"actuation_delay_samples: must be >= 0, got {delay}")
        self.delay = delay
        self.recent: deque[int] = deque(maxlen=delay + 1)  # the latest samples' stamps
        self.pending: dict[int, tuple[float, float]] = {}  # answered stamp -> (arrival, u)
        self.late = 0

    def on_command(self, answered_ns: int, arrival: float, u: float) -> bool:
        """A command arrived: True to release it at once (no delay, or late), else it is held."""
        if self.delay == 0:
            return True
        newer = sum(1 for s in self.recent if s > answered_ns)
        if newer >= self.delay or (self.recent and answered_ns < self.recent[0]):
            self.late += 1  # its release time has passed
            return True
        self.pending[answered_ns] = (arrival, u)
        return False

    def on_sample(self, stamp_ns: int) -> tuple[float, float] | None:
        """A sample arrived: the (arrival, u) of the command now due, or None.

        Of several commands due (after a lost sample) the one answering the newest sample wins;
        the older are dropped, as a driver holds only the latest voltage.
        """
        if self.recent and stamp_ns <= self.recent[-1]:
            return None  # a repeat or an older sample: time did not move
        self.recent.append(stamp_ns)
        if self.delay == 0 or len(self.recent) <= self.delay:
            return None
        due_ns = self.recent[-1 - self.delay]
        due = [s for s in self.pending if s <= due_ns]
        if not due:
            return None
        released = self.pending[max(due)]
        for s in due:
            del self.pending[s]
        return released
