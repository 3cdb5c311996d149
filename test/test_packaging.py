"""The ``ros2 run`` path: colcon installs every console script under lib/egeso_smc_ros/.

``ros2 run PKG EXE`` resolves ``get_package_prefix(PKG)`` through the ament index and runs
``PREFIX/lib/PKG/EXE``. ros2cli is not available here, so this test does the same two steps
by hand on a fresh ``colcon build`` into a temporary folder.
"""

from __future__ import annotations

import configparser
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def console_scripts() -> list[str]:
    """Executable names declared in setup.py's console_scripts."""
    text = (ROOT / "setup.py").read_text()
    block = text[text.index('"console_scripts"') :]
    block = block[: block.index("]")]
    return re.findall(r'"([a-z_]+) = egeso_smc_ros', block)


def test_setup_cfg_installs_scripts_where_ros2_run_looks() -> None:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/egeso_smc_ros"
    assert cfg["install"]["install_scripts"] == "$base/lib/egeso_smc_ros"
    assert (ROOT / "resource" / "egeso_smc_ros").is_file()


def test_package_xml_declares_dependencies() -> None:
    xml = (ROOT / "package.xml").read_text()
    assert '<package format="3">' in xml
    for dep in (
        "rclpy",
        "std_msgs",
        "sensor_msgs",
        "diagnostic_msgs",
        "rosgraph_msgs",
        "python3-numpy",
        "python3-scipy",
    ):
        assert f"<exec_depend>{dep}</exec_depend>" in xml, dep
    assert "<test_depend>python3-pytest</test_depend>" in xml
    assert "<build_type>ament_python</build_type>" in xml


@pytest.mark.slow
def test_colcon_build_installs_every_executable(tmp_path: Path) -> None:
    # The venv's colcon when its bin/ is not on PATH (pytest run by the venv's python directly).
    beside_python = Path(sys.executable).parent / "colcon"
    colcon = shutil.which("colcon") or (str(beside_python) if beside_python.is_file() else None)
    if colcon is None:
        pytest.fail("colcon is not installed (scripts/setup_venv.sh installs it)")
    # Build from a copy so that the build never writes into the source tree.
    src = tmp_path / "src" / "egeso_smc_ros"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(".venv", ".ros2cli", ".git", "build", "install", "log", "out"),
    )
    build = subprocess.run(
        [
            colcon,
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(tmp_path / "src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = tmp_path / "install" / "egeso_smc_ros"
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = f"{prefix}:{env.get('AMENT_PREFIX_PATH', '')}"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env["PYTHONPATH"] = f"{site}:{env.get('PYTHONPATH', '')}"
    # What ros2 run does: the ament index gives the prefix, the executable is under lib/PKG/.
    lookup = subprocess.run(
        [
            sys.executable,
            "-c",
            "from ament_index_python.packages import get_package_prefix as g; print(g('egeso_smc_ros'))",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert lookup.returncode == 0, lookup.stderr
    found = Path(lookup.stdout.strip())
    assert found == prefix
    names = console_scripts()
    assert "reproduce" in names
    for name in names:
        exe = found / "lib" / "egeso_smc_ros" / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing or not executable"
        run = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, f"{name} --help failed: {run.stderr}"
        assert "usage" in run.stdout.lower(), run.stdout
    # Installed data: scenarios and parameters are found from the install share folder.
    share = found / "share" / "egeso_smc_ros"
    assert (share / "package.xml").is_file()
    # The robot description, where a launch file's robot_state_publisher reads it.
    assert (share / "urdf" / "srv02_flexible_link.urdf").read_text() == (
        ROOT / "urdf" / "srv02_flexible_link.urdf"
    ).read_text()
    assert {p.stem for p in (share / "config" / "scenarios").glob("*.yaml")} >= {
        "example1",
        "example2",
        "slfm",
    }
    imported = subprocess.run(
        [sys.executable, "-c", "import egeso_smc_ros, sys; print(egeso_smc_ros.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert str(site) in imported.stdout, imported.stdout + imported.stderr
    # The installed command finds its scenario through the install prefix, not the source tree.
    out = tmp_path / "t1.json"
    run = subprocess.run(
        [
            str(found / "lib" / "egeso_smc_ros" / "reproduce"),
            "table1",
            "--controllers",
            "gesobc",
            "--json",
            str(out),
        ],
        env={**env, "EGESO_SCENARIO_PATH": ""},
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "GESOBC" in json.loads(out.read_text())["controllers"]


def test_importing_the_core_never_imports_rclpy() -> None:
    """Every module of egeso_smc_ros.core, imported in a fresh interpreter, leaves rclpy (and
    any ROS message package) out of sys.modules: the core runs without ROS."""
    code = (
        "import importlib, pkgutil, sys, egeso_smc_ros.core as core\n"
        "for m in pkgutil.iter_modules(core.__path__):\n"
        "    importlib.import_module(f'egeso_smc_ros.core.{m.name}')\n"
        "ros = ('rclpy', 'rosidl_runtime_py', 'sensor_msgs', 'std_msgs', 'builtin_interfaces')\n"
        "print(sorted(n for n in sys.modules if n.split('.')[0] in ros))\n"
        "print(len([n for n in sys.modules if n.startswith('egeso_smc_ros.core.')]))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    ros_modules, count = run.stdout.splitlines()
    assert ros_modules == "[]", ros_modules
    assert int(count) >= 15  # the core's modules were all imported
