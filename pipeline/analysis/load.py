"""Read a study directory's tables for analysis (never the recordings: they are not reproducible).

Every problem with the input (not a directory, a missing or unreadable table, a table of
the wrong shape) becomes one ``InputError`` naming the file, so ``disk-assembly analyse``
and the notebooks fail with one line instead of a pandas traceback.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from pipeline import io
from pipeline.errors import InputError
from pipeline.io import read_table
from pipeline.trajectory import trace_columns

# The columns analysis relies on; anything else in the tables is carried along untouched.
RUNS_COLUMNS = ("run_id", "goal", "config", "log10_beta", "n_parts", "success", "termination", "switches",
                "npl", "rpl", "pi", "pi_budget")
BODIES_COLUMNS = ("run_id", "body", "radius", "start_x", "start_y", "goal_x", "goal_y")
EVENTS_COLUMNS = ("run_id", "step", "t", "from_mode", "to_mode", "part", "reason", "cause")
STATES_COLUMNS = tuple(trace_columns(0))  # plus part{i}_x/_y for each part


def _require(df: pd.DataFrame, columns: tuple[str, ...], path: Path) -> pd.DataFrame:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (not a table written by this version?)")
    return df


@dataclass
class StudyTables:
    """The tables of one study directory; states are read per run, on demand."""

    directory: Path
    runs: pd.DataFrame
    bodies: pd.DataFrame
    events: pd.DataFrame
    _states: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        if "study" in self.runs.columns and len(self.runs):
            return str(self.runs["study"].iloc[0])
        return self.directory.name

    def run(self, run_id: str) -> pd.Series:
        """The runs.parquet row of one run."""
        rows = self.runs[self.runs["run_id"] == run_id]
        if rows.empty:
            raise InputError(f"run {run_id}: not in {self.directory / 'runs.parquet'}")
        return rows.iloc[0]

    def has_states(self, run_id: str) -> bool:
        """Whether the run's states table was written (not with ``simulate --no-states``)."""
        return (self.directory / "states" / f"{run_id}.parquet").exists()

    def states(self, run_id: str) -> pd.DataFrame:
        """The logged states of one run (``states/<run_id>.parquet``), sorted by step."""
        self.run(run_id)
        if run_id not in self._states:
            path = self.directory / "states" / f"{run_id}.parquet"
            df = _require(read_table(path), STATES_COLUMNS, path)
            self._states[run_id] = df.sort_values("step", ignore_index=True)
        return self._states[run_id]

    def run_bodies(self, run_id: str) -> pd.DataFrame:
        """The bodies of one run: the robot first, then part0..partN-1."""
        self.run(run_id)
        return self.bodies[self.bodies["run_id"] == run_id].reset_index(drop=True)

    def run_events(self, run_id: str) -> pd.DataFrame:
        self.run(run_id)
        return self.events[self.events["run_id"] == run_id].reset_index(drop=True)


def read_study(directory: Path | str) -> StudyTables:
    """Read runs, bodies and events of ``directory`` (e.g. ``runs/paper``)."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"{d}: not a directory (expected a study directory such as runs/paper)")
    if not (d / "runs.parquet").exists():
        raise io.no_tables(d)
    runs = _require(read_table(d / "runs.parquet"), RUNS_COLUMNS, d / "runs.parquet")
    if runs.empty:
        raise InputError(f"{d / 'runs.parquet'}: holds no runs")
    dup = runs["run_id"][runs["run_id"].duplicated()]
    if len(dup):
        raise InputError(f"{d / 'runs.parquet'}: run_id {dup.iloc[0]} appears twice")
    bodies = _require(read_table(d / "bodies.parquet"), BODIES_COLUMNS, d / "bodies.parquet")
    events = read_table(d / "events.parquet")
    if len(events):
        _require(events, EVENTS_COLUMNS, d / "events.parquet")
    return StudyTables(d, runs, bodies, events)
