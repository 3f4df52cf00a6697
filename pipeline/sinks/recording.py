"""Rerun recordings: one ``.rrd`` per run, built from the run's table-shaped data.

The Parquet tables are the ground truth; a recording is a view of them. ``build_recording``
takes exactly the frames ``pipeline.sinks.tables`` produces (the run's row of runs.parquet,
its bodies rows, its states and its events) and is the only code that logs to Rerun, so a
recording streamed right after a run is simulated (``write_run_recording``) and one rebuilt
later from the tables (``disk-assembly log``) hold the same content by construction.

Content of a recording (application id ``disk_assembly``, recording id ``<study>_<run_id>``, shown
as ``<study>/<run_id>``;
timelines ``step`` (integration step) and ``sim_time`` (simulated time, rounded to 2^16 ns), no
wall clock):

- ``/world``: the workspace outline, goal ghosts, parts (the active part in its mode's
  colour, assembled parts green), the robot, and the trails of robot and parts (the blueprint
  shows them from the start up to the time cursor).
- ``/world/robot`` also carries the two series, ``Scalars`` [active potential, smallest
  clearance] at every logged state; the two plot views show one each (``visible_series``).
- ``/status/mode``, ``/status/active_part``: state lanes, as logged in the states table (a
  switch shows at the first logged state after it; the event log has the exact step).
- ``/events``: the switch-event log (TextLog) plus its fields as columns.
- recording properties ``run``, ``params``, ``problem``: the run's row of runs.parquet;
  ``source``: what the recording was built from (``layout``, the content layout's version, and
  digests of the run's tables, :func:`source_digests`), so a recording that no longer matches
  its study's tables is found (``pipeline.sinks.logstage.check_fresh``).

Size (layout 2, ~300 KB a run on the paper study, from ~700 KB): a row costs 32 bytes of row id
and timelines per entity, more than its data, so the robot's position and both series share one
row per state; a trail is a polyline per stretch of about its body's radius, logged at its
last point (what is not drawn yet lies under the body's disk, drawn over it) and simplified
within 0.01 (Douglas-Peucker), instead of one segment per state (which stored every position
twice); ``sim_time`` is rounded so that LZ4 compresses it; the file has no footer (a chunk
manifest of ~110 KB, for random access, which the viewer does not need).

Per-step data goes through ``send_columns``: one call per entity, no per-row Python. Each
part is its own entity, sent only at the rows where it moves or changes colour (one part
moves at a time), and a latest-at query gives every row back. Per-body constants are static
and never share a component with temporal data (static would shadow it). Positions are float32
in Rerun; the float64 ground truth stays in Parquet.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import re
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numba import njit

from pipeline import io
from pipeline.errors import InputError
from pipeline.model.params import Params
from pipeline.model.study import RunSpec
from pipeline.sinks import tables
from pipeline.sinks.rrd_framing import without_footer
from pipeline.trajectory import MODES, RunResult

APPLICATION_ID = "disk_assembly"
STEP = "step"
SIM_TIME = "sim_time"
SIM_TIME_QUANTUM = 2**16  # ns

MODE_COLORS = {  # RGBA; the active part takes its mode's colour
    "next-part": (80, 140, 255, 255),
    "mate-part": (255, 190, 30, 255),
    "move-part": (235, 60, 60, 255),
    "done": (70, 190, 90, 255),
}
SERIES = {"active potential": (255, 140, 0), "smallest clearance": (80, 200, 255)}  # on the robot entity
ROBOT = "/world/robot"
PART_COLOR = (150, 150, 150, 255)
ASSEMBLED_COLOR = (70, 190, 90, 255)
GOAL_COLOR = (70, 190, 90, 70)
ROBOT_COLOR = (235, 235, 235, 255)
ROBOT_TRAIL_COLOR = (120, 170, 255, 110)
PART_TRAIL_COLOR = (255, 150, 60, 255)
ROBOT_TRAIL_RADIUS = 0.12
PART_TRAIL_RADIUS = 0.3
TRAIL_MARGIN = 0.05  # of a trail hidden under its body, besides the trail's half width
TRAIL_TOLERANCE = 0.01  # a trail point is dropped if the drawn line passes within this of it
WARN_REASONS = {"mate_blocked", "move_blocked", "move_no_progress"}
END_REASONS = {"fixed_point", "switch_budget", "step_budget"}
EVENT_FIELDS = ("from_mode", "to_mode", "part", "reason", "cause")
NO_PART = "none"
LAYOUT = 2  # the content layout's version: bump it when what a recording holds changes
SOURCE = "source"  # the recording property group naming what a recording was built from

_PARAM_KEYS = tuple(f.name for f in dataclasses.fields(Params))
_PROBLEM_KEYS = ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax", "robot_radius", "robot_start_x", "robot_start_y")


def recording_id(study: str, run_id: str) -> str:
    """Explicit and stable: the same run always gets the same id (workers must not share one).
    Only letters, digits, ``-`` and ``_``: the catalog server (``serve``) renames any other id
    ("Application ID requires migration": ``/`` and ``.`` are both renamed)."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", f"{study}_{run_id}")


