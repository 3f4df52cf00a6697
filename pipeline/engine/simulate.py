"""The engine's Python face: run one Problem with one Params, get a RunResult.

Pure: no files, no Rerun, no progress bars. Sinks and executors wrap it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.engine import kernels as K
from pipeline.model.params import NEXT_PART_RULES, VARIANTS, Params
from pipeline.model.problem import Problem

MODES = ("next-part", "mate-part", "move-part", "done")
REASONS = (
    "start",
    "selected",
    "mated",
    "mate_blocked",
    "move_blocked",
    "move_no_progress",
    "assembled",
    "fixed_point",
    "switch_budget",
    "step_budget",
    "relaxed",
    "mate_retry",
)
CAUSES = ("", "critical_point", "stalled", "clearance", "contact", "segment_budget", "no_gradient")
TERMINATIONS = ("assembled", "fixed_point", "switch_budget", "step_budget")


@dataclass(frozen=True, eq=False)
class RunResult:
    """What one run produced.

    Attributes:
        termination: why the run ended (``assembled``, ``fixed_point``, ``switch_budget``,
            ``step_budget``); ``success`` is ``termination == "assembled"``.
        steps: integration steps taken.
        switches: next-part selections (each starts one mate-part attempt).
        robot_path: length of the robot's path.
        part_path: length of the parts' path in R^{2N} (one part moves at a time).
        t_final: simulated time (arc length of the normalised flows).
        npl, rpl, pi: the paper's metrics (section 3.1): path lengths normalised by
            |b(0) - d|, and |b(t_f) - d|.
        pi_budget: |b - d| after ``pi_budget_switches_per_part * N`` switches (or at the end).
        evaluations: potential-gradient evaluations (the integrator's cost).
        trace: logged states, shape (rows, 8 + 2N), columns as in ``trace_columns``.
        events: switch events, shape (rows, 7): step, t, from, to, part, reason, cause.

    """

    termination: str
    steps: int
    switches: int
    robot_path: float
    part_path: float
    t_final: float
    npl: float
    rpl: float
    pi: float
    pi_budget: float
    evaluations: int
    trace: np.ndarray
    events: np.ndarray

    @property
    def success(self) -> bool:
        return self.termination == "assembled"

    @property
    def final_parts(self) -> np.ndarray:
        return self.trace[-1, 6:-2].reshape(-1, 2)

    @property
    def final_robot(self) -> np.ndarray:
        return self.trace[-1, 4:6]

    @property
    def message(self) -> str:
        """A sentence a person can read."""
        what = {
            "assembled": "assembled: every part is within the goal tolerance",
            "fixed_point": "stopped at a fixed point: no part can make progress (goal not reached)",
            "switch_budget": "stopped: the switch budget is spent",
            "step_budget": "stopped: the integration-step budget is spent",
        }[self.termination]
        return f"{what} after {self.switches} switches and {self.steps} steps (pi = {self.pi:.3g})"


def trace_columns(n_parts: int) -> list[str]:
    cols = ["step", "t", "mode", "active_part", "robot_x", "robot_y"]
    for i in range(n_parts):
        cols += [f"part{i}_x", f"part{i}_y"]
    return cols + ["potential", "clearance"]


def simulate(problem: Problem, params: Params | None = None) -> RunResult:
    """Run the hybrid automaton on ``problem`` until it terminates."""
    p = params or Params()
    if p.method == "planner":
        from pipeline.baseline import plan

        return plan(problem, p)
    n = problem.n_parts
    if p.method == "sequenced":
        from pipeline.engine.sequencer import run_sequenced

        trace, events, summary = run_sequenced(problem, p)
        return _result(problem, trace, events, summary)
    trace, events, summary = K.run_automaton(
        np.ascontiguousarray(problem.box),
        problem.robot_radius,
        np.ascontiguousarray(problem.robot_start),
        np.ascontiguousarray(problem.radii),
        np.ascontiguousarray(problem.starts),
        np.ascontiguousarray(problem.goals),
        p.k1,
        p.k2,
        p.k3,
        p.k3_anneal,
        p.k3_clear,
        p.k2_retry,
        p.goal_tol,
        p.mate_tol,
        p.progress_min,
        p.h_init,
        p.h_min,
        p.h_max,
        p.atol,
        p.dtol,
        p.stall_window,
        p.stall_dist,
        p.switch_budget,
        p.max_steps,
        p.max_segment_steps,
        VARIANTS.index(p.variant),
        NEXT_PART_RULES.index(p.next_part),
        p.log_arc,
        p.log_rel,
        p.log_all,
        p.pi_budget_switches_per_part * n,
    )
    return _result(problem, trace, events, summary)


def _result(problem: Problem, trace: np.ndarray, events: np.ndarray, summary: np.ndarray) -> RunResult:
    n = problem.n_parts
    d0 = float(np.linalg.norm(problem.starts - problem.goals))
    d0 = d0 if d0 > 0 else float("nan")
    final = trace[-1, 6 : 6 + 2 * n].reshape(n, 2)
    reason = REASONS[int(summary[0])]
    return RunResult(
        termination=reason,
        steps=int(summary[1]),
        switches=int(summary[2]),
        robot_path=float(summary[3]),
        part_path=float(summary[4]),
        t_final=float(summary[5]),
        npl=float(summary[4]) / d0,
        rpl=float(summary[3]) / d0,
        pi=float(np.linalg.norm(final - problem.goals)),
        pi_budget=float(summary[6]),
        evaluations=int(summary[7]),
        trace=trace,
        events=events,
    )
