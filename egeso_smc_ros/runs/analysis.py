"""The paper's indices from closed-loop bags, and comparison tables of several bags.

Reads bags of the recorder and of a real ``ros2 bag record`` of the same topics, on header
stamps (sim time in lockstep), never receive times. Per bag: IAE, ISE, ITAE, ITSE, control ITAE,
overshoot, settling time, peak |alpha|, peak |u| and, where the true state was recorded, the RMS
estimation error of each estimated state and of d. Several bags (one per controller): a table
in the paper's layout with ratios to a baseline. ``python -m egeso_smc_ros.analyze`` is its
command line.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ConfigurationError
from ..core.sampled import LOCKSTEP, REALTIME, stamp_seconds
from ..core.scenario import Scenario, load_scenario
from .bag import BagContents, read_bag
from .faults import FaultEpisode, fault_episodes
from .loop_run import IncompleteRecord, LoopRecord, LoopRun, assemble, hold_latest

#: Columns of the comparison table: key, heading, format.
COLUMNS = (
    ("IAE", "IAE", ".5g"),
    ("ISE", "ISE", ".5g"),
    ("ITAE", "ITAE", ".5g"),
    ("ITSE", "ITSE", ".5g"),
    ("control_ITAE", "ITAE(u)", ".5g"),
    ("overshoot_percent", "overshoot %", ".3f"),
    ("settling_time_s", "settling s", ".4g"),
    ("peak_abs_alpha", "peak |alpha| rad", ".4g"),
    ("peak_abs_u", "peak |u| V", ".4g"),
)
#: Indices whose ratio to the baseline is shown (the paper's five).
RATIO_KEYS = ("IAE", "ISE", "ITAE", "ITSE", "control_ITAE")


class AnalysisError(ConfigurationError):
    """A bag that holds too little for an analysis; one line naming the bag."""


@dataclass
class BagRun:
    """One analysed bag."""

    path: Path
    scenario: Scenario
    controller: str
    timing: str
    run: LoopRun
    indices: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)
    truncated: bool = False
    notes: list[str] = field(default_factory=list)
    faults: list[FaultEpisode] = field(default_factory=list)

    @property
    def label(self) -> str:
        if self.controller and self.controller in self.scenario.controllers:
            return self.scenario.label(self.controller)
        return self.controller or self.path.name


# ---------------------------------------------------------------- one bag
def analyze_bag(path: Path | str, scenario: str | None = None) -> BagRun:
    """Read one bag and compute its indices.

    Raises
    ------
    BagError, AnalysisError
        Unreadable bag, or too little in it (one line, naming the bag and what is missing).
    """
    contents = read_bag(path)
    if contents.message_count == 0:
        raise AnalysisError(f"bag {contents.path}: empty (no messages)")
    truth = contents.messages("ground_truth")
    if not truth and not contents.messages("measurement"):
        topics = ", ".join(sorted(contents.topics)) or "none"
        what = f"no ground_truth or measurement messages (topics: {topics})"
        raise AnalysisError(f"bag {contents.path}: {what}")
    identity = run_identity(contents)
    name = scenario or identity.get("scenario")
    if not name:
        raise AnalysisError(f"bag {contents.path}: which scenario? none recorded; give --scenario")
    sc = resolve_scenario(name, contents.path)
    controller = identity.get("controller", "")
    timing = identity.get("timing") or (LOCKSTEP if contents.messages("/clock") else REALTIME)
    notes = list(contents.notes)
    if truth:
        run = _run_from_truth(contents, sc, timing, notes)
    else:
        run = run_from_measurement(contents, notes)
        notes.append("no ground_truth: y from measurement, alpha from joint_states")
    indices = run_indices(run, sc)
    series = _series(contents, run)
    indices.update(estimation_rms(series))
    samples = truth or contents.messages("measurement")
    faults = fault_episodes(contents, min(m.stamp_ns for m in samples))
    return BagRun(
        contents.path, sc, controller, timing, run, indices, series, contents.truncated, notes, faults
    )


def run_identity(contents: BagContents) -> dict[str, str]:
    """scenario, controller and timing: from the bag's metadata, else the nodes' /diagnostics."""
    found = {k: v for k, v in contents.metadata.items() if k in ("scenario", "controller", "timing") and v}
    for _, values in _statuses(contents):
        for key in ("scenario", "controller", "timing"):
            if values.get(key):
                found.setdefault(key, values[key])
    return found


def resolve_scenario(name: str, bag: Path) -> Scenario:
    """A scenario by name or path; a recorded path from another machine falls back to its name."""
    try:
        return load_scenario(name)
    except ConfigurationError as first:
        stem = Path(name).stem
        if stem != name:
            try:
                return load_scenario(stem)
            except ConfigurationError:
                pass
        raise AnalysisError(f"bag {bag}: scenario {name!r}: {first}") from None


def _latest(contents: BagContents, topic: str, field_name: str) -> dict[int, np.ndarray]:
    """{stamp: values} of a JointState topic (a re-sent sample keeps its last copy)."""
    out: dict[int, np.ndarray] = {}
    for m in contents.messages(topic):
        out[m.stamp_ns] = np.asarray(getattr(m.msg, field_name), dtype=float)
    return out


def _first_values(contents: BagContents, topic: str, field_name: str) -> dict[int, float]:
    """{stamp: first entry of ``field_name``} of a one-joint JointState topic."""
    return {s: float(v[0]) for s, v in _latest(contents, topic, field_name).items()}


def _statuses(contents: BagContents) -> list[tuple[str, dict[str, str]]]:
    """(name, values) of every DiagnosticStatus in the bag's /diagnostics, in order."""
    return [
        (status.name, {kv.key: kv.value for kv in status.values})
        for message in contents.messages("/diagnostics")
        for status in message.msg.status
    ]