def recording_name(study: str, run_id: str) -> str:
    """What the viewer lists a recording as."""
    return f"{study}/{run_id}"


@functools.lru_cache(maxsize=64)  # one a workspace: building it is ~1 ms of a recording's ~35
def blueprint(box: tuple[float, float, float, float] | None = None, *, recordings_list: bool = False) -> rrb.Blueprint:
    """The default layout: workspace | potential, clearance, mode lanes, switch events.

    ``recordings_list``: the left panel (the recordings loaded, and the layout) expanded, for
    several runs in one viewer (``view STUDY_DIR``); a recording's own layout keeps it collapsed.

    ``box`` is the workspace (xmin, xmax, ymin, ymax) the 2-D view is framed on. The time panel
    follows the newest data, so a file opens at the end of the run (the whole trail) and a
    live stream shows the latest state.
    """
    # trails: everything from the start up to the time cursor, on either timeline
    trail_range = rrb.VisibleTimeRanges([
        rrb.VisibleTimeRange(tl, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative())
        for tl in (STEP, SIM_TIME)])
    whole_run = rrb.TimeAxis(view_range=rrb.TimeRange(start=rr.TimeRangeBoundary.infinite(),
                                                      end=rr.TimeRangeBoundary.infinite()))
    bounds = None
    if box is not None:
        xmin, xmax, ymin, ymax = box
        m = 0.03 * max(xmax - xmin, ymax - ymin)
        bounds = rrb.VisualBounds2D(x_range=[xmin - m, xmax + m], y_range=[ymin - m, ymax + m])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="Workspace", origin="/world", visual_bounds=bounds,
                              overrides={"/world/trails/robot": trail_range, "/world/trails/parts": trail_range}),
            rrb.Vertical(
                # one series each: both are logged on the robot entity (one row per state, not three)
                *[rrb.TimeSeriesView(name=name, origin="/", contents=ROBOT, axis_x=whole_run,
                                     defaults=[rr.SeriesLines.from_fields(
                                         visible_series=[k == i for k in range(len(SERIES))])])
                  for i, name in enumerate(("Active potential", "Smallest clearance"))],
                rrb.StateTimelineView(name="Mode / active part", origin="/status"),
                rrb.TextLogView(name="Switch events", origin="/events"),
                row_shares=[2, 2, 1.4, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=STEP, state="collapsed", play_state="following"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="expanded" if recordings_list else "collapsed"),
    )


def python_value(v: Any) -> Any:
    """A plain Python scalar: runs.parquet read back gives numpy scalars, a fresh row Python ones."""
    return v.item() if isinstance(v, np.generic) else v


def _canonical_value(v: Any) -> Any:
    v = python_value(v)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return float(v).hex()  # an int read back as float (a column with gaps) hashes the same
    return str(v)


