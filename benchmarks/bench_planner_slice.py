"""The planner on a slice of the hard benchmark at a chosen work or CPU time limit (issue 10).

Run: ``python benchmarks/bench_planner_slice.py --fill 0.200 [--work S] [--limit S] [--only n20] [--jobs 2]``.
Plans every hard-benchmark instance whose run id holds ``f<fill>`` (and ``--only``), in
``--jobs`` processes, and prints each run (assembled, CPU seconds, seconds of work as the
planner's clock counts them, moves, why it failed) and the count assembled by N. It asks what
a budget buys. The work budget (``--work``, reference-machine seconds, default
``Params.planner_work_s``; ``pipeline.baseline.work``) ends a run at the same point on every
machine, so its counts are exact and the same anywhere; the ratio of CPU to work seconds says
how fast this machine is against the reference. The CPU time limit (``--limit``, default
``Params.planner_time_s``) is a guard; a run it cuts depends on the machine. Results are in
``benchmarks/planner.md``.
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

from pipeline.baseline import work
from pipeline.baseline.planner import plan
from pipeline.model.params import Params
from pipeline.model.study import RunSpec, load_study

LIMITS = {"time": Params().planner_time_s, "work": Params().planner_work_s}


def one(spec: RunSpec) -> tuple[str, bool, float, float, str, int]:
    t = time.process_time()
    with work.metered() as meter:
        res = plan(spec.problem, spec.params, time_limit_s=LIMITS["time"], work_s=LIMITS["work"])
    return spec.run_id, res.success, time.process_time() - t, meter.seconds, res.failure, res.switches


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fill", default="0.200", help="the fill as run ids spell it: 0.044, 0.100 or 0.200")
    ap.add_argument("--limit", type=float, default=LIMITS["time"], help="CPU seconds a run (default: %(default)s)")
    ap.add_argument("--work", type=float, default=LIMITS["work"],
                    help="reference-machine seconds of work a run (default: %(default)s)")
    ap.add_argument("--only", default="", help="keep run ids holding this, e.g. n20 or compact")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    LIMITS.update(time=args.limit, work=args.work)
    specs = [r for r in load_study("hard", {"policy": "planner"}).runs
             if f"f{args.fill}" in r.run_id and args.only in r.run_id]
    if not specs:
        raise SystemExit(f"no hard-benchmark run matches fill {args.fill!r} and {args.only!r}")
    with Pool(args.jobs) as pool:
        out = pool.map(one, specs, chunksize=1)
    by: dict[str, list[int]] = {}
    for rid, ok, cpu, spent, why, moves in out:
        head, _, rest = why.partition("; ")  # the greedy plan's end, shortened; then the reversed plan's and the search's
        print(f"{rid:30s} {'assembled' if ok else 'failed':9s} {cpu:5.2f} s CPU {spent:5.2f} s work  {moves:3d} moves  "
              f"{head[:60]}{'...' if len(head) > 60 else ''}{'; ' + rest if rest else ''}")
        by.setdefault(rid[:3], [0, 0])
        by[rid[:3]][0] += ok
        by[rid[:3]][1] += 1
    cells = ", ".join(f"{n}: {a}/{b}" for n, (a, b) in by.items())
    ratio = sorted(o[2] / o[3] for o in out if o[3] > 0)
    print(f"assembled {sum(o[1] for o in out)}/{len(out)} at {args.work:g} s of work, {args.limit:g} s CPU guard "
          f"({cells}); max CPU {max(o[2] for o in out):.2f} s; CPU / work per run: median "
          f"{ratio[len(ratio) // 2]:.2f}, {ratio[0]:.2f}-{ratio[-1]:.2f}")


if __name__ == "__main__":
    main()
