"""The planner's compiled grid loops and memo against the NumPy definitions they replace (issue 10).

Run: ``python benchmarks/bench_planner.py`` (about two minutes on one idle core). Plans the same
hard-benchmark instances (N = 20, fill 0.10: the greedy plan assembles them, so the plans
do not depend on the time limit) twice: with ``pipeline.baseline.kernels`` as shipped, then
with ``Grid.free``, ``Grid.search`` and ``Grid.search_layers`` (SciPy's Dijkstra on a built graph), ``Grid.components``
(each without the grid's memo), ``Grid.near``,
``segments_clear``, ``Body.clear``, ``Body.gaps``, the pair peel's classes, the open-spot gaps and the layout's clearance swapped
back for their NumPy and SciPy definitions. Checks that both give the same plans (trace and
events, bit for bit) and writes the CPU times to the first section of ``benchmarks/planner.md``.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from pipeline.baseline import geometry, grid, kernels, planner
from pipeline.model.study import load_study
from pipeline.trajectory import clearance

HERE = Path(__file__).resolve().parent
RUNS = [f"n20-d0.35-f0.100-compact-{i:02d}" for i in range(3)] + [f"n20-f0.100-scattered-{i:02d}" for i in range(3)]


def plan_all(specs) -> tuple[dict, dict]:
    results, cpu = {}, {}
    for spec in specs:
        t0 = time.process_time()
        results[spec.run_id] = planner.plan(spec.problem, spec.params, time_limit_s=1000.0)
        cpu[spec.run_id] = time.process_time() - t0
    return results, cpu


def numpy_definitions() -> None:
    from scipy.ndimage import label
    from scipy.sparse.csgraph import dijkstra

    def search(self, free, sources, limit=np.inf):
        dist, pred = dijkstra(self.graph_numpy(free, sources), directed=True, indices=self.n,
                              return_predecessors=True, limit=limit)
        self.evaluations += int(np.isfinite(dist).sum())
        return grid.Search(dist, pred, self.n)

    def trace_clearance(box, radii, rho, robot, parts, mated):
        class P:  # what trajectory.clearance reads of a problem
            pass
        p = P()
        p.box, p.radii, p.robot_radius = box, radii, rho
        return clearance(p, robot, parts, mated)

    def components(self, free):
        return label(np.asarray(free).reshape(self.ny, self.nx), structure=np.ones((3, 3), dtype=int))[0].ravel()

    grid.Grid.free = grid.Grid.free_numpy
    grid.Grid.components = components
    grid.Grid.search = search
    grid.Grid.search_layers = grid.Grid.search_layers_scipy
    grid.Grid.near = grid.Grid.near_numpy
    geometry.segments_clear = geometry.segments_clear_numpy
    geometry.Body.clear = geometry.Body.clear_numpy
    geometry.Body.gaps = geometry.Body.gaps_numpy
    planner._Planner._pair_classes = planner._Planner._pair_classes_numpy
    planner._Planner._disk_gaps = planner._Planner._disk_gaps_numpy
    kernels.trace_clearance = trace_clearance


def main() -> None:
    runs = {r.run_id: r for r in load_study("hard", {"policy": "planner"}).runs}
    specs = [runs[r] for r in RUNS]
    plan_all(specs[:1])  # load the compiled loops
    fast, t_fast = plan_all(specs)
    numpy_definitions()
    slow, t_slow = plan_all(specs)
    same = all(np.array_equal(fast[k].trace, slow[k].trace) and np.array_equal(fast[k].events, slow[k].events)
               for k in fast)
    rows = [f"| {k} | {fast[k].switches} | {t_slow[k]:.2f} | {t_fast[k]:.2f} | {t_slow[k] / t_fast[k]:.2f}x |"
            for k in RUNS]
    total = sum(t_slow.values()) / sum(t_fast.values())
    text = "\n".join([
        "# Planner: compiled grid loops against their NumPy definitions (benchmarks/bench_planner.py)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; CPU time "
        "(`time.process_time`) of `plan()` per instance, one process.",
        "",
        "| run | moves | NumPy s | compiled s | speed-up |",
        "|---|---|---|---|---|",
        *rows,
        "",
        f"Total: {sum(t_slow.values()):.1f} s -> {sum(t_fast.values()):.1f} s ({total:.2f}x). "
        f"Same plans (trace and events, bit for bit): {same}.",
        "",
    ])
    out = HERE / "planner.md"
    old = out.read_text(encoding="utf-8") if out.exists() else ""
    rest = old[old.find("\n# ", 1) + 1:] if "\n# " in old else ""  # the sections other benchmarks write
    out.write_text(text + ("\n" + rest if rest else ""), encoding="utf-8")
    print(text)
    if not same:
        raise SystemExit("the compiled loops changed a plan")


if __name__ == "__main__":
    main()
