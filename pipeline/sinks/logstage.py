"""The log stage: (re)build a study's recordings from its Parquet tables, without simulating.

``plan_log`` reads and checks everything up front (so bad input fails before any work);
``log_run`` builds one recording in a worker through the same builder ``simulate`` streams
with (:func:`pipeline.sinks.recording.build_recording`).

Freshness: every recording carries digests of the tables it was built from (its ``source``
property). ``check_fresh`` compares them with the study's tables as they are now, so ``view``
and the other readers refuse a recording left over from other tables (another experiment, an
older layout) with the command that rebuilds it; ``write_manifest`` lists every recording with
its digests (the DVC log stage's declared output, so its hash changes with the tables).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pandas as pd

from pipeline import io
from pipeline.errors import InputError
from pipeline.sinks.recording import (
    EVENT_FIELDS,
    LAYOUT,
    DamagedRecording,
    build_recording,
    python_value,
    read_source,
    source_digests,
)
from pipeline.trajectory import state_columns

_COLUMNS = {
    "runs.parquet": {"run_id", "study", "goal_tol", "ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"},
    "bodies.parquet": {"run_id", "body", "radius", "goal_x", "goal_y"},
    "events.parquet": {"run_id", "step", "t", *EVENT_FIELDS},
}


@dataclasses.dataclass(frozen=True)
class LogTask:
    """One recording to rebuild: the run's rows from the study tables and where its states are."""

    run_id: str
    run: dict[str, Any]
    bodies: pd.DataFrame
    events: pd.DataFrame
    states_path: Path
    path: Path


def _read(path: Path, what: str) -> pd.DataFrame:
    df = io.read_table(path)
    missing = sorted(_COLUMNS.get(what, set()) - set(df.columns))
    if missing:
        raise InputError(f"{path}: not a {what} table of this project (no column {', '.join(missing)})")
    return df


def plan_log(study_dir: Path, run_ids: list[str] | None = None, out_dir: Path | None = None, *,
             require_states: bool = True) -> list[LogTask]:
    """The recordings ``disk-assembly log`` (re)builds, checked before any work starts.

    Everything a run's recording needs is read here except its states table, which is read
    by the worker that builds the recording (``require_states=False``: a missing one is no error).
    """
    if not (study_dir / "runs.parquet").exists():
        raise io.no_tables(study_dir)
    runs = _read(study_dir / "runs.parquet", "runs.parquet")
    bodies = _read(study_dir / "bodies.parquet", "bodies.parquet")
    events_path = study_dir / "events.parquet"
    events = _read(events_path, "events.parquet") if len(runs) else pd.DataFrame()
    known = runs["run_id"].astype(str).tolist()
    if run_ids:
        bad = [r for r in run_ids if r not in set(known)]
        if bad:
            some = ", ".join(known[:5]) + (", ..." if len(known) > 5 else "")
            raise InputError(f"--run {bad[0]}: no such run in {study_dir / 'runs.parquet'} ({some})")
    chosen = run_ids or known
    out = out_dir or study_dir / "recordings"
    by_body = dict(tuple(bodies.groupby("run_id", sort=False)))
    by_event = dict(tuple(events.groupby("run_id", sort=False))) if len(events) else {}
    rows = runs.set_index(runs["run_id"].astype(str), drop=False)
    tasks = []
    for rid in chosen:
        states_path = study_dir / "states" / f"{rid}.parquet"
        if require_states and not states_path.exists():
            raise InputError(f"{states_path}: missing (simulated with --no-states, or deleted), so there is "
                             "nothing to record (run the `simulate` or `sweep` that wrote it again with --states)")
        if rid not in by_body:
            raise InputError(f"{study_dir / 'bodies.parquet'}: no bodies for run {rid}")
        row = {k: python_value(v) for k, v in rows.loc[rid].to_dict().items()}
        ev = by_event.get(rid, events.iloc[:0]).reset_index(drop=True)
        tasks.append(LogTask(rid, row, by_body[rid].reset_index(drop=True), ev, states_path, out / f"{rid}.rrd"))
    return tasks


