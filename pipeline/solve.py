"""The one place that dispatches a run to its method: the reactive engine, its sequenced
executive (a discrete order executed by the same controllers) or the planner.

Both take a Problem and Params and return a :class:`~pipeline.trajectory.RunResult`, so
everything above this module (runner, sinks, analysis) treats them alike. Read it like the
policy registry (:mod:`pipeline.model.policies`): ``Params.method`` names an entry here.
"""

from __future__ import annotations

from collections.abc import Callable

from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.trajectory import RunResult

# Each method is imported on its first run: the planner and the sequencer pull in scipy.ndimage
# and scipy.sparse (~0.25 s), which a study of reactive runs never needs.


def _reactive(problem: Problem, params: Params) -> RunResult:
    from pipeline.engine.simulate import simulate

    return simulate(problem, params)


def _planner(problem: Problem, params: Params) -> RunResult:
    from pipeline.baseline.planner import plan

    return plan(problem, params)


def _sequenced(problem: Problem, params: Params) -> RunResult:
    from pipeline.engine.sequencer import sequenced

    return sequenced(problem, params)


METHODS: dict[str, Callable[[Problem, Params], RunResult]] = {
    "reactive": _reactive,
    "planner": _planner,
    "sequenced": _sequenced,
}


def solve(problem: Problem, params: Params | None = None) -> RunResult:
    """Run ``problem`` with the method its parameters name (``params.method``)."""
    p = params or Params()
    return METHODS[p.method](problem, p)
