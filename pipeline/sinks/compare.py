"""Several runs in one recording, side by side: ``disk-assembly compare``.

One viewer layout shows only the active recording, so the runs to compare go into one new
recording, each re-rooted under an entity root of its own (``/<label>/world/...``) with Rerun's
chunk API: the runs' own recordings are read and their chunks renamed, not rebuilt. The
blueprint has one workspace view per run side by side, the potentials and the clearances of all
runs overlaid in two plots (each run in its own colour, named after it), and every run's mode
and active-part lanes. ``align`` picks the shared timeline: ``step`` or ``sim_time`` (as
recorded), or ``progress`` (the fraction of each run done, in 1/10000, added to every chunk).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk, RrdReader

from pipeline import io
from pipeline.errors import InputError
from pipeline.sinks.recording import (
    APPLICATION_ID,
    ROBOT,
    SERIES,
    SIM_TIME,
    STEP,
    file_stream,
    python_value,
    unreadable,
)

ALIGN = ("step", "sim_time", "progress")
PROGRESS = "progress"
PROGRESS_SCALE = 10_000  # progress timeline: fraction of the run done, in 1/10000
PALETTE = [(255, 140, 0), (80, 200, 255), (230, 80, 200), (120, 220, 90), (255, 230, 80), (170, 130, 255),
           (255, 100, 100), (60, 170, 150)]


@dataclasses.dataclass(frozen=True)
class Member:
    """One run of a comparison: its label (entity root), recording and row of runs.parquet."""

    label: str
    path: Path
    run: dict[str, Any]


def entity_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "run"


def unique_labels(labels: Sequence[str]) -> list[str]:
    out: list[str] = []
    for lab in labels:
        name, k = entity_name(lab), 2
        while name in out:
            name, k = f"{entity_name(lab)}_{k}", k + 1
        out.append(name)
    return out


def runs_row(study_dir: Path, run_id: str) -> dict[str, Any]:
    runs = io.read_table(study_dir / "runs.parquet")
    row = runs[runs["run_id"].astype(str) == run_id]
    return {k: python_value(v) for k, v in row.iloc[0].to_dict().items()} if len(row) else {"run_id": run_id}


def members_by(study_dir: Path, instance: str, by: str) -> list[tuple[str, str]]:
    """(label, run id) of every run of ``instance`` (``goal-start``, e.g. ``a-07``) in a study or
    sweep directory, one per value of the runs.parquet column ``by`` (e.g. ``policy``)."""
    runs = io.read_table(study_dir / "runs.parquet")
    if by not in runs.columns:
        raise InputError(f"--by {by}: no such column in {study_dir / 'runs.parquet'} (e.g. policy, k3, point)")
    ids = runs["run_id"].astype(str)
    pick = runs[(ids == instance) | ids.str.fullmatch(rf"p\d+-{re.escape(instance)}")]
    if pick.empty:
        raise InputError(f"--run {instance}: no run of that instance in {study_dir / 'runs.parquet'} "
                         "(an instance is GOAL-START, e.g. a-07)")
    values = pick[by].astype(str).tolist()
    labels = [f"{v} ({p})" if values.count(v) > 1 else v
              for v, p in zip(values, pick["point"].astype(str) if "point" in pick else values, strict=True)]
    return list(zip(labels, pick["run_id"].astype(str).tolist(), strict=True))


def _progress(steps: np.ndarray, first: int, last: int) -> np.ndarray:
    span = max(last - first, 1)
    return np.round(PROGRESS_SCALE * (steps - first) / span).astype(np.int64)


def rerooted_chunks(member: Member, root: str, align: str) -> list[Chunk]:
    """The member's recording chunks under ``/root`` (its properties left out); with
    ``align="progress"`` every temporal chunk also gets the ``progress`` timeline."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # our recordings have no footer: RrdReader says so
            chunks = RrdReader(member.path).stream().drop(content="/__properties/**").to_chunks()
    except Exception as exc:  # noqa: BLE001 - Rerun's reader raises a bare RuntimeError for a damaged file
        raise unreadable(member.path, exc) from None
    if align == PROGRESS:
        steps = [ch.to_record_batch().column(STEP).to_numpy() for ch in chunks if not ch.is_static]
        first = min(int(s.min()) for s in steps if len(s))
        last = max(int(s.max()) for s in steps if len(s))
        out = []
        for ch in chunks:
            if not ch.is_static:
                rb = ch.to_record_batch()
                rb = rb.drop_columns([c for c in rb.schema.names if c.startswith("rerun.controls.RowId")])
                prog = _progress(rb.column(STEP).to_numpy(), first, last)
                rb = rb.append_column(PROGRESS, pa.array(prog, pa.int64()))
                (ch,) = Chunk.from_record_batch(rb, index=[STEP, SIM_TIME, PROGRESS], entity_path=ch.entity_path)
            out.append(ch)
        chunks = out
    return [ch.with_entity_path(f"/{root}{ch.entity_path}") for ch in chunks]