def log_run(task: LogTask) -> str:
    """Rebuild one recording from the tables (runs in a worker); returns the run id."""
    states = io.read_table(task.states_path)
    n = int((task.bodies["body"] != "robot").sum())
    missing = sorted(set(state_columns(n)) - {"run_id"} - set(states.columns))
    if missing:
        raise InputError(f"{task.states_path}: not a states table of run {task.run_id} "
                         f"(no column {', '.join(missing[:3])})")
    build_recording(task.run, task.bodies, states, task.events, task.path)
    return task.run_id


LEFTOVER = "not a run of runs.parquet"  # a reason of stale_recordings that `log` cannot mend
LEFTOVER_HINT = "delete it, or move it out of recordings/"


def rebuild_hint(study_dir: Path, run_id: str) -> str:
    return f"disk-assembly log {study_dir} --run {run_id}"


def expected_source(task: LogTask) -> dict[str, Any]:
    """The ``source`` property a recording of ``task`` built from today's tables would carry."""
    states = io.read_table(task.states_path) if task.states_path.exists() else None
    return source_digests(task.run, task.bodies, states, task.events)


def staleness(path: Path, task: LogTask) -> str | None:
    """Why the recording at ``path`` does not match ``task``'s tables, or None if it does."""
    try:
        have = read_source(path)
    except DamagedRecording as exc:
        return f"it cannot be read ({str(exc).split(' (', 1)[-1].rstrip(')')})"
    if have is None:
        return "it carries no digest of its tables (built by an older version)"
    want = expected_source(task)
    if have.get("layout") != LAYOUT:
        return f"its content layout is {have.get('layout')}, this version writes {LAYOUT}"
    if have.get("runs") != want["runs"]:
        return "its run's row in runs.parquet, bodies or events differ from the tables it was built from"
    if want["states"] is not None and have.get("states") != want["states"]:
        return f"{task.states_path} differs from the states table it was built from"
    return None


def study_of(path: Path) -> Path | None:
    """The study directory a recording file belongs to (``STUDY/recordings/RUN.rrd``), if any."""
    d = path.resolve().parent
    return d.parent if d.name == "recordings" and (d.parent / "runs.parquet").exists() else None


def check_fresh(path: Path) -> None:
    """Refuse (one line) a recording of a study directory that no longer matches its tables.

    A recording outside any study directory (a copied file, a ``compare`` output) has no tables
    to be checked against and passes.
    """
    study_dir = study_of(path)
    if study_dir is None:
        return
    rid = path.stem
    runs = io.read_table(study_dir / "runs.parquet")
    if rid not in set(runs["run_id"].astype(str)):
        raise InputError(f"{path}: stale: run {rid} is not in {study_dir / 'runs.parquet'} (a leftover of other "
                         f"tables, which `disk-assembly log` does not remove: {LEFTOVER_HINT})")
    (task,) = plan_log(study_dir, [rid], require_states=False)
    why = staleness(path, task)
    if why is not None:
        raise InputError(f"{path}: stale: {why}; rebuild it with `{rebuild_hint(study_dir, rid)}`")


def manifest_lines(recordings_dir: Path) -> list[str]:
    """One line per recording (sorted by name): its file name and the digests it carries."""
    lines = []
    for p in sorted(recordings_dir.glob("*.rrd"), key=lambda q: q.name.encode()):
        src = read_source(p) or {}
        lines.append(f"{p.name} layout={src.get('layout')} runs={src.get('runs')} states={src.get('states')}")
    return lines


def write_manifest(recordings_dir: Path, path: Path) -> None:
    """The log stage's declared output: every recording with its digests (changes with the tables)."""
    io.write_text("".join(line + "\n" for line in manifest_lines(recordings_dir)), path)


def stale_recordings(study_dir: Path) -> list[tuple[str, str]]:
    """(run id, why) of every recording in ``study_dir/recordings`` not matching the study's tables."""
    paths = sorted((study_dir / "recordings").glob("*.rrd"))
    runs = io.read_table(study_dir / "runs.parquet")
    known = set(runs["run_id"].astype(str))
    stale = [(p.stem, LEFTOVER) for p in paths if p.stem not in known]
    tasks = plan_log(study_dir, [p.stem for p in paths if p.stem in known], require_states=False) if known else []
    for task in tasks:
        why = staleness(task.path, task)
        if why is not None:
            stale.append((task.run_id, why))
    return stale
