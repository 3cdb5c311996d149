"""A stop that ends the process in time even when the main thread is stuck in C holding the GIL
(the Fast DDS teardown deadlock the soak test met): :mod:`egeso_smc_ros.nodes.exit_timer` and
the runner's :class:`StopRequest`. Truth: the operating system (exit status, the process gone
long before its 30 s hang would end)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

HANG = 30  # s: the stuck call; a process still there after HANG / 3 was not stopped by its guard

STUCK_IN_C = """
import ctypes, sys, time
{setup}
ctypes.PyDLL(None).sleep({hang})  # libc sleep called without releasing the GIL
"""


def run(setup: str, hang: str = "sleep") -> tuple[int, float, str]:
    body = STUCK_IN_C if hang == "c" else "import sys, time\n{setup}\ntime.sleep({hang})\n"
    code = body.format(setup=setup, hang=HANG)
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG / 3)
    return done.returncode, time.monotonic() - start, done.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX timers of glibc")
@pytest.mark.parametrize("code", [0, 3])
def test_the_exit_timer_ends_a_process_whose_gil_is_held(code: int) -> None:
    setup = f"from egeso_smc_ros.nodes.exit_timer import arm_exit_timer\nassert arm_exit_timer(0.3, {code})"
    status, elapsed, err = run(setup, hang="c")
    assert status == code, err
    assert 0.3 <= elapsed < HANG / 3


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX timers of glibc")
def test_a_stop_request_ends_the_process_past_its_budget_with_the_gil_held() -> None:
    setup = (
        "from egeso_smc_ros.nodes.runner import StopRequest\n"
        "stop = StopRequest(0.3)\nstop.exit_code = 0\nstop.request()"
    )
    status, elapsed, err = run(setup, hang="c")
    assert status == 0, err
    assert elapsed < HANG / 3


def test_the_python_guard_says_why_it_ends_a_slow_stop() -> None:
    setup = "from egeso_smc_ros.nodes.runner import StopRequest\nstop = StopRequest(0.3)\nstop.request()"
    status, elapsed, err = run(setup)
    assert status == 0
    assert elapsed < HANG / 3
    assert "stopping took over 0.3 s" in err
