"""Executors: runs per second through the local process pool and through a local Dask cluster.

Run: ``python benchmarks/bench_executors.py``. The same sweep (the paper study at 3 values of
k3 with 10 starts per goal: 180 runs, states off) goes through each executor; the Dask
figure is measured with the cluster already up, and the cluster start-up is reported apart.
Writes ``benchmarks/executors.md``.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    import dask
    from distributed import Client, LocalCluster

    from pipeline.model.sweep import sweep_study
    from pipeline.run.executors import DaskExecutor, LocalExecutor, default_jobs
    from pipeline.run.runner import Outputs, run_study, warm_up

    st = sweep_study("paper", {"k3": [20.0, 24.0, 28.0]}, seeds=10)
    n = len(st.runs)
    jobs = default_jobs()
    warm_up()

    def timed(executor) -> float:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            run_study(st, Outputs(Path(d), states=False), executor)
            return time.perf_counter() - t0

    local = min(timed(LocalExecutor(jobs, warm_up)) for _ in range(2))
    t0 = time.perf_counter()
    dask.config.set({"distributed.scheduler.allowed-failures": 3})
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)
    client = Client(cluster)
    startup = time.perf_counter() - t0
    try:
        ex = DaskExecutor(cluster.scheduler_address, jobs)
        timed(ex)  # workers load the compiled kernels on their first task
        via_dask = min(timed(ex) for _ in range(2))
    finally:
        client.close()
        cluster.close()
    overhead_ms = (via_dask - local) / n * jobs * 1e3
    print(f"{n} runs on {jobs} workers: local {n / local:.1f} runs/s ({local:.2f} s), "
          f"dask {n / via_dask:.1f} runs/s ({via_dask:.2f} s); overhead {overhead_ms:.1f} ms per run "
          f"per worker; local cluster start-up {startup:.1f} s")
    lines = [
        "# Executor benchmark",
        "",
        f"`python benchmarks/bench_executors.py` on {platform.machine()}, {os.cpu_count()} cores, "
        f"{time.strftime('%Y-%m-%d')}. Sweep: `paper` x k3 in (20, 24, 28), 10 starts per goal = {n} runs, "
        "states off, best of 2, warm workers.",
        "",
        "| executor | wall time | runs per second |",
        "|---|---|---|",
        f"| local process pool ({jobs} processes) | {local:.2f} s | {n / local:.1f} |",
        f"| local Dask cluster ({jobs} workers x 1 thread) | {via_dask:.2f} s | {n / via_dask:.1f} |",
        "",
        f"Overhead of going through Dask: {overhead_ms:.1f} ms per run per worker "
        f"((dask - local) / runs x workers). Starting the local cluster: {startup:.1f} s.",
    ]
    (HERE / "executors.md").write_text("\n".join(lines) + "\n")
    print(f"written {HERE / 'executors.md'}")


if __name__ == "__main__":
    main()
