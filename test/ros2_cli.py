"""The upstream ``ros2`` command line for the tests marked ``cli``: found, built on, and run.

Where it comes from, in this order:

1. the kit of ``../shared/ros2cli`` built into ``.ros2cli`` at the repository root (``bash
   ../shared/ros2cli/build.sh .ros2cli``; ``EGESO_ROS2CLI=DIR`` names another folder);
2. a ``ros2`` already on PATH (an apt ROS 2 sourced in the shell that runs pytest).

The package is built with colcon (``--symlink-install``) into a folder of the test session, so
that ``ros2 run`` and ``ros2 launch`` find it as a user's workspace does, and the repository
stays clean (no build/, install/, log/). Neither there: the ``cli`` tests skip and say why;
``EGESO_REQUIRE_CLI=1`` (CI) turns that skip into a failure.

The kit is a venv of its own: its environment is taken from a clean shell that sources its
``env.sh`` (never mixed with the project's ``.venv``); only the DDS domain of the running test
(``ROS_DOMAIN_ID``, localhost discovery) is passed on at each command.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from ros_harness import FAKE_DRIVER, ROOT, Processes

#: Graph queries without the daemon (it listed nodes of ended processes, and outlives a test).
QUERY = ("--no-daemon", "--spin-time", "5")
PACKAGE = "egeso_smc_ros"
DOMAIN_VARS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")


def _unavailable(reason: str) -> None:
    if os.environ.get("EGESO_REQUIRE_CLI") == "1":
        pytest.fail(f"EGESO_REQUIRE_CLI=1 but the ros2 command line cannot run: {reason}")
    pytest.skip(reason)


def _sourced(script: str, base: dict[str, str]) -> dict[str, str]:
    """The environment after ``script`` (shell source lines) in bash, from ``base``."""
    done = subprocess.run(
        ["bash", "-c", f"set +u; {script} >/dev/null 2>&1 || exit 3; env -0"],
        capture_output=True,
        env=base,
        cwd=ROOT,
        timeout=120,
    )
    if done.returncode != 0:
        raise RuntimeError(f"bash: `{script}` failed (status {done.returncode})")
    pairs = (item.split("=", 1) for item in done.stdout.decode().split("\0") if "=" in item)
    return dict(pairs)


def base_environment() -> tuple[dict[str, str], str]:
    """The environment to build on (the kit's, or the caller's with a ros2 on PATH) and what it is."""
    kit = Path(os.environ.get("EGESO_ROS2CLI", ROOT / ".ros2cli"))
    if (kit / "env.sh").is_file():
        clean = {k: os.environ[k] for k in ("HOME", "USER", "LANG", "TMPDIR") if k in os.environ}
        clean["PATH"] = "/usr/local/bin:/usr/bin:/bin"
        return _sourced(f". '{kit}/env.sh'", clean), f"the kit in {kit}"
    if shutil.which("ros2") and shutil.which("colcon"):
        return dict(os.environ), f"the system's {shutil.which('ros2')}"
    if shutil.which("ros2"):
        _unavailable("a ros2 is on PATH but no colcon to build the package for it")
    _unavailable(
        "no ros2 command line: neither the kit (bash ../shared/ros2cli/build.sh .ros2cli) nor a "
        "sourced ROS 2 (. /opt/ros/jazzy/setup.bash)"
    )
    raise AssertionError("unreachable")


class Ros2Cli:
    """The ``ros2`` command in an environment where the package is a colcon install.

    Parameters
    ----------
    folder
        Where colcon builds (``build/``, ``install/``, ``log/``).
    """

    def __init__(self, folder: Path) -> None:
        base, self.origin = base_environment()
        folder.mkdir(parents=True, exist_ok=True)
        build = subprocess.run(
            [
                *("colcon", "--log-base", str(folder / "log"), "build", "--symlink-install"),
                *("--base-paths", str(ROOT), "--build-base", str(folder / "build")),
                *("--install-base", str(folder / "install"), "--packages-select", PACKAGE),
            ],
            capture_output=True,
            text=True,
            env=base,
            cwd=folder,
            timeout=600,
        )
        if build.returncode != 0:
            output = build.stdout[-3000:] + build.stderr[-3000:]
            raise RuntimeError(f"colcon build failed ({self.origin}):\n{output}")
        self.env = _sourced(f". '{folder}/install/local_setup.bash'", base)
        self.env.update(
            ROS_LOG_DIR=str(folder / "ros_log"),
            RCUTILS_COLORIZED_OUTPUT="0",
            RCUTILS_LOGGING_BUFFERED_STREAM="0",
            PYTHONUNBUFFERED="1",
        )
        self.python = shutil.which("python3", path=self.env["PATH"]) or "python3"

    def environment(self) -> dict[str, str]:
        """Its environment, in the DDS domain of the running test."""
        env = dict(self.env)
        env.update({k: os.environ[k] for k in DOMAIN_VARS if k in os.environ})
        return env

    def run(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        """``ros2 ARGS`` to its end (``timeout`` s at most: ``ros2 service call`` waits forever
        for a missing service)."""
        return subprocess.run(
            ["ros2", *args], capture_output=True, text=True, env=self.environment(), cwd=ROOT, timeout=timeout
        )

    def start(self, *args: str, log: Path) -> subprocess.Popen[bytes]:
        """``ros2 ARGS`` in the background, in a process group of its own (as a terminal starts
        it: SIGINT to the group is Ctrl-C)."""
        with open(log, "wb") as out:
            return subprocess.Popen(
                ["ros2", *args],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=self.environment(),
                cwd=ROOT,
                start_new_session=True,
            )


def while_spinning(proc: subprocess.Popen[Any], spin: Callable[[float], None], timeout: float) -> int:
    """Wait for ``proc`` while ``spin(seconds)`` keeps a probe's executor turning; its status."""
    end = time.monotonic() + timeout
    while proc.poll() is None:
        if time.monotonic() > end:
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f"{proc.args} did not end within {timeout} s")
        spin(0.02)
    return proc.returncode


class Ros2Processes(Processes):
    """:class:`Processes` started as a user starts them: ``ros2 run egeso_smc_ros NODE`` (the
    fake driver with the kit's Python), each in a process group of its own; SIGINT and SIGKILL go
    to the group, as Ctrl-C does."""

    new_session = True

    def __init__(self, folder: Path, cli: Ros2Cli) -> None:
        super().__init__(folder)
        self.env = cli.environment()
        self.cli = cli

    def start_node(
        self, node: str, ros_args: Sequence[str] = (), name: str | None = None
    ) -> subprocess.Popen[bytes]:
        if node == "fake_driver":
            command = [self.cli.python, str(FAKE_DRIVER)]
        else:
            command = ["ros2", "run", PACKAGE, node]
        return self.start(name or node, [*command, "--ros-args", *ros_args])

    def signal_process(self, proc: subprocess.Popen[Any], sig: int) -> None:
        """``sig`` to the process's group, whether its leader (``ros2 run``) still runs or not."""
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass  # the group is gone
