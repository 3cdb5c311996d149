"""One closed-loop run as sample arrays, from what a monitor or a bag recorded (no rclpy).

The bringup's monitor and the bag analysis fill the same :class:`LoopRecord` (messages by sample
stamp) and turn it into the same :class:`LoopRun` here, so the indices of a bag equal those the
bringup printed for the same run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.metrics import overshoot, performance_indices, settling_time
from ..core.sampled import LOCKSTEP, stamp_seconds
from ..core.scenario import Scenario


@dataclass
class LoopRecord:
    """What the monitor saw, by sample stamp (ns)."""

    truth: dict[int, np.ndarray] = field(default_factory=dict)
    setpoint: dict[int, float] = field(default_factory=dict)
    command: dict[int, float] = field(default_factory=dict)
    plant_status: dict[str, str] = field(default_factory=dict)
    finished: bool = False
    first_wall: float | None = None  # monotonic time the simulator was seen to start the run
    run_wall: float = float("nan")
    armed: bool = False
    cpu_percent: dict[str, float] = field(default_factory=dict)
    #: The latest two /diagnostics values of each node (by status name), oldest first.
    node_status: dict[str, list[dict[str, str]]] = field(default_factory=dict)

    def note_status(self, name: str, values: dict[str, str]) -> None:
        history = self.node_status.setdefault(name, [])
        history.append(values)
        del history[:-2]

    def recorder_behind(self) -> str:
        """What the recorder has not yet reported recorded, of what the nodes report published on
        topics whose count stopped growing; '' once it has everything (or is unknown)."""
        recorder = [h[-1] for name, h in self.node_status.items() if name.endswith("recorder")]
        if not recorder:
            return "no recorder status yet"
        recorded = {
            key.removeprefix("recorded ").rsplit("/", 1)[-1]: int(float(value))
            for key, value in recorder[0].items()
            if key.startswith("recorded ")
        }
        behind = []
        for name, history in self.node_status.items():
            if name.endswith("recorder") or len(history) < 2:
                continue
            for key, value in history[-1].items():
                if key.startswith("published ") and history[0].get(key) == value:
                    topic = key.removeprefix("published ").rsplit("/", 1)[-1]
                    if recorded.get(topic, 0) < int(float(value)):
                        behind.append(f"{topic} {recorded.get(topic, 0)}/{value}")
        return ", ".join(behind)

    def complete(self, timing: str) -> bool:
        """Every sample the simulator reports stepped is here (with its command in lockstep)."""
        try:
            steps = int(float(self.plant_status.get("steps", "nan")))
        except ValueError:
            return False
        if len(self.truth) < steps + 1:
            return False
        last = max(self.truth)
        return timing != LOCKSTEP or (last in self.command and len(self.setpoint) >= steps + 1)


@dataclass
class LoopRun:
    """A finished run: sample arrays (one row per sample) and the loop figures."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray
    loop: dict[str, float]
    exit_codes: dict[str, int | None]
    stamps_ns: np.ndarray | None = None  # the samples' stamps; t = (stamps_ns - stamps_ns[0]) s

    def indices(self, transient_end: float | None = None) -> dict[str, float]:
        """The paper's indices plus overshoot, settling time, peak |u| and peak |x2|."""
        out = performance_indices(self.t, self.y - self.r, self.u)
        mask = self.t < transient_end if transient_end is not None else np.ones(len(self.t), bool)
        r_final, y0 = float(self.r[mask][-1]), float(self.y[0])
        out["overshoot_percent"] = overshoot(self.t[mask], self.y[mask], r_final, y0)
        out["settling_time_s"] = settling_time(self.t[mask], self.y[mask], r_final, y0)
        out["peak_abs_u"] = float(np.max(np.abs(self.u)))
        if self.x.shape[1] >= 2:
            out["peak_abs_x2"] = float(np.max(np.abs(self.x[:, 1])))
        return out


