"""Parquet tables: the ground truth every number in the study is computed from.

Per study directory ``runs/<study>/``:

- ``runs.parquet``: one row per run (metrics, termination, parameters, problem).
- ``bodies.parquet``: one row per run and body (robot, part0..partN-1).
- ``events.parquet``: every switch event.
- ``states/<run_id>.parquet``: the logged states of one run (the folder reads as one
  dataset: ``pd.read_parquet("states")``).

All files are written atomically (:mod:`pipeline.io`), so a reader never sees a half-written
table under its final name.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from pipeline.model.feasibility import Verdict, feasibility
from pipeline.model.generator import goal_density, workspace_fill
from pipeline.model.study import RunSpec
from pipeline.trajectory import CAUSES, MODES, REASONS, RunResult, event_columns, failure_reason, state_columns

if TYPE_CHECKING:  # pandas is imported where a frame is built: a worker that returns rows never loads it
    import pandas as pd


@functools.cache
def category(name: str) -> pd.CategoricalDtype:
    """The categorical type of an events or states column (``mode``, ``reason``, ``cause``)."""
    import pandas as pd

    return pd.CategoricalDtype(list({"mode": MODES, "reason": REASONS, "cause": CAUSES}[name]))


def run_row(spec: RunSpec, res: RunResult) -> dict:
    """The run's row of runs.parquet: identity, outcome, metrics, then every input."""
    p = spec.problem
    inst = _instance(spec)
    row = {
        "run_id": spec.run_id,
        "study": spec.study,
        "point": spec.point,
        "goal": spec.goal,
        "config": spec.config,
        "seed": spec.seed,
        "log10_beta": inst.log10_beta,
        "goal_density": inst.goal_density,
        "n_parts": p.n_parts,
        "success": res.success,
        "termination": res.termination,
        "steps": res.steps,
        "switches": res.switches,
        "npl": res.npl,
        "rpl": res.rpl,
        "pi": res.pi,
        "pi_budget": res.pi_budget,
        "robot_path": res.robot_path,
        "part_path": res.part_path,
        "initial_error": inst.initial_error,
        "t_final": res.t_final,
        "min_clearance": float(res.states.clearance.min()),
        "states_rows": res.states.rows,
    }
    row.update(spec.params.as_dict())
    row.update({
        "ws_xmin": p.box[0], "ws_xmax": p.box[1], "ws_ymin": p.box[2], "ws_ymax": p.box[3],
        "robot_radius": p.robot_radius,
        "robot_start_x": p.robot_start[0], "robot_start_y": p.robot_start[1],
    })
    # issue 10: the benchmark's dimensions and the feasibility verdict (added after every
    # existing column, so no existing value changes)
    verdict = inst.verdict
    row.update({
        "fill": inst.fill,
        "layout": spec.layout,
        "feasibility": verdict.verdict,
        "feasibility_check": verdict.check,
        # why a run was not assembled ("" if it was): the method's own words, else the proof of
        # infeasibility, else the termination ("failure" is taken: analysis derives it as 0/1)
        "failure_reason": failure_reason(res.termination, res.failure, verdict.check if verdict.infeasible else ""),
    })
    return row


class _Instance(NamedTuple):
    log10_beta: float
    goal_density: float
    initial_error: float
    fill: float
    verdict: Verdict


_INSTANCES: dict[tuple, _Instance] = {}


def instance_key(spec: RunSpec) -> tuple:
    """What the instance columns of a run's row depend on: the problem and two tolerances."""
    p, q = spec.problem, spec.params
    return (p.box.tobytes(), p.robot_radius, p.robot_start.tobytes(), p.radii.tobytes(), p.starts.tobytes(),
            p.goals.tobytes(), q.goal_tol, q.mate_tol)