def _names(contents: BagContents, topic: str) -> list[str]:
    messages = contents.messages(topic)
    return list(messages[0].msg.name) if messages else []


def record_from_bag(path: Path | str, sc: Scenario) -> LoopRecord:
    """What the bringup's monitor would have recorded, read from a bag of one of its runs
    (ground_truth, setpoint, command and the simulator's last status)."""
    return _record(read_bag(path, topics=("ground_truth", "setpoint", "command", "diagnostics")), sc)


def _record(contents: BagContents, sc: Scenario) -> LoopRecord:
    names = _names(contents, "ground_truth")
    expected = (*sc.plant.state_names, "d", "w", "u_prev")
    missing = [n for n in expected if n not in names]
    if missing:
        raise AnalysisError(
            f"bag {contents.path}: ground_truth joints {names} do not fit scenario {sc.name} "
            f"(missing {missing})"
        )
    order = [names.index(n) for n in expected]
    record = LoopRecord()
    record.truth = {s: v[order] for s, v in _latest(contents, "ground_truth", "position").items()}
    record.setpoint = _first_values(contents, "setpoint", "position")
    record.command = _first_values(contents, "command", "effort")
    for name, values in _statuses(contents):
        if name.endswith("plant_simulator"):
            record.plant_status = values
    return record


def _run_from_truth(contents: BagContents, sc: Scenario, timing: str, notes: list[str]) -> LoopRun:
    """The bringup's own assembly (loop_run.assemble) on the bag's messages."""
    record = _record(contents, sc)
    if not record.setpoint:
        raise AnalysisError(f"bag {contents.path}: no setpoint messages")
    if timing == LOCKSTEP and not record.command:
        raise AnalysisError(f"bag {contents.path}: no command messages (needed in lockstep)")
    try:
        run = assemble(record, sc, {}, timing, partial=True)
    except IncompleteRecord as exc:
        raise AnalysisError(f"bag {contents.path}: {exc}") from None
    recorded = len(record.truth)
    if timing == LOCKSTEP and len(run.t) < recorded:
        notes.append(
            f"analysed the first {len(run.t)} of {recorded} samples (the rest lack set point or command)"
        )
    gaps = _gaps(run.stamps_ns)
    if gaps:
        notes.append(f"{gaps} missing samples (gaps in the stamps)")
    return run


