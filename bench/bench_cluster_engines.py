"""Benchmark: Dask distributed against Ray as the engine that spreads a robustness sweep.

What is measured (both engines, side by side, on this machine)
---------------------------------------------------------------
- **install size**: megabytes a fresh venv's site-packages grows by when the engine is installed
  into it (the venv holds the project's numpy already, as ours does), and the number of
  distributions that adds; plus what it adds to *this* project's venv (the engine's dependency
  closure minus the closure of ``requirements.txt``, sizes from the installed files' records).
  ``--skip-install`` leaves the fresh-venv part out (it runs ``pip install`` into a temp dir).
- **import**: seconds to import the engine's client API in a fresh interpreter.
- **start-up**: a local cluster of 2 worker processes, from nothing until a task has run on each
  of the 2 workers (dask: ``LocalCluster(n_workers=2, threads_per_worker=1)`` + ``Client``; ray:
  ``ray.init(num_cpus=2)``); the resident memory of the driver and all its descendant
  processes (the cluster) then; and its shutdown.
- **per-task overhead**: 200 trivial tasks submitted at once and gathered (wall / 200), and 50
  trivial tasks one after the other (submit, wait: the round-trip latency).
- **scaling**: 4 tasks of about 1 s of numpy work each (small matrix-vector products in a Python
  loop, the shape of our closed-loop steps, single-threaded BLAS) on 1 worker and on 2 workers;
  speed-up = T(1) / T(2), ideal 2.

Each runtime figure comes from a fresh child process per engine and worker count; the table
shows the median and the range [min-max] of ``--repeats`` (default 3) repetitions, interleaved
between the engines (the speed-up is taken within each repetition).
Run it under ``nice -n 10``:

    nice -n 10 .venv/bin/python bench/bench_cluster_engines.py [--repeats 3] [--skip-install]

This machine has 2 cores and other work on it, so the scaling figure is an upper bound of what is
left after the machine's own load; compare the two engines, not the absolute speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
ENGINES = ("dask", "ray")
REQUIREMENT = {"dask": "dask[distributed]", "ray": "ray"}
DISTRIBUTION = {"dask": "distributed", "ray": "ray"}
TRIVIAL_TASKS = 200
SEQUENTIAL_TASKS = 50
WORK_TASKS = 4
RUNTIME_KEYS = (
    "import_s",
    "startup_s",
    "rss_mb",
    "shutdown_s",
    "batch_per_task_ms",
    "roundtrip_ms",
    "work_1_s",
    "work_2_s",
    "speedup",
)


# --- work functions (module level, so both engines can ship them by reference) -----------------


def noop(i: int) -> int:
    """A trivial task."""
    return i


def pid_after(seconds: float) -> int:
    """Sleep, then report the worker process."""
    time.sleep(seconds)
    return os.getpid()


def numpy_work(reps: int) -> float:
    """Small matrix-vector products in a Python loop (the shape of a closed-loop RK4 step)."""
    import numpy as np

    rng = np.random.default_rng(0)
    A = rng.normal(size=(10, 10)) * 0.01
    x = np.ones(10)
    for _ in range(reps):
        k1 = A @ x
        k2 = A @ (x + 0.5e-3 * k1)
        k3 = A @ (x + 0.5e-3 * k2)
        k4 = A @ (x + 1e-3 * k3)
        x = x + 1e-3 / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(x.sum())


def calibrate(target: float = 1.0) -> int:
    """Repetitions of :func:`numpy_work` that take about ``target`` seconds here."""
    reps = 2000
    while True:
        t0 = time.perf_counter()
        numpy_work(reps)
        dt = time.perf_counter() - t0
        if dt > 0.2:
            return max(1, round(reps * target / dt))
        reps *= 4


# --- child: one engine, one worker count ----------------------------------------------------------


class DaskRunner:
    def __init__(self, workers: int) -> None:
        from distributed import Client, LocalCluster

        self.cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        self.client = Client(self.cluster)

    def map(self, fn, args) -> list:  # type: ignore[no-untyped-def]
        return self.client.gather([self.client.submit(fn, a, pure=False) for a in args])

    def one(self, fn, arg):  # type: ignore[no-untyped-def]
        return self.client.submit(fn, arg, pure=False).result()

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


class RayRunner:
    def __init__(self, workers: int) -> None:
        import ray

        self.ray = ray
        ray.init(
            num_cpus=workers,
            include_dashboard=False,
            object_store_memory=100 * 1024 * 1024,
            logging_level="ERROR",
            log_to_driver=False,
        )
        self._remote: dict = {}

    def _fn(self, fn):  # type: ignore[no-untyped-def]
        if fn not in self._remote:
            self._remote[fn] = self.ray.remote(num_cpus=1)(fn)
        return self._remote[fn]

    def map(self, fn, args) -> list:  # type: ignore[no-untyped-def]
        remote = self._fn(fn)
        return self.ray.get([remote.remote(a) for a in args])

    def one(self, fn, arg):  # type: ignore[no-untyped-def]
        return self.ray.get(self._fn(fn).remote(arg))

    def close(self) -> None:
        self.ray.shutdown()


def cluster_rss_mb() -> float:
    """Resident memory of this process and all its descendants (the local cluster) [MB]."""
    import psutil  # comes with both engines

    me = psutil.Process()
    total = me.memory_info().rss
    for proc in me.children(recursive=True):
        try:
            total += proc.memory_info().rss
        except psutil.Error:
            pass
    return total / 1e6


def child(engine: str, workers: int, what: str, reps: int) -> dict:
    """Measure in this (fresh) process; returns the figures as a dict."""
    out: dict = {}
    t0 = time.perf_counter()
    if engine == "dask":
        import distributed  # noqa: F401

        runner_cls = DaskRunner
    else:
        import ray  # noqa: F401

        runner_cls = RayRunner
    out["import_s"] = time.perf_counter() - t0
    nap = 0.5
    t0 = time.perf_counter()
    runner = runner_cls(workers)
    pids = runner.map(pid_after, [nap] * workers)
    out["startup_s"] = time.perf_counter() - t0 - nap
    out["distinct_workers"] = len(set(pids))
    out["rss_mb"] = cluster_rss_mb()
    try:
        if what == "overhead":
            runner.map(noop, range(20))  # warm the function registry
            t0 = time.perf_counter()
            runner.map(noop, range(TRIVIAL_TASKS))
            out["batch_per_task_ms"] = (time.perf_counter() - t0) / TRIVIAL_TASKS * 1e3
            t0 = time.perf_counter()
            for i in range(SEQUENTIAL_TASKS):
                runner.one(noop, i)
            out["roundtrip_ms"] = (time.perf_counter() - t0) / SEQUENTIAL_TASKS * 1e3
        else:
            runner.map(numpy_work, [10] * workers)  # warm
            t0 = time.perf_counter()
            runner.map(numpy_work, [reps] * WORK_TASKS)
            out["work_s"] = time.perf_counter() - t0
    finally:
        t0 = time.perf_counter()
        runner.close()
        out["shutdown_s"] = time.perf_counter() - t0
    return out


def run_child(engine: str, workers: int, what: str, reps: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", engine, str(workers), what, str(reps)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"{engine} {workers} {what}: child failed\n{proc.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


# --- install size ---------------------------------------------------------------------------------


def _name(req: str) -> str:
    return re.split(r"[\s<>=!~;\[(]", req, maxsplit=1)[0].lower().replace("_", "-")


def closure(roots: list[str], extras: dict[str, set[str]] | None = None) -> set[str]:
    """Installed distributions reachable from ``roots`` through their (non-optional) requirements."""
    extras = extras or {}
    seen: set[str] = set()
    todo = [_name(r) for r in roots]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        seen.add(name)
        for req in dist.requires or []:
            requirement = Requirement(req)
            if requirement.marker is not None:
                wanted = extras.get(name, set()) | {""}
                if not any(requirement.marker.evaluate({"extra": e}) for e in wanted):
                    continue
            todo.append(_name(requirement.name))
    return seen


def dist_mb(name: str) -> float:
    dist = metadata.distribution(name)
    total = 0
    for f in dist.files or []:
        p = Path(dist.locate_file(f))
        if p.is_file():
            total += p.stat().st_size
    return total / 1e6


def project_added(engine: str) -> tuple[float, int]:
    """MB and distributions the engine adds to this venv beyond requirements.txt's closure."""
    reqs = [
        ln.strip()
        for ln in (ROOT / "requirements.txt").read_text().splitlines()
        if ln.strip() and ln[0] != "#"
    ]
    have = closure(reqs) | {"egeso-smc-ros", "pip", "setuptools"}
    roots = ["dask", "distributed"] if engine == "dask" else ["ray"]
    added = closure(roots, {"dask": {"distributed"}}) - have
    return sum(dist_mb(n) for n in added), len(added)


