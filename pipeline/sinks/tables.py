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
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from pipeline.model.feasibility import Verdict, feasibility
from pipeline.model.generator import goal_density, workspace_fill
from pipeline.model.study import RunSpec
from pipeline.trajectory import (
    CAUSES,
    EVENT_COLUMNS,
    MODES,
    REASONS,
    RunResult,
    event_columns,
    failure_reason,
    state_columns,
)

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


def events_record(spec: RunSpec, res: RunResult) -> dict[str, Any]:
    """The run's events as its checkpoint holds them: the engine's events array as bytes
    (little-endian float64, a row per event, the columns of ``EVENT_COLUMNS``, the categories
    as their codes). Bytes cross process boundaries and pack into a checkpoint at once; as
    lists of numbers and names, a run's hundred-odd events cost the worker, the pickling and
    the parent a Python object each (a 600-run sweep's 84 000 events: ``benchmarks/scale.md``).
    """
    ev = np.ascontiguousarray(res.events, dtype="<f8").reshape(-1, len(EVENT_COLUMNS))
    return {"rows": int(ev.shape[0]), "data": ev.tobytes()}


def events_table(run_ids: list[str], records: list[dict[str, Any]]) -> pd.DataFrame:
    """The events of some runs (each one's ``events_record``, in the order of ``run_ids``) as
    one frame: the same frame, column for column and bit for bit, as ``events_frame`` of each
    run concatenated. Records of the list format checkpoints held before 2026-12-21 (a column
    of names or numbers each) are read as well, so a study begun with an older version resumes."""
    import pandas as pd

    if not records:
        return pd.DataFrame()
    arrays = [_events_array(r) for r in records]
    rows = np.fromiter((len(a) for a in arrays), np.int64, len(arrays))
    ev = np.concatenate(arrays)
    col = {name: ev[:, i] for i, name in enumerate(EVENT_COLUMNS)}
    empty = len(ev) == 0  # as the lists did: object columns, the categories still categorical

    def codes(name: str, kind: str) -> pd.Categorical:
        return pd.Categorical.from_codes(col[name].astype(np.int8), dtype=category(kind))

    return pd.DataFrame({
        "run_id": [] if empty else np.repeat(np.array(run_ids, dtype=object), rows),
        "step": [] if empty else col["step"].astype(np.int64),
        "t": [] if empty else col["t"],
        "from_mode": codes("from_mode", "mode"),
        "to_mode": codes("to_mode", "mode"),
        "part": [] if empty else col["part"].astype(np.int64),
        "reason": codes("reason", "reason"),
        "cause": codes("cause", "cause"),
    })


_VOCABULARY = {"from_mode": MODES, "to_mode": MODES, "reason": REASONS, "cause": CAUSES}


def _events_array(record: dict[str, Any]) -> np.ndarray:
    """A checkpoint's events as the engine's array, from either format."""
    if "data" in record:
        return np.frombuffer(record["data"], dtype="<f8").reshape(-1, len(EVENT_COLUMNS))
    out = np.empty((len(record.get("run_id", ())), len(EVENT_COLUMNS)))
    for i, name in enumerate(EVENT_COLUMNS):
        values = record[name]
        if name in _VOCABULARY:
            code = {v: c for c, v in enumerate(_VOCABULARY[name])}
            values = [code[v] for v in values]
        out[:, i] = values
    return out


def event_rows(record: dict[str, Any]) -> int:
    """How many events an ``events_record`` (of either format) holds."""
    return int(record["rows"]) if "rows" in record else len(record.get("run_id", ()))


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