def hold_latest(values: dict[int, float], stamps: np.ndarray) -> np.ndarray:
    """The latest value at or before each stamp (nan before the first), as a ZOH holds it."""
    if not values:
        return np.full(len(stamps), np.nan)
    keys = np.array(sorted(values), dtype=np.int64)
    held = np.array([values[k] for k in keys], dtype=float)
    idx = np.searchsorted(keys, stamps, side="right") - 1
    return np.where(idx >= 0, held[np.maximum(idx, 0)], np.nan)


class IncompleteRecord(RuntimeError):
    """Too little was recorded to make a run of it; the message says what is missing."""


def assemble(
    record: LoopRecord,
    scenario: Scenario,
    exit_codes: dict[str, int | None],
    timing: str,
    partial: bool = False,
) -> LoopRun:
    """Sample arrays from the recorded messages; u_k is the voltage applied over [t_k, t_k+1).

    ``truth`` rows are the true state, d, w and u_prev (the simulator's ``ground_truth``).
    ``partial``: a recording cut short (a truncated bag) gives the run up to the last sample
    whose set point and command are known, instead of an error.
    """
    stamps = sorted(record.truth)
    if len(stamps) < 2:
        raise IncompleteRecord(f"fewer than two samples recorded ({len(stamps)})")
    if timing == LOCKSTEP and not partial and not record.complete(timing):
        raise IncompleteRecord(
            f"incomplete recording ({len(stamps)} samples, {len(record.setpoint)} set points, "
            f"{len(record.command)} commands for {record.plant_status.get('steps')} steps)"
        )
    if timing == LOCKSTEP and partial:
        # Keep the prefix with every set point; the last sample also needs its command.
        known = [s in record.setpoint for s in stamps]
        stamps = stamps[: known.index(False)] if False in known else stamps
        while stamps and stamps[-1] not in record.command:
            stamps = stamps[:-1]
        if len(stamps) < 2:
            raise IncompleteRecord("fewer than two samples with their set point and command recorded")
    n = scenario.plant.n
    truth = np.array([record.truth[s] for s in stamps])
    x = truth[:, :n]
    applied = truth[1:, n + 2]  # u_prev of sample k+1 = u applied over [t_k, t_k+1)
    if timing == LOCKSTEP:
        # Checked above: the last command and every set point are here.
        u = np.append(applied, record.command[stamps[-1]])
        r = np.array([record.setpoint.get(s, np.nan) for s in stamps])
    else:
        u = np.append(applied, applied[-1])  # the last command is never applied; hold the one before
        # Real time: the controller holds the latest set point, so do the same here.
        r = hold_latest(record.setpoint, np.array(stamps, dtype=np.int64))
        # The loop may start a few samples before the first set point arrives (the controller
        # holds 0 V until then): the run is analysed from the first set point on.
        known = ~np.isnan(r)
        if not np.any(known):
            raise IncompleteRecord("no set point was recorded")
        first = int(np.argmax(known))
        stamps, x, u, r = stamps[first:], x[first:], u[first:], r[first:]
    if np.any(np.isnan(r)):
        missing = int(np.sum(np.isnan(r)))
        raise IncompleteRecord(f"{missing} samples without a recorded set point")
    t = np.array([stamp_seconds(s - stamps[0]) for s in stamps])
    y = x @ scenario.plant.C[0]
    return LoopRun(t, x, y, r, u, loop_figures(record), exit_codes, np.array(stamps, dtype=np.int64))


def loop_figures(record: LoopRecord) -> dict[str, float]:
    """Steps, missed periods, latency, wall time and CPU of a run, from the simulator's status."""
    status = record.plant_status

    def number(key: str) -> float:
        try:
            return float(status.get(key, "nan"))
        except ValueError:
            return float("nan")

    return {
        "steps": number("steps"),
        "missed": number("missed_periods"),
        "latency_p50_s": number("latency_p50_s"),
        "latency_p99_s": number("latency_p99_s"),
        "latency_max_s": number("latency_max_s"),
        "command_timeouts": number("command_timeouts"),
        "late_commands": number("late_commands"),
        "run_wall_s": record.run_wall,
        "steps_per_s": number("steps") / record.run_wall if record.run_wall > 0 else float("nan"),
        **{f"cpu_percent_{name}": value for name, value in record.cpu_percent.items()},
    }