def _hash_frame(h: Any, df: pd.DataFrame) -> None:
    """Feed a frame's values into ``h``, independent of column order and of categorical vs string."""
    h.update(f"rows={len(df)}".encode())
    for c in sorted(c for c in df.columns if c != "run_id"):
        col = df[c]
        h.update(f"|{c}:".encode())
        if isinstance(col.dtype, pd.CategoricalDtype) or col.dtype == object or pd.api.types.is_string_dtype(col):
            h.update("\x1f".join(map(str, _strings(col))).encode())
        else:
            a = col.to_numpy(np.float64)
            h.update(np.where(np.isnan(a), np.nan, a).tobytes())  # one NaN bit pattern


def source_digests(run: Mapping[str, Any], bodies: pd.DataFrame, states: pd.DataFrame | None,
                   events: pd.DataFrame) -> dict[str, Any]:
    """What a recording is built from, as digests: ``runs`` (the run's row of runs.parquet, its
    bodies and events rows) and ``states`` (its states table; None if ``states`` is None),
    plus the content ``layout``. The same whether the frames are fresh or read back from Parquet.
    """
    h = hashlib.sha256(json.dumps({k: _canonical_value(v) for k, v in sorted(run.items())
                                   if _canonical_value(v) is not None}, sort_keys=True).encode())
    _hash_frame(h, bodies)
    _hash_frame(h, events)
    out: dict[str, Any] = {"layout": LAYOUT, "runs": h.hexdigest()[:20], "states": None}
    if states is not None:
        hs = hashlib.sha256()
        _hash_frame(hs, states)
        out["states"] = hs.hexdigest()[:20]
    return out


class DamagedRecording(InputError):
    """A file under a recording's name that Rerun cannot read through (cut off, corrupted, not an RRD)."""


def unreadable(path: Path, exc: BaseException) -> DamagedRecording:
    return DamagedRecording(f"{path}: not a readable Rerun recording ({str(exc).strip().splitlines()[0]})")


def read_source(path: Path) -> dict[str, Any] | None:
    """The ``source`` property of a recording file (None if it has none: built by an older version).
    Raises DamagedRecording for a file Rerun's reader fails on (Rerun raises a bare RuntimeError)."""
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for ch in RrdReader(path).stream().filter(content=f"/__properties/{SOURCE}"):
                rb = ch.to_record_batch()
                got = {k: rb.column(k)[0].as_py() for k in ("layout", "runs", "states") if k in rb.schema.names}
                return {k: v[0] if isinstance(v, list) else v for k, v in got.items()}
    except Exception as exc:  # noqa: BLE001 - any reader failure means a damaged file
        raise unreadable(path, exc) from None
    return None


def _box(run: Mapping[str, Any]) -> tuple[float, float, float, float]:
    return tuple(float(run[k]) for k in ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"))  # type: ignore[return-value]


def _index(steps: np.ndarray, t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(STEP, sequence=np.asarray(steps, dtype=np.int64)),
            rr.TimeColumn(SIM_TIME, duration=sim_time_ns(t))]


def sim_time_ns(t: np.ndarray) -> np.ndarray:
    """The ``sim_time`` timeline: t in nanoseconds, rounded to SIM_TIME_QUANTUM (2^16 ns, 6.6e-5 in
    t) so that its low bytes are zero and the file's LZ4 compresses the column (~4 % of a file)."""
    q = SIM_TIME_QUANTUM
    return (np.round(np.asarray(t, dtype=np.float64) * (1e9 / q)).astype(np.int64) * q).astype("timedelta64[ns]")


def _strings(col: pd.Series) -> np.ndarray:
    """Labels of a categorical (fresh frame) or string (read back) column, without astype."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        cats = np.asarray(col.cat.categories, dtype=object)
        codes = col.cat.codes.to_numpy()
        return np.where(codes >= 0, cats[np.maximum(codes, 0)], "")
    return col.fillna("").to_numpy(dtype=object)


def _strips(points: np.ndarray, offsets: np.ndarray) -> pa.Array:
    """Polylines as a LineStrip2D arrow array: strip k is ``points[offsets[k]:offsets[k+1]]``
    (float32 (m, 2); rerun's own path loops in Python)."""
    pts = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(points, np.float32).reshape(-1)), 2)
    strips = pa.ListArray.from_arrays(pa.array(np.asarray(offsets, dtype=np.int32)), pts)
    return strips.cast(rr.components.LineStrip2DBatch._ARROW_DATATYPE)


