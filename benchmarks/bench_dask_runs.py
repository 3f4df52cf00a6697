"""Where a Dask sweep's extra time goes on 2 cores: the same runs, timed inside the local pool and a Dask cluster.

Run: ``python benchmarks/bench_dask_runs.py [--rounds 4]`` (about 2 minutes). Starts a scheduler
and two one-thread workers on 127.0.0.1 with the project's Dask settings (as ``bench_scale.py``
does) and, in one Python process whose local pool is started once, runs the 600-run sweep of
``bench_scale.py`` (the paper study over k3 = 16, 24, 32, 48, states and recordings off) through
the package's API on the local pool and on the cluster, in turn first, ``--rounds`` times. Both
executors are warm, so no command's start is in the figures. For every sweep it prints:

- the wall time;
- the sum over runs of ``compute_s`` (each run's ``simulate()`` call, wall clock) and of ``cpu_s``
  (the CPU time of the thread that ran it), both from ``timings.parquet``;
- the CPU this process (the client) used, and the CPU every other process on the machine used
  besides the runs' own: the workers outside ``simulate()``, the local pool's fork server, the
  cluster's scheduler and event loops (idle, but still heartbeating, while the local pool runs).

``compute_s - cpu_s`` is the time a run waited for a core or for its process's lock (the GIL):
what the other processes on the two cores took from it. Ends with the medians, and writes
``benchmarks/dask_runs.md`` (``--no-write``: only print).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_scale import start_cluster  # noqa: E402


def _machine_cpu() -> float:
    """CPU seconds (user and system) of every process on the machine so far."""
    t = psutil.cpu_times()
    return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--no-write", action="store_true", help="print only; leave benchmarks/dask_runs.md alone")
    a = ap.parse_args()
    import pandas as pd

    from pipeline.cli.common import start_local_pool
    from pipeline.model.sweep import parse_grid_option, sweep_study
    from pipeline.run.executors import DaskExecutor, LocalExecutor, default_jobs
    from pipeline.run.runner import Outputs, run_study

    cores = default_jobs()
    load0 = psutil.getloadavg()[0]
    figures: dict[str, list[dict[str, float]]] = {"local": [], "dask": []}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        address, procs = start_cluster(tmp, "runs", True)
        me = psutil.Process()
        try:
            start_local_pool("local", None)  # as the CLI does: the fork server, with the kernels
            study = sweep_study("paper", dict([parse_grid_option("k3=16,24,32,48")]))
            for k in range(a.rounds + 1):  # the first round warms both pools
                order = ["local", "dask"] if k % 2 == 0 else ["dask", "local"]
                for name in order:
                    out = tmp / "out"
                    executor = LocalExecutor(cores) if name == "local" else DaskExecutor(address)
                    machine0, client0 = _machine_cpu(), sum(me.cpu_times()[:2])
                    t0 = time.perf_counter()
                    run_study(study, Outputs(out, states=False, record=False), executor)
                    wall = time.perf_counter() - t0
                    client = sum(me.cpu_times()[:2]) - client0
                    machine = _machine_cpu() - machine0
                    t = pd.read_parquet(out / "timings.parquet")
                    row = {"wall": wall, "compute": float(t["compute_s"].sum()), "cpu": float(t["cpu_s"].sum()),
                           "client": client}
                    row["others"] = machine - client - row["cpu"]
                    shutil.rmtree(out)
                    if k:
                        figures[name].append(row)
                        print(f"round {k} {name:>5}: wall {wall:.2f} s, compute {row['compute']:.2f} s, "
                              f"cpu {row['cpu']:.2f} s, waiting {row['compute'] - row['cpu']:.2f} s, "
                              f"client {client:.2f} s, other processes {row['others']:.2f} s", flush=True)
        finally:
            for p in procs[::-1]:
                p.kill()
                p.wait()
    medians = {name: {key: statistics.median(r[key] for r in rows) for key in rows[0]} for name, rows in figures.items()}
    for name, m in medians.items():
        print(f"{name:>5}, median: wall {m['wall']:.2f} s, compute {m['compute']:.2f} s, cpu {m['cpu']:.2f} s, "
              f"waiting {m['compute'] - m['cpu']:.2f} s, client {m['client']:.2f} s, other processes {m['others']:.2f} s")
    ratio = statistics.median(dk["wall"] / lo["wall"] for dk, lo in zip(figures["dask"], figures["local"]))
    load = (load0, psutil.getloadavg()[0])
    print(f"dask / local wall, median of the rounds: {ratio:.3f}")
    if not a.no_write:
        write(figures, medians, ratio, load)


EXPLAINED = """\
The 600-run sweep of `bench_scale.py` (the paper study over k3 = 16, 24, 32, 48, states and recordings off)
through the package's API in one Python process, on its local pool (2 workers, started once) and on a running
Dask cluster (a scheduler and two one-thread workers with `pipeline/run/dask.yaml`), in turn first. Both are
warm: no command's start is in these figures, unlike `scale.md`'s. compute_s is each run's `simulate()` call
(wall clock), cpu_s the CPU of the thread that ran it; their difference is the time a run waited for a core or
for the GIL. "Other processes" is the CPU of every process but the client besides the runs' own: the workers
outside `simulate()`, the local pool's fork server, the cluster's scheduler and event loops (idle but
heartbeating while the local pool runs).\
"""

COLUMNS = (("wall", "wall"), ("compute", "sum of compute_s"), ("cpu", "sum of cpu_s"),
           ("waiting", "waiting (compute - cpu)"), ("client", "client CPU"), ("others", "other processes' CPU"))


def write(figures: dict[str, list[dict[str, float]]], medians: dict[str, dict[str, float]], ratio: float,
          load: tuple[float, float]) -> None:
    def cells(r: dict[str, float]) -> str:
        r = {**r, "waiting": r["compute"] - r["cpu"]}
        return " | ".join(f"{r[key]:.2f} s" for key, _ in COLUMNS)

    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    cores = len(psutil.Process().cpu_affinity())
    lines = ["# The same runs on the local pool and on Dask", "",
             f"`python benchmarks/bench_dask_runs.py` on {platform.machine()}, {cores} "
             f"cores, {when}, load average before/after: {load[0]:.2f}/{load[1]:.2f}.", "",
             EXPLAINED, "",
             "| executor | " + " | ".join(title for _, title in COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for name, rows in figures.items():
        lines += [f"| {name}, round {k} | {cells(r)} |" for k, r in enumerate(rows, 1)]
    lines += [f"| **{name}, median** | {cells(m)} |" for name, m in medians.items()]
    lo, dk = medians["local"], medians["dask"]
    parts = {"the runs' own CPU": dk["cpu"] - lo["cpu"], "their waiting": (dk["compute"] - dk["cpu"]) - (lo["compute"] - lo["cpu"]),
             "the client's CPU": dk["client"] - lo["client"], "the other processes' CPU": dk["others"] - lo["others"]}
    lines += ["", f"Dask's wall time over the local pool's, median of the rounds: **{ratio:.3f}**.", "",
              f"Of the {cores * (dk['wall'] - lo['wall']):.2f} core-seconds more that Dask's median wall time is on "
              f"{cores} cores, the medians differ by: "
              + ", ".join(f"{name} {value:+.2f} s" for name, value in parts.items()) + ".", ""]
    (HERE / "dask_runs.md").write_text("\n".join(lines), encoding="utf-8")

if __name__ == "__main__":
    main()