def _box(run: dict[str, Any]) -> rrb.VisualBounds2D | None:
    try:
        xmin, xmax, ymin, ymax = (float(run[k]) for k in ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"))
    except (KeyError, TypeError, ValueError):
        return None
    m = 0.03 * max(xmax - xmin, ymax - ymin)
    return rrb.VisualBounds2D(x_range=[xmin - m, xmax + m], y_range=[ymin - m, ymax + m])


def blueprint(members: Sequence[Member], roots: Sequence[str], align: str) -> rrb.Blueprint:
    """A workspace per run side by side over the overlaid series, the lanes and the events."""
    timelines = (STEP, SIM_TIME, PROGRESS) if align == PROGRESS else (STEP, SIM_TIME)
    trail_range = rrb.VisibleTimeRanges([
        rrb.VisibleTimeRange(tl, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative())
        for tl in timelines])
    whole_run = rrb.TimeAxis(view_range=rrb.TimeRange(start=rr.TimeRangeBoundary.infinite(),
                                                      end=rr.TimeRangeBoundary.infinite()))
    workspaces = [rrb.Spatial2DView(name=m.label, origin=f"/{r}/world", visual_bounds=_box(m.run),
                                    overrides={f"/{r}/world/trails/robot": trail_range,
                                               f"/{r}/world/trails/parts": trail_range})
                  for m, r in zip(members, roots, strict=True)]
    robots = [f"/{r}{ROBOT}" for r in roots]
    plots = [rrb.TimeSeriesView(name=name, origin="/", contents=robots, axis_x=whole_run,
                                defaults=[rr.SeriesLines.from_fields(
                                    visible_series=[k == i for k in range(len(SERIES))])])
             for i, name in enumerate(("Active potential", "Smallest clearance"))]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*workspaces),
            rrb.Horizontal(
                rrb.Vertical(*plots),
                rrb.Vertical(
                    rrb.StateTimelineView(name="Mode / active part", origin="/",
                                          contents=[f"/{r}/status/**" for r in roots]),
                    rrb.TextLogView(name="Switch events", origin="/", contents=[f"/{r}/events" for r in roots]),
                ),
                column_shares=[3, 2],
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=align, state="collapsed", play_state="following"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def build_compare(members: Sequence[Member], out: Path, align: str = "step") -> list[str]:
    """Write the comparison recording to ``out`` (atomically); returns the entity roots."""
    if align not in ALIGN:
        raise InputError(f"--align {align}: expected one of {', '.join(ALIGN)}")
    if len(members) < 2:
        raise InputError("compare: give at least two runs")
    labels = [m.label for m in members]  # a run given twice: its views and series told apart, "a-00 (2)"
    members = [dataclasses.replace(m, label=f"{m.label} ({labels[:k + 1].count(m.label)})")
               if labels.count(m.label) > 1 and labels[:k].count(m.label) else m for k, m in enumerate(members)]
    roots = unique_labels([m.label for m in members])
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=re.sub(r"[^A-Za-z0-9_-]", "-", "compare_" + "_".join(roots)))
    rec.set_log_time_enabled(False)
    with file_stream(rec, out, blueprint(members, roots, align)):
        rec.send_recording_name("compare: " + ", ".join(m.label for m in members))
        rec.send_property("compare", rr.AnyValues(
            roots=pa.array([roots]), recordings=pa.array([[str(m.path) for m in members]]),
            align=pa.array([align])))
        for k, (m, root) in enumerate(zip(members, roots, strict=True)):
            rec.send_chunks(rerooted_chunks(m, root, align))
            color = PALETTE[k % len(PALETTE)]
            # the run's name and colour on its series (logged after its own static series style, so it wins)
            rec.log(f"{root}{ROBOT}", rr.SeriesLines(names=[f"{m.label}: {s}" for s in SERIES], colors=[color, color]),
                    static=True)
    return roots
