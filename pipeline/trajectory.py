"""What a run produced, in one vocabulary for the engine, the planner, the sinks and the analysis.

A run is a trace (logged states) plus switch events, with a few summary numbers. Both the
reactive engine and the planning baseline return a :class:`RunResult`; the sinks turn it into
tables and recordings. The codes in :class:`Mode`, :class:`Reason` and :class:`Cause` are the
compiled kernels' own (``pipeline.engine.kernels`` keeps numba-visible copies; a test holds
the two together), and the trace's column layout is known here and nowhere else: read it
through :class:`Trace`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pipeline.model.problem import Problem


class Mode(IntEnum):
    """The automaton's state s (the paper's three controllers) plus a terminal state."""

    NEXT = 0
    MATE = 1
    MOVE = 2
    DONE = 3


class Reason(IntEnum):
    """Why a transition fired (events table ``reason``)."""

    START = 0
    SELECTED = 1
    MATED = 2
    MATE_BLOCKED = 3
    MOVE_BLOCKED = 4
    MOVE_NO_PROGRESS = 5
    ASSEMBLED = 6
    FIXED_POINT = 7
    SWITCH_BUDGET = 8
    STEP_BUDGET = 9
    RELAXED = 10
    MATE_RETRY = 11


class Cause(IntEnum):
    """How a continuous segment ended (events table ``cause``)."""

    NONE = 0
    CRITICAL = 1
    STALLED = 2
    CLEARANCE = 3
    CONTACT = 4
    SEGMENT_BUDGET = 5
    NO_GRADIENT = 6


# The names the tables use, indexed by code.
MODES = ("next-part", "mate-part", "move-part", "done")
REASONS = tuple(r.name.lower() for r in Reason)
CAUSES = ("", "critical_point", "stalled", "clearance", "contact", "segment_budget", "no_gradient")
TERMINATIONS = ("assembled", "fixed_point", "switch_budget", "step_budget")

EVENT_COLUMNS = ("step", "t", "from_mode", "to_mode", "part", "reason", "cause")

# trace layout: step, t, mode, active part, robot x/y, part i x/y ..., potential, clearance
_HEAD = 6
_ROBOT = slice(4, 6)


def trace_columns(n_parts: int) -> list[str]:
    """Column names of a trace of ``n_parts`` parts (the states table's, after ``run_id``)."""
    cols = ["step", "t", "mode", "active_part", "robot_x", "robot_y"]
    for i in range(n_parts):
        cols += [f"part{i}_x", f"part{i}_y"]
    return cols + ["potential", "clearance"]


def event_columns(events: np.ndarray) -> dict[str, np.ndarray]:
    """The columns of an events array by name (views)."""
    return {name: events[:, i] for i, name in enumerate(EVENT_COLUMNS)}


def state_columns(n_parts: int) -> list[str]:
    """The states table's columns: ``run_id`` then the trace's."""
    return ["run_id", *trace_columns(n_parts)]


class Trace:
    """Named views of a trace array (no copies): the only reader of its column layout."""

    def __init__(self, array: np.ndarray):
        self.array = array

    @property
    def n_parts(self) -> int:
        return (self.array.shape[1] - _HEAD - 2) // 2

    @property
    def rows(self) -> int:
        return self.array.shape[0]

    @property
    def step(self) -> np.ndarray:
        return self.array[:, 0]

    @property
    def t(self) -> np.ndarray:
        return self.array[:, 1]

    @property
    def mode(self) -> np.ndarray:
        return self.array[:, 2]

    @property
    def active(self) -> np.ndarray:
        return self.array[:, 3]

    @property
    def robot(self) -> np.ndarray:
        """(rows, 2) robot centres."""
        return self.array[:, _ROBOT]

    @property
    def parts_flat(self) -> np.ndarray:
        """(rows, 2N) part centres, x0 y0 x1 y1 ...: the configuration b in R^{2N}."""
        return self.array[:, _HEAD : _HEAD + 2 * self.n_parts]

    @property
    def parts(self) -> np.ndarray:
        """(rows, N, 2) part centres."""
        return self.parts_flat.reshape(self.rows, self.n_parts, 2)

    @property
    def potential(self) -> np.ndarray:
        return self.array[:, -2]

    @property
    def clearance(self) -> np.ndarray:
        return self.array[:, -1]

    @staticmethod
    def build(step: np.ndarray, t: np.ndarray, mode: np.ndarray, active: np.ndarray, robot: np.ndarray,
              parts: np.ndarray, potential: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """A trace array from its columns (``parts`` as (rows, N, 2) or (rows, 2N))."""
        rows = len(step)
        return np.column_stack([step, t, mode, active, robot, np.reshape(parts, (rows, -1)), potential,
                                clearance]).astype(np.float64)


def initial_error(problem: Problem) -> float:
    """|b(0) - d|, the paper's normaliser of path lengths (NaN when the parts start on their goals)."""
    d0 = float(np.linalg.norm(problem.starts - problem.goals))
    return d0 if d0 > 0 else float("nan")


def assembly_error(parts: np.ndarray, problem: Problem) -> float:
    """|b - d| in R^{2N}: the paper's positioning inaccuracy pi, for parts of shape (N, 2)."""
    return float(np.linalg.norm(parts - problem.goals))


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
        trace: logged states, shape (rows, 8 + 2N), columns as in ``trace_columns``; read it
            through ``states``.
        events: switch events, shape (rows, 7), columns as in ``EVENT_COLUMNS``.
        failure: why a run that was not assembled ended, in words a method can say more
            precisely than ``termination`` (the planner: ``infeasible: <check> ...``,
            ``budget: moves``, ``budget: time``, ``budget: work``, ``stuck: ...``); empty when
            the method says nothing more (runs.parquet then derives it from ``termination``,
            see :func:`failure_reason`).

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
    failure: str = ""

    @classmethod
    def from_paths(cls, problem: Problem, *, termination: str, steps: int, switches: int, robot_path: float,
                   part_path: float, t_final: float, pi_budget: float, evaluations: int, trace: np.ndarray,
                   events: np.ndarray, failure: str = "") -> RunResult:
        """Fill in the paper's metrics (npl, rpl, pi) from the raw path lengths and the trace."""
        d0 = initial_error(problem)
        return cls(
            termination=termination, steps=steps, switches=switches, robot_path=robot_path,
            part_path=part_path, t_final=t_final, npl=part_path / d0, rpl=robot_path / d0,
            pi=assembly_error(Trace(trace[-1:]).parts[0], problem), pi_budget=pi_budget,
            evaluations=evaluations, trace=trace, events=events, failure=failure,
        )

    @property
    def states(self) -> Trace:
        return Trace(self.trace)

    @property
    def success(self) -> bool:
        return self.termination == "assembled"

    @property
    def final_parts(self) -> np.ndarray:
        return Trace(self.trace[-1:]).parts[0]

    @property
    def final_robot(self) -> np.ndarray:
        return self.states.robot[-1]

    @property
    def message(self) -> str:
        """A sentence a person can read."""
        what = {
            "assembled": "assembled: every part is within the goal tolerance",
            "fixed_point": "stopped at a fixed point: no part can make progress (goal not reached)",
            "switch_budget": "stopped: the switch budget is spent",
            "step_budget": "stopped: the integration-step budget is spent",
        }[self.termination]
        if self.failure:
            what = f"{self.termination}: {self.failure}"
        return f"{what} after {self.switches} switches and {self.steps} steps (pi = {self.pi:.3g})"


def failure_reason(termination: str, failure: str = "", infeasible_check: str = "") -> str:
    """Why a run was not assembled, one string for every method (runs.parquet ``failure_reason``):
    empty for an assembled run; else the method's own ``failure`` if it gave one; else
    ``infeasible: <check>`` when the feasibility check proved the instance infeasible; else
    from the termination (``budget: switches``, ``budget: steps``, ``stuck: fixed point``).
    """
    if termination == "assembled":
        return ""
    if failure:
        return failure
    if infeasible_check:
        return f"infeasible: {infeasible_check}"
    return {"switch_budget": "budget: switches", "step_budget": "budget: steps",
            "fixed_point": "stuck: fixed point"}.get(termination, termination)


def clearance(problem: Problem, robot: np.ndarray, parts: np.ndarray, mated: np.ndarray) -> np.ndarray:
    """The safety margin of each state: the smallest gap over part pairs, robot-part pairs
    (except the part the robot tows, ``mated``; -1 for none) and body-wall pairs.

    ``robot`` is (rows, 2), ``parts`` (rows, N, 2); negative means the safety property is violated.
    """
    box, R, rho = problem.box, np.asarray(problem.radii), problem.robot_radius

    def walls(xy: np.ndarray, rad: np.ndarray | float) -> np.ndarray:
        return np.minimum.reduce([xy[..., 0] - box[0], box[1] - xy[..., 0], xy[..., 1] - box[2],
                                  box[3] - xy[..., 1]]) - rad

    gap = walls(robot, rho)
    rp = np.linalg.norm(robot[:, None, :] - parts, axis=2) - rho - R[None, :]
    mated = np.asarray(mated, dtype=np.int64)
    towing = np.flatnonzero(mated >= 0)
    rp[towing, mated[towing]] = np.inf
    gap = np.minimum(gap, rp.min(axis=1, initial=np.inf))
    gap = np.minimum(gap, walls(parts, R[None, :]).min(axis=1, initial=np.inf))
    n = parts.shape[1]
    if n > 1:
        i, j = np.triu_indices(n, 1)
        pp = np.linalg.norm(parts[:, i] - parts[:, j], axis=2) - R[i] - R[j]
        gap = np.minimum(gap, pp.min(axis=1))
    return gap
