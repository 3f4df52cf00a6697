"""Fingerprints of the planner's plans on a fixed sample, to show that a change is exact.

Run: ``python benchmarks/plan_hashes.py [--out FILE] [--against FILE]``.
A change meant to save work without changing any decision (a cheaper test asked first, a
search skipped whose answer is known) must leave every plan that ends on its own as it was.
This plans every fifth hard-benchmark instance at fill 0.044 and 0.10 and every fifteenth
instance of the paper study (42 runs, half a minute to a few), hashing each plan's trace and events and
its outcome. ``--out`` keeps the lines; ``--against`` compares them with a file kept from
another commit and exits 1 on any difference. Runs the work budget ends are not in the
sample: saving work changes where a budget ends a run, which is the point.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

from pipeline.baseline.planner import plan
from pipeline.model.study import load_study


def fingerprints() -> list[str]:
    hard = [r for r in load_study("hard", {"policy": "planner"}).runs if "f0.200" not in r.run_id][::5]
    paper = load_study("paper", {"policy": "planner"}).runs[::15]
    lines = []
    for spec in [*hard, *paper]:
        res = plan(spec.problem, spec.params)
        h = hashlib.sha256()
        for a in (res.trace, res.events):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(repr((res.success, res.switches, res.failure)).encode())
        lines.append(f"{spec.run_id} {res.success} {res.switches} {h.hexdigest()[:16]}")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the fingerprints here")
    ap.add_argument("--against", type=Path, help="compare with fingerprints kept from another commit")
    args = ap.parse_args()
    lines = fingerprints()
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    if args.against:
        before = args.against.read_text().split("\n")
        changed = [f"{a}  ->  {b}" for a, b in zip(before, lines) if a != b]
        if changed or len([b for b in before if b]) != len(lines):
            print(f"{len(changed)} of {len(lines)} plans differ from {args.against}:", *changed, sep="\n")
            sys.exit(1)
        print(f"all {len(lines)} plans as in {args.against}")


if __name__ == "__main__":
    main()
