"""Why the planner's runs end stuck: at each failed run's final state, why each part left cannot be placed.

Run: ``python benchmarks/why_stuck.py --fill 0.200 [--only n12] [--jobs 2]`` (every hard-benchmark instance of that
fill the planner fails to assemble) or ``python benchmarks/why_stuck.py RUN_ID ...``.

Plans each instance (``Params`` defaults: 10 s of work), takes the state the plan ends in (the greedy plan's, when the
search found nothing better) and asks, for each part not at its goal, the planner's own tests in the order its
placements meet them. One letter code per part:

- ``O`` its goal is occupied (a part to move first);
- ``U`` the robot cannot reach it;
- ``W`` placing it walls another part off its goal among the placed parts (``_walls_in``'s refusal that always holds):
  only taking placed parts off again could undo that, so a state where every part left is ``W`` is a dead end of the
  placement order;
- otherwise the letters of what refuses it: ``P`` the placement guard (``_peel_ok``), ``s`` walls a part in among all
  the parts (refused only while placements are strict), ``T`` no tow to its goal fits (nor the robot's escape after
  it); ``ok`` if a plain ``plan_move`` would place it.

The last line counts the runs that end in such a dead end. Results are in ``benchmarks/planner.md``.
"""

from __future__ import annotations

import argparse
from multiprocessing import Pool

import numpy as np

from pipeline.baseline import work
from pipeline.baseline.geometry import Body
from pipeline.baseline.planner import _Planner, plan
from pipeline.model.study import load_study


def codes(run_id: str) -> tuple[str, bool, int, int, list[str]]:
    """(run id, assembled, parts placed, parts, one code per part left) at the run's final state."""
    spec = {r.run_id: r for r in load_study("hard", {"policy": "planner"}).runs}[run_id]
    pb = spec.problem
    res = plan(pb, spec.params)
    n = pb.n_parts
    last = np.asarray(res.trace)[-1]
    P, r = last[6:6 + 2 * n].reshape(n, 2).copy(), last[4:6].copy()
    with work.metered() as meter:
        pl = _Planner(pb, spec.params, None, 36, 1e9, work_limit=1e9, meter=meter)
        pl.grid = pl.grids[-1]
        f = pl.robot_field(P, r)
        out = []
        for j in pl.remaining(P):
            C, RC = pl._others(P, j)
            if Body([[0.0, 0.0]], [pl.R[j]]).gap(pl.G[j], C, RC, pl.box) <= 0:
                out.append(f"{j}:O")
                continue
            if not pl._reachable(f, j):
                out.append(f"{j}:U")
                continue
            pl.strict = False
            if pl._walls_in(P, j, pl.G[j]):
                out.append(f"{j}:W")
                continue
            code = "" if pl._peel_ok(P, j) else "P"
            pl.strict = True
            code += "s" if pl._walls_in(P, j, pl.G[j]) else ""
            pl.strict = False
            code += "ok" if pl.plan_move(P, j, f) is not None else "T"
            pl.strict = True
            out.append(f"{j}:{code}")
    return run_id, res.success, n - len(pl.remaining(P)), n, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_ids", nargs="*", help="hard-benchmark run ids (default: every one of --fill)")
    ap.add_argument("--fill", default="0.200", help="the fill as run ids spell it: 0.044, 0.100 or 0.200")
    ap.add_argument("--only", default="", help="keep only run ids containing this, e.g. n12 or compact")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    ids = args.run_ids or [r.run_id for r in load_study("hard").runs
                           if f"f{args.fill}" in r.run_id and args.only in r.run_id]
    failed = dead = 0
    with Pool(args.jobs) as pool:
        for rid, ok, placed, n, parts in pool.imap(codes, ids):
            if ok:
                continue
            failed += 1
            walled = sum(c.endswith(":W") for c in parts)
            dead += walled > 0 and all(c.endswith((":W", ":O", ":U")) for c in parts)
            print(f"{rid:30s} placed {placed:2d}/{n:2d}  {' '.join(parts)}", flush=True)
    print(f"{failed} of {len(ids)} runs not assembled; {dead} of them end where every part left is walled off (W), "
          f"its goal occupied (O) or out of the robot's reach (U), with at least one W")


if __name__ == "__main__":
    main()
