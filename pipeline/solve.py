"""The one place that dispatches a run to its method: the reactive engine, its sequenced
executive (a discrete order executed by the same controllers) or the planner.

Both take a Problem and Params and return a :class:`~pipeline.trajectory.RunResult`, so
everything above this module (runner, sinks, analysis) treats them alike. Read it like the
policy registry (:mod:`pipeline.model.policies`): ``Params.method`` names an entry here.
"""

from __future__ import annotations

from collections.abc import Callable

from pipeline.baseline import plan
from pipeline.engine.sequencer import sequenced
from pipeline.engine.simulate import simulate
from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.trajectory import RunResult

METHODS: dict[str, Callable[[Problem, Params], RunResult]] = {
    "reactive": simulate,
    "planner": plan,
    "sequenced": sequenced,
}


def solve(problem: Problem, params: Params | None = None) -> RunResult:
    """Run ``problem`` with the method its parameters name (``params.method``)."""
    p = params or Params()
    return METHODS[p.method](problem, p)
