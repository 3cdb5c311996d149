"""Real-time scheduling of the loop thread: what is applied, and a clear warning where the OS
refuses. Truth: the operating system itself (``os.sched_getscheduler`` of the thread, and the
refusal an unprivileged user gets), in subprocesses so that this process keeps its scheduling."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from egeso_smc_ros.nodes.realtime import RealtimeSettings

ROOT = Path(__file__).resolve().parents[1]
SCHEDULING = ROOT / "egeso_smc_ros" / "nodes" / "scheduling.py"
PROBE = (
    "from scheduling import RealtimeSettings, apply_to_this_thread, current_scheduling\n"
    "for w in apply_to_this_thread(RealtimeSettings(40, (0,), True)): print('WARN', w)\n"
    "print('NOW', current_scheduling(), sorted(__import__('os').sched_getaffinity(0)))\n"
)


def run_probe(prefix: list[str]) -> list[str]:
    """The probe in a fresh interpreter on a world-readable copy of the (standard-library only)
    scheduling module, so that an unprivileged user can run it wherever the checkout lies."""
    folder = Path(tempfile.mkdtemp(prefix="egeso_sched_"))
    try:
        shutil.copy(SCHEDULING, folder / "scheduling.py")
        folder.chmod(0o755)
        (folder / "scheduling.py").chmod(0o644)
        python = getattr(sys, "_base_executable", sys.executable)
        run = subprocess.run(
            [*prefix, python, "-c", f"import sys; sys.path.insert(0, {str(folder)!r})\n" + PROBE],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=folder,
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    assert run.returncode == 0, run.stderr
    return run.stdout.splitlines()


def test_combine_takes_the_highest_priority_every_cpu_and_any_lock() -> None:
    combined = RealtimeSettings.combine(
        [RealtimeSettings(10, (1,), False), RealtimeSettings(50, (0, 1), True), RealtimeSettings()]
    )
    assert combined == RealtimeSettings(50, (0, 1), True)
    assert RealtimeSettings.combine([]) == RealtimeSettings()


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or an rtprio limit here")
def test_priority_affinity_and_lock_are_applied_where_permitted() -> None:
    lines = run_probe([])
    assert lines == ["NOW SCHED_FIFO 40 [0]"], lines


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("setpriv") is None, reason="needs root to drop to nobody"
)
def test_refusal_is_one_clear_warning_each_and_normal_scheduling() -> None:
    """As an unprivileged user (no CAP_SYS_NICE, rtprio and memlock limits as set): the refused
    steps are named with what continues and what to change; the thread stays SCHED_OTHER."""
    lines = run_probe(["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", "--inh-caps=-all"])
    warnings = [line for line in lines if line.startswith("WARN")]
    assert any(
        "SCHED_FIFO priority 40 refused" in w and "normal scheduling" in w and "limits.conf" in w
        for w in warnings
    ), lines
    assert lines[-1].startswith("NOW SCHED_OTHER 0"), lines
