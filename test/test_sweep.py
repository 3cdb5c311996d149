"""The robustness sweep (``python -m egeso_smc_ros.sweep``): rows, resumption, executors, bad input.

Truth used here
---------------
* The single-run engine :func:`~egeso_smc_ros.core.simulation.simulate` of a member's own loop:
  the nominal design (``Scenario.build_loop``) closed around the member's perturbed plant
  (``Uncertainty.plant(draw(i))``), its disturbance scaled and, in sampled mode, its encoder
  and delay (``member_loop``, ``member_sensor``), with the member's sample time; its
  ``summary`` gives the indices a row must hold (to 1e-12 of their size, as the batch engine
  is held to it), and its ``diverged_at`` the divergence time.
* ``Uncertainty.draw(i).row()``: the parameters a row must hold.
* A serial run in this process, for the local Dask cluster and for a resumed run: the same rows,
  to the bit.
"""

from __future__ import annotations

import copy
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from egeso_smc_ros import sweep
from egeso_smc_ros.core.batch import BATCH_INDEX_NAMES, member_loop, member_sensor
from egeso_smc_ros.core.linear_loop import linear_loop
from egeso_smc_ros.core.metrics import settled
from egeso_smc_ros.core.plant import preset
from egeso_smc_ros.core.scenario import find_scenario, load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, simulate
from egeso_smc_ros.runs import sweep as sw
from egeso_smc_ros.runs import sweep_executor
from egeso_smc_ros.runs.sweep_executor import default_out

pq = pytest.importorskip("pyarrow.parquet")

RTOL = 1e-12
BASE = yaml.safe_load(find_scenario("slfm_robustness").read_text())


