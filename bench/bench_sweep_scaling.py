"""Benchmark: the robustness sweep on 1 and on 2 local Dask workers, its overhead, its memory.

What is measured
----------------
- **scaling**: the same sweep (slfm_robustness, its four controllers, ``--samples`` members,
  the full 14 s horizon, chunks of 100) on a local cluster of 1 worker and of 2 workers, side
  by side in one run, repetitions interleaved. The time is that of
  :func:`egeso_smc_ros.runs.sweep_executor.run` (submit, compute, write every chunk to disk) on a
  started and warmed cluster (each worker has parsed the scenario); the cluster's start-up is
  shown apart. Speed-up = T(1) / T(2), target
  >= 1.8.
- **overhead per chunk of 100 trajectories**: on the 1-worker run, the share of the wall time
  not spent in ``simulate_batch``: the draws and perturbed plants, the task's round trip
  (scheduling, pickling the rows), the client writing the Parquet file. In-process
  (``--workers 0``) too, without the cluster.
- **a large streamed sweep**: ``python -m egeso_smc_ros.sweep`` as a user runs it (2 local
  workers) on ``--large`` trajectories (default 100 000 = 4 controllers x 25 000 members, with
  a ``--large-horizon`` of 1 s so that it takes about a minute here), chunks of 100 written as
  they complete; the peak resident memory of the command and all its processes (client,
  scheduler, nanny and worker processes), sampled every 0.1 s, and the wall time.

Run it under ``nice -n 10`` (another job may share this 2-core machine; the load average is
printed with the table)::

    nice -n 10 .venv/bin/python bench/bench_sweep_scaling.py [--samples 400] [--repeats 2]
        [--large 100000] [--large-horizon 1.0] [--quick]

``--quick``: 100 samples, 1 repeat, a 10 000-trajectory large sweep.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import psutil  # noqa: E402  (comes with dask distributed)

from egeso_smc_ros.runs import sweep as sw  # noqa: E402
from egeso_smc_ros.runs import sweep_executor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ("gesobc", "egesobc", "lesosmc", "proposed")


def timed_run(job: sw.SweepJob, folder: Path, workers: int) -> dict:
    """One sweep on a started, warmed cluster of ``workers`` (0: in this process)."""
    shutil.rmtree(folder, ignore_errors=True)
    t0 = time.perf_counter()
    executor = sweep_executor.DaskExecutor(workers) if workers else None
    startup = time.perf_counter() - t0
    try:
        if executor is not None:  # warm: every worker parses the scenario and designs once
            warm = [sw.Chunk(k, 0, 1) for k in CONTROLLERS] * workers
            list(executor.results(job, warm))
        stats = sweep_executor.run(job, CONTROLLERS, folder, executor=executor, progress=False)
    finally:
        if executor is not None:
            executor.close()
    stats["startup_s"] = startup
    return stats


class PeakRSS(threading.Thread):
    """Samples the resident memory of a process and all its descendants."""

    def __init__(self, pid: int, period: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.proc = psutil.Process(pid)
        self.period = period
        self.peak = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            total = 0
            try:
                procs = [self.proc, *self.proc.children(recursive=True)]
            except psutil.Error:
                break
            for p in procs:
                try:
                    total += p.memory_info().rss
                except psutil.Error:
                    pass
            self.peak = max(self.peak, total)
            time.sleep(self.period)


def large_sweep(n: int, horizon: float, folder: Path) -> dict:
    """The command line on ``n`` trajectories with 2 local workers; peak RSS of its tree."""
    samples = n // len(CONTROLLERS)
    cmd = [sys.executable, "-m", "egeso_smc_ros.sweep", "slfm_robustness", "--samples", str(samples)]
    cmd += ["--horizon", str(horizon), "--workers", "2", "--out", str(folder)]
    shutil.rmtree(folder, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    sampler = PeakRSS(proc.pid)
    sampler.start()
    out, err = proc.communicate(timeout=3600)
    sampler.stop.set()
    sampler.join()
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"large sweep failed ({proc.returncode}): {err[-2000:]}")
    chunk_files = len(list((folder / "chunks").glob("*.parquet")))
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    return {
        "trajectories": samples * len(CONTROLLERS),
        "horizon": horizon,
        "wall_s": wall,
        "peak_rss_mib": sampler.peak / 2**20,
        "chunk_files": chunk_files,
        "disk_mib": size / 2**20,
        "table": out.strip().split("\n\n")[1] if "\n\n" in out else out,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--samples", type=int, default=400, help="members per controller of the scaling sweep"
    )
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--large", type=int, default=100_000, help="trajectories of the streamed sweep")
    parser.add_argument("--large-horizon", type=float, default=1.0)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    if args.quick:
        args.samples, args.repeats, args.large = 100, 1, 10_000
    job = sw.job_from_scenario("slfm_robustness", samples=args.samples)
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    load0 = os.getloadavg()
    runs: dict[int, list[dict]] = {0: [], 1: [], 2: []}
    try:
        for _ in range(args.repeats):
            for workers in (1, 2):
                runs[workers].append(timed_run(job, tmp / f"w{workers}", workers))
        runs[0].append(timed_run(job, tmp / "w0", 0))
        large = large_sweep(args.large, args.large_horizon, tmp / "large") if args.large else None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load1 = os.getloadavg()

    def med(workers: int, key: str) -> float:
        return statistics.median(r[key] for r in runs[workers])

    speedups = [a["wall_s"] / b["wall_s"] for a, b in zip(runs[1], runs[2], strict=True)]
    n_traj = args.samples * len(CONTROLLERS)
    chunks = runs[1][0]["planned"]
    print(f"Sweep: slfm_robustness, {len(CONTROLLERS)} controllers x {args.samples} members = {n_traj} ")
    print(
        f"trajectories of 14 s (14 000 steps, continuous RK4), {chunks} chunks of 100; "
        f"{args.repeats} repeat(s)"
    )
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 cores)\n")
    head = f"{'':34s}{'1 worker':>14s}{'2 workers':>14s}{'in process':>14s}"
    print(head)
    print("-" * len(head))

    def row(label: str, key: str, fmt: str = "{:.2f}") -> None:
        cells = [fmt.format(med(w, key)) if runs[w] else "-" for w in (1, 2, 0)]
        print(f"{label:34s}" + "".join(f"{c:>14s}" for c in cells))

    row("wall time of the sweep [s]", "wall_s")
    print(f"{'trajectories / s':34s}" + "".join(f"{n_traj / med(w, 'wall_s'):>14.0f}" for w in (1, 2, 0)))
    row("cluster start-up [s] (apart)", "startup_s")
    print(
        f"{'CPU the workers got [% of cores]':34s}"
        + "".join(f"{100 * med(w, 'cpu_s') / (med(w, 'wall_s') * max(w, 1)):>14.0f}" for w in (1, 2, 0))
    )
    print(f"{'speed-up T(1)/T(2) (target 1.8)':34s}{'':14s}{statistics.median(speedups):>14.2f}")
    print(f"{'  per repeat':34s}{'':14s}{', '.join(f'{s:.2f}' for s in speedups):>14s}")
    print()
    print("Per chunk of 100 trajectories (median run). Worker time: wall x workers; the client writes each")
    print("chunk while the worker computes the next (2 tasks in flight per worker), so its write is apart.")
    for w in (1, 2, 0):
        r = sorted(runs[w], key=lambda x: x["wall_s"])[len(runs[w]) // 2]
        n = r["computed"]
        capacity = r["wall_s"] * max(w, 1) / n
        sim, draw, prep = r["simulate_s"] / n, r["draw_s"] / n, r["prepare_s"] / n
        rest = capacity - sim - draw - prep
        where = {0: "in process", 1: "1 worker", 2: "2 workers"}[w]
        print(
            f"  {where:10s}: {capacity * 1e3:6.1f} ms worker time per chunk: simulate {sim * 1e3:6.1f} ms, "
            f"draws + plants {draw * 1e3:4.1f} ms, other {rest * 1e3:5.1f} ms (scheduling, transfer, idle"
            f"{', write' if not w else ''}); overhead share {100 * (1 - sim / capacity):4.1f} %; "
            f"client write {r['write_s'] / n * 1e3:4.1f} ms"
        )
    if large:
        print()
        print(
            f"Streamed sweep (the command, 2 local workers, chunks of 100): {large['trajectories']} "
            "trajectories "
            f"of {large['horizon']:g} s in {large['wall_s']:.0f} s, {large['chunk_files']} chunk files, "
            f"{large['disk_mib']:.1f} MiB on disk; peak RSS of all its processes "
            f"{large['peak_rss_mib']:.0f} MiB "
            "(target < 2048)"
        )
        print(large["table"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
