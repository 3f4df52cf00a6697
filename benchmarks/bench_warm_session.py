"""The 600-run sweep run again and again in one Python process: what a run costs once the command's
fixed cost is paid (issue 12).

Run: ``python benchmarks/bench_warm_session.py [--repeats 4]``. Builds the sweep of
``bench_scale.py`` (the paper study over k3 = 16, 24, 32, 48, states and recordings off) through
the package's API, as a notebook or a script would, and runs it ``--repeats`` times into fresh
directories on one local pool, started once. The first sweep pays what every command pays (the
fork server loading numba and the kernels); the later ones pay only the study: its directory,
the runs, the tables. Prints each sweep's wall time, the runs' own compute time
(``timings.parquet``), the efficiency sum(compute_s) / (wall x cores) and the overhead
wall - sum(compute_s) / cores, then the median of the later sweeps, and (``--json``) the same
as one JSON line for ``bench_scale.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    a = ap.parse_args()
    if a.repeats < 2:
        ap.error("--repeats: at least 2 (the first sweep warms the pool)")
    import pandas as pd

    from pipeline.cli.common import start_local_pool
    from pipeline.model.sweep import parse_grid_option, sweep_study
    from pipeline.run.executors import LocalExecutor, default_jobs
    from pipeline.run.runner import Outputs, run_study

    start_local_pool("local", None)  # as the CLI does: the fork server, with the kernels
    cores = default_jobs()
    figures = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.repeats):
            out = Path(d) / f"sweep{i}"
            t0 = time.perf_counter()
            study = sweep_study("paper", dict([parse_grid_option("k3=16,24,32,48")]))
            run_study(study, Outputs(out, states=False, record=False), LocalExecutor(cores))
            w = time.perf_counter() - t0
            c = float(pd.read_parquet(out / "timings.parquet")["compute_s"].sum())
            figures.append((w, c))
            print(f"sweep {i}{' (warms the pool)' if i == 0 else ''}: wall {w:.2f} s, compute {c:.2f} s, "
                  f"efficiency {c / (w * cores):.3f}, overhead {w - c / cores:.2f} s", flush=True)
            shutil.rmtree(out)
    later = figures[1:]
    eff = statistics.median(c / (w * cores) for w, c in later)
    overhead = statistics.median(w - c / cores for w, c in later)
    print(f"later sweeps, median: efficiency {eff:.3f}, overhead {overhead:.2f} s")
    if a.json:
        print(json.dumps({"cores": cores, "efficiency": eff, "overhead_s": overhead,
                          "sweeps": [{"wall_s": w, "compute_s": c} for w, c in figures]}))
    sys.stdout.flush()
    os._exit(0)  # the pool's workers are gone; skip the interpreter's teardown of numba and pandas


if __name__ == "__main__":
    main()