def _instance(spec: RunSpec) -> _Instance:
    """The row's columns that depend on the instance alone, once per instance and process (a
    sweep runs each instance at every grid point; the feasibility check costs milliseconds, the
    rest of the row microseconds)."""
    key = instance_key(spec)
    if key not in _INSTANCES:
        if len(_INSTANCES) > 4096:
            _INSTANCES.clear()
        p, q = spec.problem, spec.params
        _INSTANCES[key] = _Instance(spec.log10_beta, goal_density(p.goals, p.radii),
                                    float(np.linalg.norm(p.starts - p.goals)), workspace_fill(p),
                                    feasibility(p, q.goal_tol, q.mate_tol))
    return _INSTANCES[key]


def bodies_frame(spec: RunSpec) -> pd.DataFrame:
    import pandas as pd

    p = spec.problem
    n = p.n_parts
    return pd.DataFrame({
        "run_id": [spec.run_id] * (n + 1),
        "body": ["robot"] + [f"part{i}" for i in range(n)],
        "radius": np.r_[p.robot_radius, p.radii],
        "start_x": np.r_[p.robot_start[0], p.starts[:, 0]],
        "start_y": np.r_[p.robot_start[1], p.starts[:, 1]],
        "goal_x": np.r_[np.nan, p.goals[:, 0]],
        "goal_y": np.r_[np.nan, p.goals[:, 1]],
    })


def bodies_record(spec: RunSpec) -> dict[str, list]:
    """``bodies_frame`` as plain lists (what a run's checkpoint holds): no pandas per run."""
    p = spec.problem
    n = p.n_parts
    robot = np.asarray(p.robot_start, dtype=float).tolist()
    starts, goals = np.asarray(p.starts, dtype=float).T.tolist(), np.asarray(p.goals, dtype=float).T.tolist()
    return {  # lists joined, not np.r_ (a fifth of a millisecond a run): the same floats
        "run_id": [spec.run_id] * (n + 1),
        "body": ["robot"] + [f"part{i}" for i in range(n)],
        "radius": [float(p.robot_radius), *np.asarray(p.radii, dtype=float).tolist()],
        "start_x": [robot[0], *starts[0]],
        "start_y": [robot[1], *starts[1]],
        "goal_x": [float("nan"), *goals[0]],
        "goal_y": [float("nan"), *goals[1]],
    }


def events_record(spec: RunSpec, res: RunResult) -> dict[str, list]:
    """``events_frame`` as plain lists with the categories as names (what a checkpoint holds)."""
    ev = event_columns(res.events)
    rows = len(res.events)

    def names(col: str, vocabulary: tuple[str, ...]) -> list[str]:
        return [vocabulary[c] for c in ev[col].astype(np.int64).tolist()]

    return {
        "run_id": [spec.run_id] * rows,
        "step": ev["step"].astype(np.int64).tolist(),
        "t": ev["t"].tolist(),
        "from_mode": names("from_mode", MODES),
        "to_mode": names("to_mode", MODES),
        "part": ev["part"].astype(np.int64).tolist(),
        "reason": names("reason", REASONS),
        "cause": names("cause", CAUSES),
    }


def events_frame(spec: RunSpec, res: RunResult) -> pd.DataFrame:
    import pandas as pd

    ev = event_columns(res.events)
    return pd.DataFrame({
        "run_id": spec.run_id,
        "step": ev["step"].astype(np.int64),
        "t": ev["t"],
        "from_mode": pd.Categorical.from_codes(ev["from_mode"].astype(int), dtype=category("mode")),
        "to_mode": pd.Categorical.from_codes(ev["to_mode"].astype(int), dtype=category("mode")),
        "part": ev["part"].astype(np.int64),
        "reason": pd.Categorical.from_codes(ev["reason"].astype(int), dtype=category("reason")),
        "cause": pd.Categorical.from_codes(ev["cause"].astype(int), dtype=category("cause")),
    })


def states_frame(spec: RunSpec, res: RunResult) -> pd.DataFrame:
    import pandas as pd

    cols = state_columns(spec.problem.n_parts)
    df = pd.DataFrame(res.trace, columns=cols[1:])
    df.insert(0, "run_id", spec.run_id)
    df["step"] = df["step"].astype(np.int64)
    df["mode"] = pd.Categorical.from_codes(res.states.mode.astype(int), dtype=category("mode"))
    df["active_part"] = df["active_part"].astype(np.int64)
    return df
