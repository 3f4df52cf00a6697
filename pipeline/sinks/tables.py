"""Parquet tables: the ground truth every number in the study is computed from.

Per study directory ``runs/<study>/``:

- ``runs.parquet``: one row per run (metrics, termination, parameters, problem).
- ``bodies.parquet``: one row per run and body (robot, part0..partN-1).
- ``events.parquet``: every switch event.
- ``states/<run_id>.parquet``: the logged states of one run (the folder reads as one
  dataset: ``pd.read_parquet("states")``).

All files are written atomically (temporary name, then rename), so a reader never sees a
half-written table under its final name.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.engine.simulate import CAUSES, MODES, REASONS, RunResult, trace_columns
from pipeline.model.feasibility import feasibility
from pipeline.model.generator import goal_density, workspace_fill
from pipeline.model.study import RunSpec

MODE_TYPE = pd.CategoricalDtype(list(MODES))
REASON_TYPE = pd.CategoricalDtype(list(REASONS))
CAUSE_TYPE = pd.CategoricalDtype(list(CAUSES))


def run_row(spec: RunSpec, res: RunResult) -> dict:
    """The run's row of runs.parquet: identity, outcome, metrics, then every input."""
    p = spec.problem
    row = {
        "run_id": spec.run_id,
        "study": spec.study,
        "point": spec.point,
        "goal": spec.goal,
        "config": spec.config,
        "seed": spec.seed,
        "log10_beta": spec.log10_beta,
        "goal_density": goal_density(p.goals, p.radii),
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
        "initial_error": float(np.linalg.norm(p.starts - p.goals)),
        "t_final": res.t_final,
        "min_clearance": float(res.trace[:, -1].min()),
        "states_rows": int(res.trace.shape[0]),
    }
    row.update(spec.params.as_dict())
    row.update({
        "ws_xmin": p.box[0], "ws_xmax": p.box[1], "ws_ymin": p.box[2], "ws_ymax": p.box[3],
        "robot_radius": p.robot_radius,
        "robot_start_x": p.robot_start[0], "robot_start_y": p.robot_start[1],
    })
    # issue 10: the benchmark's dimensions and the feasibility verdict (added after every
    # existing column, so no existing value changes)
    verdict = feasibility(p, spec.params.goal_tol, spec.params.mate_tol)
    row.update({
        "fill": workspace_fill(p),
        "layout": spec.layout,
        "feasibility": verdict.verdict,
        "feasibility_check": verdict.check,
    })
    return row


def bodies_frame(spec: RunSpec) -> pd.DataFrame:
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


def events_frame(spec: RunSpec, res: RunResult) -> pd.DataFrame:
    ev = res.events
    return pd.DataFrame({
        "run_id": spec.run_id,
        "step": ev[:, 0].astype(np.int64),
        "t": ev[:, 1],
        "from_mode": pd.Categorical.from_codes(ev[:, 2].astype(int), dtype=MODE_TYPE),
        "to_mode": pd.Categorical.from_codes(ev[:, 3].astype(int), dtype=MODE_TYPE),
        "part": ev[:, 4].astype(np.int64),
        "reason": pd.Categorical.from_codes(ev[:, 5].astype(int), dtype=REASON_TYPE),
        "cause": pd.Categorical.from_codes(ev[:, 6].astype(int), dtype=CAUSE_TYPE),
    })


def states_frame(spec: RunSpec, res: RunResult) -> pd.DataFrame:
    cols = trace_columns(spec.problem.n_parts)
    tr = res.trace
    df = pd.DataFrame(tr, columns=cols)
    df.insert(0, "run_id", spec.run_id)
    df["step"] = df["step"].astype(np.int64)
    df["mode"] = pd.Categorical.from_codes(tr[:, 2].astype(int), dtype=MODE_TYPE)
    df["active_part"] = df["active_part"].astype(np.int64)
    return df


# ---------------------------------------------------------------------------- writing


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_target(path: Path) -> Path:
    """A temporary file beside ``path`` with the permissions a plain open() would give
    (mkstemp makes it owner-only)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, 0o666 & ~_umask())
    os.close(fd)
    return Path(tmp)


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    """Write atomically: a crash leaves the old file or none, never half a file."""
    tmp = _atomic_target(path)
    try:
        table = pa.Table.from_pandas(df, preserve_index=False)
        pq.write_table(table, tmp, compression="zstd")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes(content: bytes, path: Path) -> None:
    tmp = _atomic_target(path)
    try:
        tmp.write_bytes(content)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(text: str, path: Path) -> None:
    write_bytes(text.encode("utf-8"), path)


def read_table(path: Path) -> pd.DataFrame:
    """Read a table, turning a missing or corrupt file into a one-line InputError."""
    from pipeline.errors import InputError

    if not path.exists():
        raise InputError(f"{path}: missing (run `disk-assembly simulate` first)")
    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise InputError(f"{path}: not a readable Parquet table ({str(exc).splitlines()[0]})") from None
