"""A command's overhead against another revision's, in alternating pairs (issue 12).

Run: ``python benchmarks/ab_overhead.py REV [--pairs 3]``. Checks ``REV`` out into a temporary
git worktree and runs the 600-run sweep of ``bench_scale.py`` (the paper study over k3 = 16, 24,
32, 48, states and recordings off, on the local pool) with that code and with this checkout's,
one after the other, ``--pairs`` times: on this VM a run's speed drifts by a fifth within minutes,
so only alternating pairs compare. Prints, a run a line and then the medians: the wall time, the
runs' own compute time (``timings.parquet``), the efficiency sum(compute_s) / (wall x cores) and
the overhead, wall - sum(compute_s) / cores (the part of the wall time that is not the runs).
The worktree's first run compiles its own numba cache (a minute) and is not counted.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ["sweep", "--study", "paper", "--grid", "k3=16,24,32,48", "--no-states", "--no-record", "-q"]


def run(tree: Path, out: Path) -> tuple[float, float]:
    """(wall s, sum of compute_s) of one sweep with the code in ``tree``."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", *SWEEP, "--out", str(out)], cwd=tree, env=env, check=True)
    wall = time.perf_counter() - t0
    return wall, float(pd.read_parquet(out / "timings.parquet")["compute_s"].sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the revision to compare against, e.g. HEAD~3")
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        old = tmp / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old), a.rev], check=True)
        try:
            run(old, tmp / "out")  # the worktree's numba cache
            run(ROOT, tmp / "out")
            got: dict[str, list[tuple[float, float]]] = {a.rev: [], "this checkout": []}
            for _ in range(a.pairs):
                for name, tree in ((a.rev, old), ("this checkout", ROOT)):
                    w, c = run(tree, tmp / "out")
                    got[name].append((w, c))
                    print(f"{name:>14}: wall {w:.2f} s, compute {c:.2f} s, efficiency {c / (w * cores):.3f}, "
                          f"overhead {w - c / cores:.2f} s", flush=True)
            for name, rows in got.items():
                print(f"{name:>14}: median efficiency {statistics.median(c / (w * cores) for w, c in rows):.3f}, "
                      f"median overhead {statistics.median(w - c / cores for w, c in rows):.2f} s")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)


if __name__ == "__main__":
    main()