def trail_breaks(xy: np.ndarray, hidden: float) -> np.ndarray:
    """Where a trail is cut into strips: indices 0 = b_0 < b_1 < ... = last of the path ``xy``.

    Strip k (points b_{k-1}..b_k) is logged at b_k, so at any moment the drawn trail ends at
    the last break, less than ``hidden`` of path length behind the body: with ``hidden`` below
    the body's radius (less the trail's width) that part lies under the body's disk, which is
    drawn over its trail, and the view shows the same as one segment per row would.
    """
    n = len(xy)
    if n <= 1 or hidden <= 0:
        return np.arange(n)
    length = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    return _breaks(length, float(hidden))


@njit(cache=True)
def _breaks(length: np.ndarray, hidden: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.empty(len(length), dtype=np.int64)
    out[0], k, b = 0, 1, 0
    n = len(length)
    while b < n - 1:
        nb = int(np.searchsorted(length, length[b] + hidden))
        b = min(max(nb, b + 1), n - 1)
        out[k] = b
        k += 1
    return out[:k]


@njit(cache=True)
def _simplify(xy: np.ndarray, breaks: np.ndarray, tol: float) -> np.ndarray:  # pragma: no cover - compiled
    keep = np.zeros(len(xy), dtype=np.bool_)
    stack = np.empty((len(xy) + 1, 2), dtype=np.int64)
    for j in range(len(breaks)):
        keep[breaks[j]] = True
    for j in range(len(breaks) - 1):
        top = 0
        stack[0, 0], stack[0, 1] = breaks[j], breaks[j + 1]
        top = 1
        while top > 0:
            top -= 1
            a, b = stack[top, 0], stack[top, 1]
            if b - a < 2:
                continue
            dx, dy = xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1]
            norm = np.hypot(dx, dy)
            far, k = -1.0, a + 1
            for i in range(a + 1, b):
                rx, ry = xy[i, 0] - xy[a, 0], xy[i, 1] - xy[a, 1]
                d = abs(rx * dy - ry * dx) / norm if norm > 0 else np.hypot(rx, ry)
                if d > far:
                    far, k = d, i
            if far > tol:
                keep[k] = True
                stack[top, 0], stack[top, 1] = a, k
                stack[top + 1, 0], stack[top + 1, 1] = k, b
                top += 2
    return keep


def simplify(xy: np.ndarray, breaks: np.ndarray, tol: float) -> np.ndarray:
    """Which points of the polyline ``xy`` Douglas-Peucker keeps at tolerance ``tol``, run between
    consecutive ``breaks`` (always kept): every dropped point is within ``tol`` of the drawn line."""
    return _simplify(np.ascontiguousarray(xy, dtype=np.float64), np.asarray(breaks, dtype=np.int64), float(tol))


