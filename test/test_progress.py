"""runs/progress.py and the progress line of bringup: on a terminal only.

Truths: the arithmetic of the line (share of the horizon, samples per second of wall time), the
stream's own ``isatty``, and a real pseudo-terminal for the command line.
"""

from __future__ import annotations

import io
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from egeso_smc_ros.runs.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_line_shows_sim_time_share_and_samples_per_second() -> None:
    out = io.StringIO()
    progress = Progress(14.0, "slfm/proposed", stream=out, enabled=True)
    progress.update(0.0, 0, wall=10.0)
    progress.update(7.0, 2000, wall=11.0)
    line = out.getvalue().split("\r")[-1]
    assert line.strip() == "slfm/proposed  sim 7.0 / 14.0 s   50 %  2000 samples/s"
    progress.close()
    assert out.getvalue().endswith("\r") and out.getvalue().split("\r")[-2].strip() == ""


def test_silent_unless_a_terminal_outside_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    for stream, expect in ((io.StringIO(), ""), (Terminal(), "sim 1.0 / 2.0 s")):
        Progress(2.0, stream=stream).update(1.0, 10)
        assert expect in stream.getvalue() and (expect or stream.getvalue() == "")
    monkeypatch.setenv("CI", "true")
    stream = Terminal()
    Progress(2.0, stream=stream).update(1.0, 10)
    assert stream.getvalue() == ""


def run_in_pty(args: list[str], timeout: float = 120.0) -> tuple[int, str]:
    """Run ``args`` with a pseudo-terminal as stdout and stderr; (exit code, what it wrote)."""
    leader, follower = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    proc = subprocess.Popen(args, stdout=follower, stderr=follower, stdin=subprocess.DEVNULL, env=env)
    os.close(follower)
    chunks = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([leader], [], [], 0.5)
        if ready:
            try:
                data = os.read(leader, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    os.close(leader)
    return proc.wait(timeout=30), b"".join(chunks).decode(errors="replace")


@pytest.mark.slow
@pytest.mark.ros
def test_bringup_shows_progress_on_a_terminal_and_not_with_json(ros_domain: int, tmp_path: Path) -> None:
    base = [sys.executable, "-m", "egeso_smc_ros.bringup", "--no-bag", "--duration", "6"]
    code, shown = run_in_pty(base)
    assert code == 0, shown[-2000:]
    assert "slfm/proposed  sim " in shown and "/ 6.0 s" in shown, shown[-2000:]
    code, quiet = run_in_pty([*base, "--json", str(tmp_path / "run.json")])
    assert code == 0, quiet[-2000:]
    assert " sim " not in quiet and (tmp_path / "run.json").is_file(), quiet[-2000:]
