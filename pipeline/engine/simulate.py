"""The engine's Python face: run one Problem with one Params, get a RunResult.

Pure: no files, no Rerun, no progress bars. Sinks and executors wrap it.
"""

from __future__ import annotations

import numpy as np

from pipeline.engine import kernels as K
from pipeline.model.params import NEXT_PART_RULES, VARIANTS, Params
from pipeline.model.problem import Problem
from pipeline.trajectory import REASONS, RunResult

# Settings fields that are not Params fields of the same name, and how they are derived
_DERIVED = {
    "variant": lambda p, n: VARIANTS.index(p.variant),
    "rule": lambda p, n: NEXT_PART_RULES.index(p.next_part),
    "pi_budget_switches": lambda p, n: p.pi_budget_switches_per_part * n,
}


def settings(params: Params, n_parts: int) -> K.Settings:
    """The kernels' parameter record: Params' fields by name, the enumerations as codes."""
    values = {name: _DERIVED[name](params, n_parts) if name in _DERIVED else getattr(params, name)
              for name in K.Settings._fields}
    return K.Settings(**values)


def simulate(problem: Problem, params: Params | None = None) -> RunResult:
    """Run the hybrid automaton on ``problem`` until it terminates (the ``reactive`` method;
    :func:`pipeline.solve.solve` runs whichever method the parameters name)."""
    p = params or Params()
    if p.method != "reactive":
        raise ValueError(f"simulate runs the reactive method, not {p.method!r}: use pipeline.solve.solve")
    K.start_numba()
    trace, events, summary = K.run_automaton(
        np.ascontiguousarray(problem.box),
        problem.robot_radius,
        np.ascontiguousarray(problem.robot_start),
        np.ascontiguousarray(problem.radii),
        np.ascontiguousarray(problem.starts),
        np.ascontiguousarray(problem.goals),
        settings(p, problem.n_parts),
    )
    return summary_result(problem, trace, events, K.summary_of(summary))


def summary_result(problem: Problem, trace: np.ndarray, events: np.ndarray, summary: K.Summary) -> RunResult:
    """The RunResult of a kernel run (or of the sequenced executive, which logs the same way)."""
    return RunResult.from_paths(
        problem,
        termination=REASONS[summary.termination],
        steps=summary.steps,
        switches=summary.switches,
        robot_path=summary.robot_path,
        part_path=summary.part_path,
        t_final=summary.t_final,
        pi_budget=summary.pi_budget,
        evaluations=summary.evaluations,
        trace=trace,
        events=events,
    )
