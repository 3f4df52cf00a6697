"""The planning baseline (issue 6): a sequential planner for the reactive scheme's instances.

``plan(problem)`` returns a :class:`~pipeline.engine.simulate.RunResult` like
``simulate(problem)``, so both are logged, tabulated and replayed the same way.
"""

from pipeline.baseline.planner import plan

__all__ = ["plan"]