def _scenario(tmp_path: Path, name: str = "s", **changes: Any) -> Path:
    """slfm_robustness with top-level fields replaced (None removes one), written to a file."""
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    data["name"] = name
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _rows(out: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(out / "runs.parquet")
    return {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}


def _same_rows(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert list(a) == list(b)
    for name in a:
        if a[name].dtype.kind == "f":
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)  # NaN == NaN here
        else:
            assert (a[name] == b[name]).all(), name


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = sweep.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _truth(path: Path, key: str, member: int, horizon: float) -> tuple[dict[str, float], float | None]:
    """Member ``member``'s indices and divergence time by the single-run engine; ``settled``
    (metrics.settled of the run) and the linear loop's decay rate on its plant (its own poles)
    among the indices."""
    sc = load_scenario(path)
    u = sc.uncertainty
    assert u is not None
    draw = u.draw(member)
    nominal = sc.build_loop(key)
    loop = ClosedLoop(
        u.plant(draw), nominal.observer, nominal.controller, nominal.setpoint, nominal.disturbance,
        nominal.x0, nominal.x_hat0,
    )  # fmt: skip
    sensor = member_sensor(draw.encoder_counts, draw.delay_samples) if sc.mode == "sampled" else None
    res = simulate(
        member_loop(loop, draw.disturbance_scale), horizon, draw.sample_time, sc.mode, sensor=sensor
    )
    lin = linear_loop(nominal)
    if sc.mode == "sampled":
        poles = lin.poles(loop.plant, draw.sample_time, draw.delay_samples)
        rate = float(np.log(np.max(np.abs(poles))) / draw.sample_time)
    else:
        rate = float(np.max(lin.poles(loop.plant).real))
    census = {"linear_decay_rate": rate, "linear_stable": float(rate < 0)}
    if res.diverged_at is not None:
        return {**res.indices(), **census, "settled": 0.0}, res.diverged_at
    want = res.summary(sc.transient_end)
    want["peak_abs_alpha"] = want.pop("peak_abs_x2")
    return {**want, **census, "settled": float(settled(res.t, res.y, res.r, sc.transient_end))}, None


def _check_member(rows: dict[str, np.ndarray], path: Path, key: str, member: int, horizon: float) -> None:
    sc = load_scenario(path)
    assert sc.uncertainty is not None
    (at,) = np.flatnonzero((rows["controller"] == key) & (rows["member"] == member))
    for name, value in sc.uncertainty.draw(member).row().items():
        assert rows[name][at] == value, name
    want, diverged_at = _truth(path, key, member, horizon)
    assert bool(rows["diverged"][at]) == (diverged_at is not None)
    if diverged_at is not None:
        assert rows["diverged_at"][at] == diverged_at
    else:
        assert np.isnan(rows["diverged_at"][at])
    for name, value in want.items():
        got = float(rows[name][at])
        if np.isnan(value):
            assert np.isnan(got), (key, member, name, got)
            continue
        assert abs(got - value) <= RTOL * max(abs(value), 1e-300), (key, member, name, got, value)
    assert set(want) <= {*BATCH_INDEX_NAMES, "settled", "linear_stable", "linear_decay_rate"}


# --- rows ------------------------------------------------------------------------------------------


def test_rows_equal_the_single_runs_of_their_members(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Continuous slfm_robustness (Ks, Rm, Kt, Km ±20 %): three members of two controllers,
    two chunks each; then the summary files and figures."""
    out = tmp_path / "out"
    path = find_scenario("slfm_robustness")
    code, text, err = _run(
        capsys, str(path), "--controllers", "proposed,gesobc", "--samples", "6", "--horizon", "0.6",
        "--chunk-size", "4", "--no-cluster", "--out", str(out), "--plots",
    )  # fmt: skip
    assert code == 0, err
    # First the executor chosen (and why), then what robustness means here.
    described = load_scenario(path).uncertainty.with_overrides(samples=6).describe()  # type: ignore[union-attr]
    assert text.splitlines()[:2] == ["sweep: computing in this process (asked)", described]
    rows = _rows(out)
    assert len(rows["member"]) == 12
    assert list(rows["controller"]) == ["proposed"] * 6 + ["gesobc"] * 6
    assert list(rows["member"]) == list(range(6)) * 2
    for key in ("proposed", "gesobc"):
        for member in (0, 4, 5):
            _check_member(rows, path, key, member, 0.6)
    # CSV: the same rows.
    csv = np.genfromtxt(out / "runs.csv", delimiter=",", names=True, dtype=None, encoding=None)
    np.testing.assert_allclose(csv["IAE"], rows["IAE"], rtol=1e-15)
    # Summary: fraction stable and quantiles of the rows.
    summary = sw.summarize(out, sw.plan(["proposed", "gesobc"], 6, 4), ["proposed", "gesobc"])
    for key in ("proposed", "gesobc"):
        mine = (rows["controller"] == key) & ~rows["diverged"]
        assert summary[key]["fraction_stable"] == mine.sum() / 6
        assert summary[key]["fraction_settled"] == (mine & rows["settled"]).sum() / 6
        assert (
            summary[key]["fraction_linear_stable"] == rows["linear_stable"][rows["controller"] == key].mean()
        )
        for q, p in sw.QUANTILES.items():
            assert summary[key]["indices"]["IAE"][q] == np.percentile(rows["IAE"][mine], p)
    js = yaml.safe_load((out / "summary.json").read_text())
    assert js["controllers"]["gesobc"]["members"] == 6
    assert "| GESOBC |" in (out / "summary.md").read_text()
    for name in ("index_distributions.png", "stability_map_Ks_Rm.png"):
        assert (out / "figures" / name).stat().st_size > 10_000


def test_sampled_rows_with_sample_times_encoders_and_disturbance_scales(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Sampled mode: two sample times (two batch groups in one chunk, rows back in member
    order), encoder resolution, delay and disturbance scale drawn per member."""
    path = _scenario(
        tmp_path,
        mode="sampled",
        horizon=0.6,
        disturbance={"type": "pulse", "start": 0.3, "stop": 0.4, "amplitude": 0.157},
        transient_end=0.3,
        uncertainty={
            "samples": 6,
            "seed": 3,
            "constants": {"Ks": {"uniform_pct": 20}},
            "sample_time": {"values": [0.001, 0.002]},
            "encoder_counts": {"values": [0, 4096]},
            "delay_samples": {"values": [0, 1]},
            "disturbance_scale": {"uniform": [0.5, 2.0]},
        },
    )
    out = tmp_path / "out"
    code, _, err = _run(capsys, str(path), "--controllers", "egesobc", "--no-cluster", "--out", str(out))
    assert code == 0, err
    rows = _rows(out)
    assert len(set(rows["sample_time"])) == 2
    for member in range(6):
        _check_member(rows, path, "egesobc", member, 0.6)


def test_a_member_that_diverges_is_a_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A grid on A[2,2] (theta' damping): +60 makes the plant unstable beyond what the nominal
    GESOBC can hold without saturation; that member is a row with diverged = True at the single
    run's time, the sweep succeeds."""
    a22 = float(preset("slfm").A[2, 2])
    plant = {"preset": "slfm"}  # no saturation
    path = _scenario(
        tmp_path,
        plant=plant,
        horizon=2.0,
        uncertainty={"matrices": {"A[2,2]": {"grid": [a22, a22 + 60.0]}}},
    )
    out = tmp_path / "out"
    code, text, err = _run(capsys, str(path), "--controllers", "gesobc", "--no-cluster", "--out", str(out))
    assert code == 0, err
    rows = _rows(out)
    assert list(rows["diverged"]) == [False, True]
    assert rows["A[2,2]"][1] == a22 + 60.0
    for member in (0, 1):
        _check_member(rows, path, "gesobc", member, 2.0)
    assert "50.0 %" in text


# --- executors and resumption --------------------------------------------------------------------


def test_the_default_is_a_pool_of_forked_processes_with_the_serial_rows_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """On one machine a local Dask cluster was measured slower than one process, and a pool of
    processes forked from this one faster (issue 22, bench/bench_sweep_default.py): the default
    starts no cluster, uses one process a core, says which way it chose, and gives the rows of
    the chunks run one after the other in this process."""

    def no_cluster(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("the default started a Dask cluster")

    monkeypatch.setattr(sweep_executor, "DaskExecutor", no_cluster)
    monkeypatch.setattr(sweep_executor, "cores", lambda: 2)  # as on this 2-core machine
    args = ["slfm_robustness", "--controllers", "gesobc", "--samples", "8", "--horizon", "0.2"]
    args += ["--chunk-size", "2"]
    code, text, err = _run(capsys, *args, "--out", str(tmp_path / "default"))
    assert code == 0, err
    first = text.splitlines()[0]
    assert first.startswith("sweep: computing in a pool of 2 processes of this machine (the default"), first
    assert "--workers 0" in first and "--workers N" in first and "--cluster ADDRESS" in first
    assert "computing 4 in a pool of 2 processes" in text
    code, text, err = _run(capsys, *args, "--workers", "0", "--out", str(tmp_path / "serial"))
    assert code == 0, err
    assert text.splitlines()[0] == "sweep: computing in this process (asked)"
    _same_rows(_rows(tmp_path / "default"), _rows(tmp_path / "serial"))


@pytest.mark.timeout(180)
def test_a_local_cluster_of_two_workers_gives_the_serial_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("distributed")
    args = ["slfm_robustness", "--controllers", "gesobc,lesosmc", "--samples", "12", "--horizon", "0.5"]
    args += ["--chunk-size", "4"]
    code, _, err = _run(capsys, *args, "--workers", "0", "--out", str(tmp_path / "serial"))
    assert code == 0, err
    code, text, err = _run(capsys, *args, "--workers", "2", "--out", str(tmp_path / "dask"))
    assert code == 0, err
    assert "local Dask cluster of 2 worker processes" in text
    _same_rows(_rows(tmp_path / "serial"), _rows(tmp_path / "dask"))
    # An existing scheduler given by its address (here one of this machine's, 2 workers).
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        code, text, err = _run(capsys, *args, "--cluster", address, "--out", str(tmp_path / "remote"))
    assert code == 0, err
    assert f"the Dask scheduler {address} (2 worker threads)" in text
    _same_rows(_rows(tmp_path / "serial"), _rows(tmp_path / "remote"))


def test_a_rerun_computes_only_the_missing_chunks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["slfm_robustness", "--controllers", "egesobc,proposed", "--samples", "10", "--horizon", "0.4"]
    args += ["--chunk-size", "3", "--no-cluster"]
    fresh = tmp_path / "fresh"
    assert _run(capsys, *args, "--out", str(fresh))[0] == 0
    out = tmp_path / "out"
    # Interrupted after 3 of the 8 chunks (as a lost client would leave it): no merged table.
    code, text, _ = _run(capsys, *args, "--out", str(out), "--max-chunks", "3")
    assert code == 0 and "3 chunk(s), 5 to go" in text
    assert not (out / "runs.parquet").exists()
    first = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "chunks").glob("*.parquet")}
    assert len(first) == 3
    code, text, _ = _run(capsys, *args, "--out", str(out))
    assert code == 0 and "3 on disk, computing 5" in text
    for p in (out / "chunks").glob("*.parquet"):
        if p.name in first:
            assert (p.stat().st_ino, p.stat().st_mtime_ns) == first[p.name], p.name
    _same_rows(_rows(fresh), _rows(out))
    # A chunk file lost: only it is computed again.
    lost = sorted((out / "chunks").glob("proposed_*.parquet"))[1]
    lost.unlink()
    code, text, _ = _run(capsys, *args, "--out", str(out))
    assert code == 0 and "7 on disk, computing 1" in text
    _same_rows(_rows(fresh), _rows(out))
    # Other arguments into the same folder: refused, naming what differs.
    code, _, err = _run(capsys, *args, "--out", str(out), "--seed", "5")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "seed 0 there, 5 now" in err


def test_the_default_folder_depends_on_the_arguments() -> None:
    job = sw.job_from_scenario("slfm_robustness", samples=10)
    m = sw.manifest_of(job, sw.prepare(job))
    assert default_out(m) == default_out(dict(m))
    assert default_out(m) != default_out({**m, "seed": 1})


# --- bad input ---------------------------------------------------------------------------------------


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    code, _, err = _run(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("sweep: ")
    return lines[0]


def test_bad_inputs_are_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = ["--no-cluster", "--out", str(tmp_path / "out")]
    unknown = _scenario(
        tmp_path, "unknown", uncertainty={"samples": 5, "constants": {"Kx": {"uniform_pct": 5}}}
    )
    line = _one_line_exit_2(capsys, str(unknown), *out)
    assert "uncertainty.constants" in line and "'Kx'" in line
    controllers = copy.deepcopy(BASE["controllers"])
    controllers["gesobc"]["state_feedback"] = {"gain": [0.0, 0.0, 0.0, 0.0]}  # A + Bu Kx not Hurwitz
    design = _scenario(tmp_path, "design", controllers=controllers)
    line = _one_line_exit_2(capsys, str(design), *out)
    assert "controllers.gesobc.state_feedback" in line
    normal = _scenario(
        tmp_path, "normal", uncertainty={"samples": 200, "constants": {"Ks": {"normal": {"sd_pct": 80}}}}
    )
    line = _one_line_exit_2(capsys, str(normal), *out)
    assert "uncertainty.constants.Ks: member" in line and "not physical" in line
    wide = _scenario(tmp_path, "wide", uncertainty={"samples": 5, "constants": {"Ks": {"uniform_pct": 120}}})
    assert "uncertainty.constants.Ks" in _one_line_exit_2(capsys, str(wide), *out)
    assert "uncertainty: missing" in _one_line_exit_2(capsys, "slfm", *out)
    assert "unknown controller 'pid'" in _one_line_exit_2(
        capsys, "slfm_robustness", "--controllers", "pid", *out
    )
    assert "--map" in _one_line_exit_2(capsys, "slfm_robustness", "--map", "Ks,Jl", *out)
    encoder = _scenario(tmp_path, "encoder", uncertainty={"encoder_counts": {"grid": [0, 1024]}})
    assert "uncertainty.encoder_counts" in _one_line_exit_2(capsys, str(encoder), *out)
    assert "scenario" in _one_line_exit_2(capsys, "no_such_scenario", *out)
    assert not (tmp_path / "out").exists()  # nothing ran


# --- progress and tuning -------------------------------------------------------------------------------


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_progress_line_counts_chunks_and_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    stream = _Terminal()
    bar = sw.ChunkProgress(4, 400, stream=stream)
    assert bar.enabled
    bar.update(100)
    bar.update(100)
    assert "2/4 chunks  200/400 runs   50 %" in stream.getvalue()
    bar.close()
    assert stream.getvalue().endswith("\r")
    assert not sw.ChunkProgress(1, 1, stream=io.StringIO()).enabled  # a pipe: silent


def test_tuning_prints_a_spec_that_loads(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("optuna")
    code, text, err = _run(
        capsys, "slfm_robustness", "--controllers", "proposed", "--samples", "4", "--horizon", "0.5",
        "--no-cluster", "--out", str(tmp_path / "out"), "--tune", "proposed", "--tune-trials", "3",
        "--tune-samples", "4",
    )  # fmt: skip
    assert code == 0, err
    assert "tune proposed: nominal design over 4 members" in text
    if "best gains" in text:
        snippet = yaml.safe_load(text.split("Paste into the scenario (replaces the controller's entry):")[1])
        spec = snippet["controllers"]["proposed"]
        data = copy.deepcopy(BASE)
        data["controllers"]["proposed"] = spec
        path = tmp_path / "tuned.yaml"
        path.write_text(yaml.safe_dump(data))
        load_scenario(path).build_loop("proposed")
        assert set(spec) == set(BASE["controllers"]["proposed"])


# --- lost workers and a lost client (slow: real processes, killed) ---------------------------------


def _sweep_process(args: list[str]) -> subprocess.Popen[str]:
    env = {**os.environ, "CI": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "egeso_smc_ros.sweep", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )


def _wait_for_chunks(folder: Path, at_least: int, proc: subprocess.Popen[str], limit: float = 120.0) -> int:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline and proc.poll() is None:
        found = len(list((folder / "chunks").glob("*.parquet"))) if (folder / "chunks").is_dir() else 0
        if found >= at_least:
            return found
        time.sleep(0.01)
    raise AssertionError(f"no {at_least} chunks in {folder} (exit {proc.poll()})")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_killed_worker_or_client_loses_no_finished_chunk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A worker process killed mid-sweep: Dask runs its chunks again elsewhere, the sweep ends
    with the serial rows. The whole command killed mid-sweep (SIGKILL): the chunks it wrote
    stay, the rerun computes only the others and gives the serial rows."""
    psutil = pytest.importorskip("psutil")
    args = ["slfm_robustness", "--controllers", "gesobc,proposed", "--samples", "48", "--horizon", "6"]
    args += ["--chunk-size", "4"]
    total = 24
    assert _run(capsys, *args, "--no-cluster", "--out", str(tmp_path / "serial"))[0] == 0
    serial = _rows(tmp_path / "serial")

    out = tmp_path / "worker"
    proc = _sweep_process([*args, "--workers", "2", "--out", str(out)])
    try:
        assert _wait_for_chunks(out, 2, proc) < total
        workers = [
            p
            for p in psutil.Process(proc.pid).children(recursive=True)
            if "spawn" in " ".join(p.cmdline()) and "resource_tracker" not in " ".join(p.cmdline())
        ]
        assert workers, "no worker process found"
        workers[0].kill()
        assert proc.poll() is None  # killed mid-sweep
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    _same_rows(serial, _rows(out))

    out = tmp_path / "client"
    proc = _sweep_process([*args, "--workers", "2", "--out", str(out)])
    try:
        found = _wait_for_chunks(out, 3, proc)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    on_disk = len(list((out / "chunks").glob("*.parquet")))
    assert found <= on_disk < total and not (out / "runs.parquet").exists()
    code, text, err = _run(capsys, *args, "--workers", "0", "--out", str(out))
    assert code == 0, err
    assert f"{on_disk} on disk, computing {total - on_disk}" in text
    _same_rows(serial, _rows(out))
