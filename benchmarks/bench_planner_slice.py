"""The planner on a slice of the hard benchmark at a chosen CPU time limit (issue 10).

Run: ``python benchmarks/bench_planner_slice.py --fill 0.200 --limit 10 [--only n20] [--jobs 2]``.
Plans every hard-benchmark instance whose run id holds ``f<fill>`` (and ``--only``), in
``--jobs`` processes, and prints each run (assembled, CPU seconds, moves, why it failed) and
the count assembled by N. It asks what the time limit buys: the planner's limit is CPU time,
so a slower or busier machine gives the same answer, but a search cut short by the limit is
not deterministic, so compare counts over a whole slice (about ±3 of 80 run to run), not runs.
Results are in ``benchmarks/planner.md``.
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

from pipeline.baseline.planner import plan
from pipeline.model.study import RunSpec, load_study

LIMIT = 10.0


def one(spec: RunSpec) -> tuple[str, bool, float, str, int]:
    t = time.process_time()
    res = plan(spec.problem, spec.params, time_limit_s=LIMIT)
    return spec.run_id, res.success, time.process_time() - t, res.failure, res.switches


def main() -> None:
    global LIMIT
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fill", default="0.200", help="the fill as run ids spell it: 0.044, 0.100 or 0.200")
    ap.add_argument("--limit", type=float, default=10.0, help="CPU seconds a run (the planner's default: 10)")
    ap.add_argument("--only", default="", help="keep run ids holding this, e.g. n20 or compact")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    LIMIT = args.limit
    specs = [r for r in load_study("hard", {"policy": "planner"}).runs
             if f"f{args.fill}" in r.run_id and args.only in r.run_id]
    if not specs:
        raise SystemExit(f"no hard-benchmark run matches fill {args.fill!r} and {args.only!r}")
    with Pool(args.jobs) as pool:
        out = pool.map(one, specs, chunksize=1)
    by: dict[str, list[int]] = {}
    for rid, ok, cpu, why, moves in out:
        print(f"{rid:30s} {'assembled' if ok else 'failed':9s} {cpu:5.2f} s  {moves:3d} moves  {why[:70]}")
        by.setdefault(rid[:3], [0, 0])
        by[rid[:3]][0] += ok
        by[rid[:3]][1] += 1
    cells = ", ".join(f"{n}: {a}/{b}" for n, (a, b) in by.items())
    print(f"assembled {sum(o[1] for o in out)}/{len(out)} at {LIMIT:g} s ({cells}); max CPU {max(o[2] for o in out):.2f} s")


if __name__ == "__main__":
    main()
