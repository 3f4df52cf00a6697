"""A Dask client's wall time against another revision's, on one running cluster, in alternating pairs.

Run: ``python benchmarks/ab_dask.py REV [--pairs 8]``. Starts a scheduler and two one-thread
workers on 127.0.0.1 with the project's Dask settings (as ``bench_scale.py`` does), checks
``REV`` out into a temporary git worktree, and runs the 600-run sweep of ``bench_scale.py``
(the paper study over k3 = 16, 24, 32, 48, states and recordings off) on that cluster with the
client of ``REV`` and with this checkout's, in turn first, ``--pairs`` times: on this VM a
sweep's speed drifts by a fifth within minutes, so only alternating pairs compare. Prints a
sweep a line, then each client's median and the pairs' differences.

Only the client's code differs: the workers run this checkout's, so ``REV`` must read the
records they send (any revision since the events went into records as bytes, a1d008f).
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

from bench_scale import SWEEP_600, start_cluster

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the revision whose client to compare against, e.g. HEAD~1")
    ap.add_argument("--pairs", type=int, default=8)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        old = tmp / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old), a.rev], check=True)
        address, procs = start_cluster(tmp, "ab", True)
        trees = {a.rev: old, "this checkout": ROOT}
        got: dict[str, list[float]] = {name: [] for name in trees}
        try:
            for k in range(a.pairs + 1):  # the first pair warms the workers and the clients' files
                order = list(trees.items()) if k % 2 == 0 else list(trees.items())[::-1]
                for name, tree in order:
                    out = tmp / "out"
                    shutil.rmtree(out, ignore_errors=True)
                    t0 = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "pipeline", *SWEEP_600, "--out", str(out), "--executor",
                                    "dask", "--scheduler", address], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                                   check=True)
                    w = time.perf_counter() - t0
                    if k:
                        got[name].append(w)
                        print(f"{name:>14}: {w:.2f} s", flush=True)
        finally:
            for p in procs[::-1]:
                p.kill()
                p.wait()
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)
    for name, walls in got.items():
        print(f"{name:>14}: median {statistics.median(walls):.2f} s ({', '.join(f'{w:.2f}' for w in walls)})")
    diffs = [o - n for o, n in zip(got[a.rev], got["this checkout"])]
    print(f"{a.rev} minus this checkout, pair by pair: {', '.join(f'{x:+.2f}' for x in diffs)} s; "
          f"this checkout faster in {sum(x > 0 for x in diffs)} of {len(diffs)}")


if __name__ == "__main__":
    main()