def run_from_measurement(contents: BagContents, notes: list[str]) -> LoopRun:
    """A run from the sensor's view (a hardware bag): y measured, r held, u the voltage applied.

    The effort of measurement k + 1 is the voltage the motor held over [t_k, t_k+1) (the bridge's
    ``applied_voltage``), as ``ground_truth``'s u_prev in a simulated bag; the last sample keeps
    its command. Without finite efforts, u is the command held: then every publisher of
    ``command`` in the bag counts, a refused one too. ``identify`` fits its model to this view
    of a simulated bag too: what the sensors read, never the true state."""
    y_of = _first_values(contents, "measurement", "position")
    stamps = np.array(sorted(y_of), dtype=np.int64)
    r = hold_latest(_first_values(contents, "setpoint", "position"), stamps)
    commanded = hold_latest(_first_values(contents, "command", "effort"), stamps)
    effort_of = {s: float(v[0]) for s, v in _latest(contents, "measurement", "effort").items() if len(v)}
    applied = np.array([effort_of.get(int(s), math.nan) for s in stamps[1:]])
    voltages_at: dict[int, set[float]] = {}
    for m in contents.messages("command"):
        if len(m.msg.effort):
            voltages_at.setdefault(m.stamp_ns, set()).add(float(m.msg.effort[0]))
    several = sum(len(v) > 1 for v in voltages_at.values())
    if several:
        notes.append(f"command holds several voltages at {several} stamps (more than one publisher)")
    if len(applied) and np.all(np.isfinite(applied)):
        # The last sample's voltage was never applied: its command, if that is unambiguous.
        last = commanded[-1] if np.isfinite(commanded[-1]) and not several else applied[-1]
        u = np.append(applied, last)
    else:
        u = commanded
        notes.append("u from command (no finite effort in measurement)")
    known = ~np.isnan(r) & ~np.isnan(u)
    if np.count_nonzero(known) < 2:
        raise AnalysisError(f"bag {contents.path}: fewer than two samples with set point and command")
    first = int(np.argmax(known))
    stamps, r, u = stamps[first:], r[first:], u[first:]  # held: known from here on
    y = np.array([y_of[s] for s in stamps])
    joints = _names(contents, "joint_states")
    columns = [y]
    if "tip" in joints:
        tip = joints.index("tip")
        alpha = hold_latest(
            {s: float(v[tip]) for s, v in _latest(contents, "joint_states", "position").items()}, stamps
        )
        columns.append(alpha)
    gaps = _gaps(stamps)
    if gaps:
        notes.append(f"{gaps} missing samples (gaps in the stamps)")
    t = np.array([stamp_seconds(s - stamps[0]) for s in stamps])
    return LoopRun(t, np.column_stack(columns), y, r, u, {}, {}, stamps)


def _gaps(stamps: np.ndarray | None) -> int:
    """Samples missing between the first and last stamp, from the typical period."""
    if stamps is None or len(stamps) < 3:
        return 0
    steps = np.diff(stamps)
    period = float(np.median(steps))
    return int(np.sum(np.maximum(np.round(steps / period) - 1, 0))) if period > 0 else 0


def run_indices(run: LoopRun, sc: Scenario) -> dict[str, float]:
    """The bringup's indices (same function), plus peak |alpha| under its own name."""
    out = run.indices(sc.transient_end)
    if "peak_abs_x2" in out:
        out["peak_abs_alpha"] = out["peak_abs_x2"]
    return out


def _series(contents: BagContents, run: LoopRun) -> dict[str, np.ndarray]:
    """Time series for the figures and the estimation errors, on the run's samples."""
    stamps = run.stamps_ns if run.stamps_ns is not None else np.array([], dtype=np.int64)
    out: dict[str, np.ndarray] = {"t": run.t, "y": run.y, "r": run.r, "u": run.u}
    if run.x.shape[1] >= 2:
        out["alpha"] = run.x[:, 1]
    for topic, field_name, prefix in (
        ("controller_state", "position", "ctl:"),
        ("estimate", "position", "hat:"),
        ("ground_truth", "position", "true:"),
    ):
        names = _names(contents, topic)
        values = _latest(contents, topic, field_name)
        if not names or not values:
            continue
        for i, name in enumerate(names):
            column = {s: v[i] for s, v in values.items() if len(v) == len(names)}
            out[prefix + name] = np.array([column.get(int(s), np.nan) for s in stamps])
    return out


