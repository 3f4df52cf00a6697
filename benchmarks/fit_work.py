"""Fit the planner's work weights (``pipeline.baseline.work``) to CPU time on this machine.

Run: ``python benchmarks/fit_work.py [--fill 0.200] [--work 10] [--jobs 2] [--window 0.5]``.
Plans every hard-benchmark instance of the fill (the slice ``bench_planner_slice.py`` plans),
counts every operation the work clock charges, by kind, and cuts each run into windows of
``--window`` CPU seconds. A non-negative least-squares fit of the windows' CPU time on their
counts gives each kind's weight in microseconds. It prints the fitted weights beside the ones in
use, and how well each set predicts a whole run's CPU time (the ratio of estimate to measured,
its 10th-90th percentiles and range). ``--jobs 2`` loads both cores, as the slice bench does.
Results are in ``benchmarks/planner.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from multiprocessing import Pool

import numpy as np
from scipy.optimize import nnls

from pipeline.baseline import work
from pipeline.baseline.planner import plan
from pipeline.model.study import RunSpec, load_study

# who charges what: (module file, function) -> the weight it charges in units of
KINDS = {
    ("grid.py", "search"): "SEARCH_NODE",
    ("grid.py", "search_layers"): "LAYER_NODE",
    ("grid.py", "free"): "MASK_PAIR",
    ("grid.py", "components"): "LABEL",
    ("planner.py", "_pair_classes"): "PAIR_LABEL",
    ("grid.py", "near"): "NEAR",
    ("grid.py", "reach"): "NEAR_POINT",
    ("geometry.py", "clear"): "CLEAR",
    ("geometry.py", "gaps"): "GAPS",
    ("planner.py", "_peelable"): "CONTACT_FREEDOM",
    ("planner.py", "_disk_gaps"): "SPOT_POINT",
    ("planner.py", "_shut_in"): "CUT_TEST",
    ("planner.py", "_tick"): "TICK",
}
NAMES = sorted(set(KINDS.values()))


def one(args: tuple[RunSpec, float, float]) -> tuple[str, np.ndarray, np.ndarray]:
    """(run id, windows' CPU seconds (W,), windows' counts (W, kinds)) of one plan."""
    spec, work_s, window = args
    counts = np.zeros(len(NAMES))
    rows: list[tuple[float, np.ndarray]] = []
    last = [time.process_time(), counts.copy()]
    charge = work.charge
    index = {k: NAMES.index(v) for k, v in KINDS.items()}

    def counted(us: float) -> None:
        f = sys._getframe(1)
        kind = index[(f.f_code.co_filename.rsplit("/", 1)[-1], f.f_code.co_name)]
        counts[kind] += us / getattr(work, NAMES[kind])
        charge(us)
        now = time.process_time()
        if now - last[0] >= window:
            rows.append((now - last[0], counts - last[1]))
            last[0], last[1] = now, counts.copy()

    work.charge = counted
    try:
        plan(spec.problem, spec.params, time_limit_s=120.0, work_s=work_s)
    finally:
        work.charge = charge
    rows.append((time.process_time() - last[0], counts - last[1]))
    return spec.run_id, np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def warm() -> None:
    """Load the compiled kernels before any run is timed: a worker's first run would count it."""
    spec = load_study("hard", {"policy": "planner"}).runs[0]
    plan(spec.problem, spec.params, time_limit_s=120.0, work_s=0.5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fill", default="0.200", help="the fill as run ids spell it: 0.044, 0.100 or 0.200")
    ap.add_argument("--work", type=float, default=10.0, help="reference seconds of work a run")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--window", type=float, default=0.5, help="CPU seconds a window")
    args = ap.parse_args()
    specs = [r for r in load_study("hard", {"policy": "planner"}).runs if f"f{args.fill}" in r.run_id]
    with Pool(args.jobs, initializer=warm) as pool:
        out = pool.map(one, [(s, args.work, args.window) for s in specs], chunksize=1)
    cpu = np.concatenate([o[1] for o in out])
    A = np.vstack([o[2] for o in out])
    fitted, _ = nnls(A, cpu * 1e6)
    now = np.array([getattr(work, n) for n in NAMES])
    share = A.sum(axis=0) * fitted / (A @ fitted).sum()
    print(f"{len(specs)} runs, {len(cpu)} windows, {cpu.sum():.1f} CPU seconds")
    print(f"{'kind':16s} {'in use':>9s} {'fitted':>9s} {'share':>6s}")
    for n, w0, w1, sh in zip(NAMES, now, fitted, share):
        print(f"{n:16s} {w0:9.3f} {w1:9.3f} {100 * sh:5.1f}%")
    run_cpu = np.array([o[1].sum() for o in out])
    for label, w in (("in use", now), ("fitted", fitted)):
        ratio = np.array([(o[2] @ w).sum() / 1e6 for o in out]) / run_cpu
        lo, hi = np.percentile(ratio, [10, 90])
        total = (A @ w).sum() / 1e6 / cpu.sum()
        print(f"{label}: estimate / measured CPU, all runs {total:.3f}; a run: median {np.median(ratio):.3f}, "
              f"10-90 % {lo:.2f}-{hi:.2f}, range {ratio.min():.2f}-{ratio.max():.2f}")


if __name__ == "__main__":
    main()