def _du_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink()) / 1e6


def fresh_venv_size(engine: str) -> tuple[float, int, float]:
    """(MB added, distributions added, pip seconds) installing the engine into a fresh venv."""
    import numpy

    version = metadata.version(DISTRIBUTION[engine])
    req = f"{REQUIREMENT[engine]}=={version}"
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        py = str(venv / "bin" / "python")
        pip = [py, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
        subprocess.run([*pip, f"numpy=={numpy.__version__}"], check=True, capture_output=True)
        site = Path(
            subprocess.run(
                [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                check=True,
                capture_output=True,
                text=True,
            ).stdout.strip()
        )
        before, n_before = _du_mb(site), len(list(site.glob("*.dist-info")))
        t0 = time.perf_counter()
        subprocess.run([*pip, req], check=True, capture_output=True)
        seconds = time.perf_counter() - t0
        return _du_mb(site) - before, len(list(site.glob("*.dist-info"))) - n_before, seconds


# --- main -----------------------------------------------------------------------------------------


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repetitions of the runtime rows")
    parser.add_argument("--skip-install", action="store_true", help="skip the fresh-venv install size")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        engine, workers, what, reps = args.child
        print("RESULT " + json.dumps(child(engine, int(workers), what, int(reps))), flush=True)
        return 0

    reps = calibrate()
    print(f"numpy task: {reps} RK4-like steps of a 10x10 matvec, about 1 s here", flush=True)
    rows: dict[str, dict[str, float | str]] = {}
    for engine in ENGINES:
        row: dict[str, float | str] = {"version": metadata.version(DISTRIBUTION[engine])}
        mb, n = project_added(engine)
        row["added_here_mb"], row["added_here_dists"] = mb, n
        if not args.skip_install:
            mb, n, secs = fresh_venv_size(engine)
            row["fresh_mb"], row["fresh_dists"], row["pip_s"] = mb, n, secs
        rows[engine] = row
    # Interleaved repetitions (engine by engine within each): drift of the machine's load hits
    # both engines alike. The table shows the median and the range, not the best run.
    runs: dict[str, list[dict]] = {e: [] for e in ENGINES}
    for rep in range(args.repeats):
        for engine in ENGINES:
            fig = run_child(engine, 2, "overhead", reps)
            fig["work_1_s"] = run_child(engine, 1, "work", reps)["work_s"]
            fig["work_2_s"] = run_child(engine, 2, "work", reps)["work_s"]
            runs[engine].append(fig)
            print(f"repetition {rep + 1}, {engine}: {json.dumps(fig)}", flush=True)
    for engine in ENGINES:
        for fig in runs[engine]:
            fig["speedup"] = fig["work_1_s"] / fig["work_2_s"]
        for key in RUNTIME_KEYS:
            rows[engine][key] = [r[key] for r in runs[engine]]
        assert min(r["distinct_workers"] for r in runs[engine]) == 2, f"{engine}: a worker never ran a task"

    fields = [
        ("version", "version", "{}"),
        ("fresh_mb", "install size, fresh venv + numpy [MB]", "{:.0f}"),
        ("fresh_dists", "  distributions added", "{:d}"),
        ("pip_s", "  pip install time (cached wheels) [s]", "{:.1f}"),
        ("added_here_mb", "added to this project's venv [MB]", "{:.0f}"),
        ("added_here_dists", "  distributions added", "{:d}"),
        ("import_s", "import client API [s]", "{:.2f}"),
        ("startup_s", "start-up, 2 workers, a task on each [s]", "{:.2f}"),
        ("rss_mb", "  resident memory of the cluster [MB]", "{:.0f}"),
        ("shutdown_s", "shutdown [s]", "{:.2f}"),
        ("batch_per_task_ms", f"{TRIVIAL_TASKS} trivial tasks at once, per task [ms]", "{:.2f}"),
        ("roundtrip_ms", "one trivial task round trip [ms]", "{:.2f}"),
        ("work_1_s", f"{WORK_TASKS} x 1 s numpy tasks, 1 worker [s]", "{:.2f}"),
        ("work_2_s", f"{WORK_TASKS} x 1 s numpy tasks, 2 workers [s]", "{:.2f}"),
        ("speedup", "  speed-up 1 -> 2 workers", "{:.2f}"),
    ]
    width = max(len(label) for _, label, _ in fields)
    cell = 20
    print(f"\nRuntime rows: median [min-max] of {args.repeats} interleaved repetitions.\n")
    print(f"| {'':{width}} | {'dask':>{cell}} | {'ray':>{cell}} |")
    print(f"| {'-' * width} | {'-' * (cell - 1)}:| {'-' * (cell - 1)}:|")
    for key, label, fmt in fields:
        if key not in rows["dask"]:
            continue
        cells = []
        for engine in ENGINES:
            value = rows[engine][key]
            if isinstance(value, list):
                lo, mid, hi = min(value), statistics.median(value), max(value)
                cells.append(f"{fmt.format(mid)} [{fmt.format(lo)}-{fmt.format(hi)}]")
            else:
                cells.append(fmt.format(value))
        print(f"| {label:{width}} | {cells[0]:>{cell}} | {cells[1]:>{cell}} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