def estimation_rms(series: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS of x_hat - x for every estimated quantity whose truth was recorded (``d_hat`` vs d)."""
    out = {}
    for key, estimate in series.items():
        if not (key.startswith("hat:") and key.endswith("_hat")):
            continue
        name = key.removeprefix("hat:").removesuffix("_hat")
        truth = series.get("true:" + name)
        if truth is None:
            continue
        both = ~np.isnan(estimate) & ~np.isnan(truth)
        if np.any(both):
            out[f"estimation_rms_{name}"] = float(np.sqrt(np.mean((estimate[both] - truth[both]) ** 2)))
    return out


# ---------------------------------------------------------------- several bags
def comparison(runs: list[BagRun], baseline: str | None = None) -> tuple[list[dict[str, Any]], str]:
    """Rows of the comparison table (indices and ratios to the baseline) and the baseline label.

    Raises
    ------
    AnalysisError
        Bags of different scenarios, or an unknown baseline.
    """
    scenarios = {r.scenario.name for r in runs}
    if len(scenarios) > 1:
        which = ", ".join(f"{r.path.name}: {r.scenario.name}" for r in runs)
        raise AnalysisError(f"bags of different scenarios cannot share a table ({which})")
    base = runs[0]
    if baseline is not None:
        matches = [r for r in runs if baseline in (r.controller, r.label, r.path.name)]
        if not matches:
            known = ", ".join(r.controller or r.path.name for r in runs)
            raise AnalysisError(f"--baseline {baseline!r}: no such bag (known: {known})")
        base = matches[0]
    rows = []
    labels = [r.label for r in runs]
    base_label = base.label
    for r in runs:
        # Two bags of one controller: tell them apart by bag name.
        label = r.label if labels.count(r.label) == 1 else f"{r.label} ({r.path.name})"
        if r is base:
            base_label = label
        row: dict[str, Any] = {"bag": r.path.name, "controller": label}
        row.update({key: r.indices.get(key, math.nan) for key, _, _ in COLUMNS})
        for key in RATIO_KEYS:
            b = base.indices.get(key, math.nan)
            row[f"ratio_{key}"] = r.indices.get(key, math.nan) / b if b else math.nan
        rows.append(row)
    return rows, base_label


def table_text(rows: list[dict[str, Any]], baseline: str, markdown: bool = False) -> str:
    """The table in the terminal (aligned) or as Markdown; ratios in a second block."""
    head = ["controller", *(h for _, h, _ in COLUMNS)]
    body = [[row["controller"], *(format(row[k], f) for k, _, f in COLUMNS)] for row in rows]
    ratio_head = ["controller", *(f"{h} / {baseline}" for k, h, _ in COLUMNS if k in RATIO_KEYS)]
    ratio_body = [[row["controller"], *(f"{row[f'ratio_{k}']:.3f}" for k in RATIO_KEYS)] for row in rows]
    return _grid(head, body, markdown) + "\n\n" + _grid(ratio_head, ratio_body, markdown)


def _grid(head: list[str], body: list[list[str]], markdown: bool) -> str:
    if markdown:

        def cells(values: list[str]) -> str:
            return "| " + " | ".join(v.replace("|", "\\|") for v in values) + " |"

        lines = [cells(head), "|" + "|".join("---" for _ in head) + "|"]
        return "\n".join(lines + [cells(r) for r in body])
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join(fmt.format(*r) for r in [head, *body])


def table_csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


# ---------------------------------------------------------------- command line
def describe(run: BagRun) -> str:
    """Per-bag block: what was read and the indices."""
    lines = [
        f"{run.path}: {run.scenario.name} / {run.label} ({run.timing}), {run.run.t[-1]:.3f} s, "
        f"{len(run.run.t)} samples" + (" [TRUNCATED]" if run.truncated else "")
    ]
    lines += [f"  note: {n}" for n in run.notes]
    for key, value in run.indices.items():
        if key != "peak_abs_x2":
            lines.append(f"  {key:<28} {value:.6g}")
    lines.append(f"  faults: {len(run.faults) or 'none'} (from /diagnostics)")
    lines += [f"    {fault.line()}" for fault in run.faults]
    return "\n".join(lines)


def run_report(run: BagRun) -> dict[str, Any]:
    return {
        "scenario": run.scenario.name,
        "controller": run.controller,
        "timing": run.timing,
        "samples": len(run.run.t),
        "truncated": run.truncated,
        "notes": run.notes,
        "indices": run.indices,
        "faults": [fault.as_dict() for fault in run.faults],
    }