def _trail_strips(xy: np.ndarray, breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (float32) and offsets of the strips between consecutive ``breaks`` (the first: a
    dot), each simplified within TRAIL_TOLERANCE (far below the trail's width)."""
    kept = np.flatnonzero(simplify(xy, breaks, TRAIL_TOLERANCE))
    lo = np.searchsorted(kept, breaks[:-1])
    lengths = np.searchsorted(kept, breaks[1:]) - lo + 1  # strip k: kept[lo[k]] .. the next break
    offsets = np.r_[0, 2, 2 + np.cumsum(lengths)]
    within = np.arange(offsets[-1] - 2) - np.repeat(offsets[1:-1] - 2, lengths)
    idx = np.r_[0, 0, kept[np.repeat(lo, lengths) + within]]
    return xy[idx].astype(np.float32), offsets


def _event_texts(ev: dict[str, np.ndarray]) -> tuple[list[str], list[str]]:
    texts, levels = [], []
    for f, to, part, reason, cause in zip(*(ev[c] for c in EVENT_FIELDS), strict=True):
        who = f"part{part}" if part >= 0 else NO_PART
        texts.append(f"{reason}: {f} -> {to}, {who}" + (f" ({cause})" if cause else ""))
        levels.append("ERROR" if reason in END_REASONS else "WARN" if reason in WARN_REASONS else "INFO")
    return texts, levels


def _log_content(rec: rr.RecordingStream, run: Mapping[str, Any], bodies: pd.DataFrame,
                 states: pd.DataFrame, events: pd.DataFrame) -> None:
    run = {k: python_value(v) for k, v in run.items()}
    is_robot = (bodies["body"] == "robot").to_numpy()
    n = int((~is_robot).sum())
    radii = bodies["radius"].to_numpy(np.float64)[~is_robot].astype(np.float32)
    goals64 = np.column_stack([bodies["goal_x"].to_numpy(np.float64)[~is_robot],
                               bodies["goal_y"].to_numpy(np.float64)[~is_robot]])
    robot_radius = float(bodies["radius"].to_numpy(np.float64)[is_robot][0])

    # --- properties: the run's row of runs.parquet, in three groups
    rec.send_recording_name(recording_name(run["study"], run["run_id"]))
    params = {k: run[k] for k in _PARAM_KEYS if k in run}
    problem = {k: run[k] for k in _PROBLEM_KEYS if k in run}
    rest = {k: v for k, v in run.items() if k not in params and k not in problem and v is not None}
    for name, group in (("run", rest), ("params", params), ("problem", problem)):
        rec.send_property(name, rr.AnyValues(**{k: pa.array([v]) for k, v in group.items()}))
    src = source_digests(run, bodies, states, events)
    rec.send_property(SOURCE, rr.AnyValues(layout=pa.array([src["layout"]], pa.int64()),
                                           runs=pa.array([src["runs"]]), states=pa.array([src["states"]])))

    # --- static: what does not change over a run (draw order: workspace, goals, trails, parts, robot)
    xmin, xmax, ymin, ymax = _box(run)
    box = [[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]
    static = [
        ("world/workspace", rr.LineStrips2D([box], colors=[90, 90, 90], radii=0.15, draw_order=1)),
        ("world/goals", rr.Points2D(goals64.astype(np.float32), radii=radii, colors=[GOAL_COLOR], draw_order=2,
                                    labels=[f"g{i}" for i in range(n)], show_labels=False)),
        *[(f"world/parts/p{i}", rr.Points2D.from_fields(radii=radii[i : i + 1], labels=f"p{i}", draw_order=20))
          for i in range(n)],
        ("world/robot", rr.Points2D.from_fields(radii=robot_radius, colors=[ROBOT_COLOR], labels="robot",
                                                draw_order=30)),
        ("world/trails/robot", rr.LineStrips2D.from_fields(radii=ROBOT_TRAIL_RADIUS, colors=[ROBOT_TRAIL_COLOR],
                                                          draw_order=10)),
        ("world/trails/parts", rr.LineStrips2D.from_fields(radii=PART_TRAIL_RADIUS, colors=[PART_TRAIL_COLOR],
                                                          draw_order=11)),
        ("world/robot", rr.SeriesLines(names=list(SERIES), colors=list(SERIES.values()))),
        ("status/mode", rr.StateConfiguration(values=list(MODES), colors=[MODE_COLORS[m] for m in MODES])),
        ("status/active_part", rr.StateConfiguration(values=[NO_PART, *[f"part{i}" for i in range(n)]])),
    ]
    for entity, archetype in static:
        rec.log(entity, archetype, static=True)

    # --- per logged state: one send_columns per entity and component, no per-row Python
    steps = states["step"].to_numpy(np.int64)
    t = states["t"].to_numpy(np.float64)
    rows = len(steps)
    idx = _index(steps, t)
    xy = np.empty((rows, n, 2), dtype=np.float64)
    for i in range(n):
        xy[:, i, 0] = states[f"part{i}_x"].to_numpy(np.float64)
        xy[:, i, 1] = states[f"part{i}_y"].to_numpy(np.float64)
    xy32 = xy.astype(np.float32)
    robot_xy = np.column_stack([states["robot_x"].to_numpy(np.float64),
                                states["robot_y"].to_numpy(np.float64)]).astype(np.float32)
    mode = _strings(states["mode"])
    mode_code = pd.Index(list(MODES)).get_indexer(mode)
    active = states["active_part"].to_numpy(np.int64)

    # parts: one entity each, sent only at the rows where its position or colour changes (one
    # part moves at a time); a latest-at query gives every row back
    colors = np.empty((rows, n, 4), dtype=np.uint8)
    colors[:] = PART_COLOR
    colors[np.linalg.norm(xy - goals64[None], axis=2) <= float(run["goal_tol"])] = ASSEMBLED_COLOR
    has = active >= 0
    mode_rgba = np.array([MODE_COLORS[m] for m in MODES], dtype=np.uint8)
    colors[np.flatnonzero(has), active[has]] = mode_rgba[mode_code[has]]
    first = np.ones((1, n), dtype=bool)
    moved = np.vstack([first, np.any(xy32[1:] != xy32[:-1], axis=2)])
    recolored = np.vstack([first, np.any(colors[1:] != colors[:-1], axis=2)])
    for i in range(n):  # one chunk per part: position and colour at every row where either changes
        r = np.flatnonzero(moved[:, i] | recolored[:, i])
        rec.send_columns(f"world/parts/p{i}", indexes=_index(steps[r], t[r]),
                         columns=rr.Points2D.columns(positions=xy32[r, i], colors=colors[r, i]))
    # the robot and the series: one row per logged state, in one entity (a row costs 32 bytes of
    # row id and timelines per entity, more than its data)
    series = np.column_stack([states["potential"].to_numpy(np.float64), states["clearance"].to_numpy(np.float64)])
    rec.send_columns("world/robot", indexes=idx, columns=[
        *rr.Points2D.columns(positions=robot_xy),
        *rr.Scalars.columns(scalars=series)])

    # trails: polylines cut where the body has gone nearly its radius since the last cut, each
    # logged at its last point (see trail_breaks: what is not drawn yet is under the body)
    robot64 = np.column_stack([states["robot_x"].to_numpy(np.float64), states["robot_y"].to_numpy(np.float64)])
    br = trail_breaks(robot64, robot_radius - ROBOT_TRAIL_RADIUS - TRAIL_MARGIN)
    pts, offs = _trail_strips(robot64, br)
    rec.send_columns("world/trails/robot", indexes=_index(steps[br], t[br]),
                     columns=rr.LineStrips2D.columns(strips=_strips(pts, offs)))
    moved[0] = False
    at_rows, strips = [], []
    for i in range(n):
        r = np.flatnonzero(moved[:, i])
        if not len(r):
            continue
        rows_i = np.r_[r[0] - 1, r]  # the part's path: where it was before it first moved, then every move
        br = trail_breaks(xy[rows_i, i], float(radii[i]) - PART_TRAIL_RADIUS - TRAIL_MARGIN)
        pts, offs = _trail_strips(xy[rows_i, i], br)
        at_rows.append(rows_i[br[1:]])
        strips += [pts[a:b] for a, b in zip(offs[1:-1], offs[2:], strict=True)]  # not the first dot
    if at_rows:
        rows_all = np.concatenate(at_rows)
        order = np.argsort(rows_all, kind="stable")
        rows_all = rows_all[order]
        strips = [strips[k] for k in order]
        urows, counts = np.unique(rows_all, return_counts=True)
        offsets = np.r_[0, np.cumsum([len(q) for q in strips])]
        rec.send_columns("world/trails/parts", indexes=_index(steps[urows], t[urows]),
                         columns=rr.LineStrips2D.columns(strips=_strips(np.concatenate(strips), offsets))
                         .partition(counts))

    # state lanes: only the rows where mode or active part changes
    ch = np.flatnonzero(np.r_[True, (mode[1:] != mode[:-1]) | (active[1:] != active[:-1])])
    sidx = _index(steps[ch], t[ch])
    rec.send_columns("status/mode", indexes=sidx, columns=rr.StateChange.columns(state=mode[ch].tolist()))
    rec.send_columns("status/active_part", indexes=sidx,
                     columns=rr.StateChange.columns(state=[f"part{a}" if a >= 0 else NO_PART for a in active[ch]]))

    # switch events: the log, plus the fields as columns (for queries and tests)
    if len(events):
        ev = {c: _strings(events[c]) for c in ("from_mode", "to_mode", "reason", "cause")}
        ev["part"] = events["part"].to_numpy(np.int64)
        texts, levels = _event_texts(ev)
        eidx = _index(events["step"].to_numpy(np.int64), events["t"].to_numpy(np.float64))
        rec.send_columns("events", indexes=eidx, columns=[
            *rr.TextLog.columns(text=texts, level=levels),
            *rr.AnyValues.columns(**{c: pa.array(ev[c], type=pa.int64() if c == "part" else pa.string())
                                     for c in EVENT_FIELDS})])


def build_recording(
    run: Mapping[str, Any],
    bodies: pd.DataFrame,
    states: pd.DataFrame,
    events: pd.DataFrame,
    path: Path | None = None,
    *,
    connect: str | None = None,
) -> None:
    """Build one run's recording into ``path`` (atomically) and/or a live viewer at ``connect``.

    The frames are those of ``pipeline.sinks.tables`` (``run_row``, ``bodies_frame``,
    ``states_frame``, ``events_frame``) or the same rows read back from Parquet; this is the
    one place a recording's content is decided. The file is written under a temporary name in
    the same directory and renamed once it is complete, so a crash or a full disk never leaves
    a half-written recording under the final name. Without a viewer the stream is encoded in
    memory (a recording is a few hundred KB) and its footer dropped (:mod:`rrd_framing`).
    """
    if path is None and connect is None:
        raise ValueError("build_recording: give a path, a viewer address, or both")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(str(run["study"]), str(run["run_id"])))
    rec.set_log_time_enabled(False)  # no wall clock: the same tables give the same recording
    with file_stream(rec, path, blueprint(_box(run)), connect=connect):
        _log_content(rec, run, bodies, states, events)


@contextlib.contextmanager
def file_stream(rec: rr.RecordingStream, path: Path | None, default_blueprint: rrb.Blueprint, *,
                connect: str | None = None) -> Iterator[None]:
    """What ``rec`` logs inside the block, written to ``path`` when it ends (atomically, without
    the footer) and/or streamed to a viewer at ``connect``, with ``default_blueprint`` as its layout.

    The file's stream is encoded in memory and written by Python, so a failed write (a full
    disk) raises and no file is left. Rerun's FileSink logs such an error and goes on: the
    cut-off file was renamed into place, and a study's resume reused it."""
    if connect is None:
        memory = rec.memory_recording()
        rec.send_blueprint(default_blueprint, make_active=False, make_default=True)
        yield
        if path is not None:
            io.write_bytes(without_footer(memory.drain_as_bytes()), path)
        return
    stream = rr.binary_stream(recording=rec) if path is not None else None
    rec.set_sinks(rr.GrpcSink(connect), *([stream] if stream is not None else []), default_blueprint=default_blueprint)
    yield
    rec.disconnect()  # flush both sinks: the viewer has it all, the stream its footer too
    if stream is not None and path is not None:
        io.write_bytes(without_footer(stream.read(flush=False) or b""), path)


def write_run_recording(spec: RunSpec, res: RunResult, path: Path | None, *, connect: str | None = None,
                        states: pd.DataFrame | None = None) -> None:
    """Stream a run just simulated: the same frames the tables get, through ``build_recording``
    (``states``: its states frame, if the caller has built it already)."""
    build_recording(tables.run_row(spec, res), tables.bodies_frame(spec),
                    tables.states_frame(spec, res) if states is None else states,
                    tables.events_frame(spec, res), path, connect=connect)
