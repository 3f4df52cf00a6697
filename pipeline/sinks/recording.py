"""Rerun recordings: one ``.rrd`` per run, built from the run's table-shaped data.

The Parquet tables are the ground truth; a recording is a view of them. ``build_recording``
takes exactly the frames ``pipeline.sinks.tables`` produces (the run's row of runs.parquet,
its bodies rows, its states and its events) and is the only code that logs to Rerun, so a
recording streamed right after a run is simulated (``write_run_recording``) and one rebuilt
later from the tables (``disk-assembly log``) hold the same content by construction.

Content of a recording (application id ``disk_assembly``, recording id ``<study>/<run_id>``;
timelines ``step`` (integration step) and ``sim_time`` (simulated time), no wall clock):

- ``/world``: the workspace outline, goal ghosts, parts (the active part in its mode's
  colour, assembled parts green), the robot, and the trails of robot and parts (one segment
  per logged state; the blueprint shows them from the start up to the time cursor).
- ``/plots/potential``, ``/plots/clearance``: the active mode's potential and the smallest
  clearance between bodies, at every logged state.
- ``/status/mode``, ``/status/active_part``: state lanes, as logged in the states table (a
  switch shows at the first logged state after it; the event log has the exact step).
- ``/events``: the switch-event log (TextLog) plus its fields as columns.
- recording properties ``run``, ``params``, ``problem``: the run's row of runs.parquet.

Per-step data goes through ``send_columns``: one call per entity and component, no per-row
Python. Each part is its own entity, sent only at the rows where it moves or changes colour
(one part moves at a time), and a latest-at query gives every row back. Per-body constants
are static and never share a component with temporal data (static would shadow it).
Positions are float32 in Rerun; the float64 ground truth stays in Parquet.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from pipeline.engine.simulate import MODES, RunResult
from pipeline.errors import InputError
from pipeline.model.params import Params
from pipeline.model.study import RunSpec
from pipeline.sinks import tables

APPLICATION_ID = "disk_assembly"
STEP = "step"
SIM_TIME = "sim_time"

MODE_COLORS = {  # RGBA; the active part takes its mode's colour
    "next-part": (80, 140, 255, 255),
    "mate-part": (255, 190, 30, 255),
    "move-part": (235, 60, 60, 255),
    "done": (70, 190, 90, 255),
}
PART_COLOR = (150, 150, 150, 255)
ASSEMBLED_COLOR = (70, 190, 90, 255)
GOAL_COLOR = (70, 190, 90, 70)
ROBOT_COLOR = (235, 235, 235, 255)
ROBOT_TRAIL_COLOR = (120, 170, 255, 110)
PART_TRAIL_COLOR = (255, 150, 60, 255)
WARN_REASONS = {"mate_blocked", "move_blocked", "move_no_progress"}
END_REASONS = {"fixed_point", "switch_budget", "step_budget"}
EVENT_FIELDS = ("from_mode", "to_mode", "part", "reason", "cause")
NO_PART = "none"

_PARAM_KEYS = tuple(f.name for f in dataclasses.fields(Params))
_PROBLEM_KEYS = ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax", "robot_radius", "robot_start_x", "robot_start_y")


def recording_id(study: str, run_id: str) -> str:
    """Explicit and stable: the same run always gets the same id (workers must not share one)."""
    return f"{study}/{run_id}"


def blueprint(box: tuple[float, float, float, float] | None = None) -> rrb.Blueprint:
    """The default layout: workspace | potential, clearance, mode lanes, switch events.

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
                rrb.TimeSeriesView(name="Active potential", origin="/plots/potential", axis_x=whole_run),
                rrb.TimeSeriesView(name="Smallest clearance", origin="/plots/clearance", axis_x=whole_run),
                rrb.StateTimelineView(name="Mode / active part", origin="/status"),
                rrb.TextLogView(name="Switch events", origin="/events"),
                row_shares=[2, 2, 1.4, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=STEP, state="collapsed", play_state="following"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def _py(v: Any) -> Any:
    """A plain Python scalar: runs.parquet read back gives numpy scalars, a fresh row Python ones."""
    return v.item() if isinstance(v, np.generic) else v


def _box(run: Mapping[str, Any]) -> tuple[float, float, float, float]:
    return tuple(float(run[k]) for k in ("ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"))  # type: ignore[return-value]


def _index(steps: np.ndarray, t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(STEP, sequence=np.asarray(steps, dtype=np.int64)),
            rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=np.float64))]


def _strings(col: pd.Series) -> np.ndarray:
    """Labels of a categorical (fresh frame) or string (read back) column, without astype."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        cats = np.asarray(col.cat.categories, dtype=object)
        codes = col.cat.codes.to_numpy()
        return np.where(codes >= 0, cats[np.maximum(codes, 0)], "")
    return col.fillna("").to_numpy(dtype=object)


def _strips(segments: np.ndarray) -> pa.Array:
    """(k, 2, 2) float32 segments as a LineStrip2D arrow array (rerun's own path loops in Python)."""
    k = len(segments)
    points = pa.FixedSizeListArray.from_arrays(pa.array(segments.reshape(-1), type=pa.float32()), 2)
    strips = pa.ListArray.from_arrays(pa.array(np.arange(0, 2 * k + 1, 2, dtype=np.int32)), points)
    return strips.cast(rr.components.LineStrip2DBatch._ARROW_DATATYPE)


def _event_texts(ev: dict[str, np.ndarray]) -> tuple[list[str], list[str]]:
    texts, levels = [], []
    for f, to, part, reason, cause in zip(*(ev[c] for c in EVENT_FIELDS), strict=True):
        who = f"part{part}" if part >= 0 else NO_PART
        texts.append(f"{reason}: {f} -> {to}, {who}" + (f" ({cause})" if cause else ""))
        levels.append("ERROR" if reason in END_REASONS else "WARN" if reason in WARN_REASONS else "INFO")
    return texts, levels


def _log_content(rec: rr.RecordingStream, run: Mapping[str, Any], bodies: pd.DataFrame,
                 states: pd.DataFrame, events: pd.DataFrame) -> None:
    run = {k: _py(v) for k, v in run.items()}
    is_robot = (bodies["body"] == "robot").to_numpy()
    n = int((~is_robot).sum())
    radii = bodies["radius"].to_numpy(np.float64)[~is_robot].astype(np.float32)
    goals64 = np.column_stack([bodies["goal_x"].to_numpy(np.float64)[~is_robot],
                               bodies["goal_y"].to_numpy(np.float64)[~is_robot]])
    robot_radius = float(bodies["radius"].to_numpy(np.float64)[is_robot][0])

    # --- properties: the run's row of runs.parquet, in three groups
    rec.send_recording_name(recording_id(run["study"], run["run_id"]))
    params = {k: run[k] for k in _PARAM_KEYS if k in run}
    problem = {k: run[k] for k in _PROBLEM_KEYS if k in run}
    rest = {k: v for k, v in run.items() if k not in params and k not in problem and v is not None}
    for name, group in (("run", rest), ("params", params), ("problem", problem)):
        rec.send_property(name, rr.AnyValues(**{k: pa.array([v]) for k, v in group.items()}))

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
        ("world/trails/robot", rr.LineStrips2D.from_fields(radii=0.12, colors=[ROBOT_TRAIL_COLOR], draw_order=10)),
        ("world/trails/parts", rr.LineStrips2D.from_fields(radii=0.3, colors=[PART_TRAIL_COLOR], draw_order=11)),
        ("plots/potential", rr.SeriesLines(names="active potential", colors=[255, 140, 0])),
        ("plots/clearance", rr.SeriesLines(names="smallest clearance", colors=[80, 200, 255])),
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
    for i in range(n):
        r = np.flatnonzero(moved[:, i])
        rec.send_columns(f"world/parts/p{i}", indexes=_index(steps[r], t[r]),
                         columns=rr.Points2D.columns(positions=xy32[r, i]))
        r = np.flatnonzero(recolored[:, i])
        rec.send_columns(f"world/parts/p{i}", indexes=_index(steps[r], t[r]),
                         columns=rr.Points2D.columns(colors=colors[r, i]))
    rec.send_columns("world/robot", indexes=idx, columns=rr.Points2D.columns(positions=robot_xy))

    # trails: one segment per row, from the previous row's position (the first is a dot)
    prev_robot = np.vstack([robot_xy[:1], robot_xy[:-1]])
    rec.send_columns("world/trails/robot", indexes=idx,
                     columns=rr.LineStrips2D.columns(strips=_strips(np.stack([prev_robot, robot_xy], axis=1))))
    moved[0] = False
    mrows = np.flatnonzero(moved.any(axis=1))
    if len(mrows):
        r, i = np.nonzero(moved[mrows])
        segs = np.stack([xy32[mrows[r] - 1, i], xy32[mrows[r], i]], axis=1)  # (segments, 2, 2)
        rec.send_columns("world/trails/parts", indexes=_index(steps[mrows], t[mrows]),
                         columns=rr.LineStrips2D.columns(strips=_strips(segs)).partition(moved[mrows].sum(axis=1)))

    rec.send_columns("plots/potential", indexes=idx,
                     columns=rr.Scalars.columns(scalars=states["potential"].to_numpy(np.float64)))
    rec.send_columns("plots/clearance", indexes=idx,
                     columns=rr.Scalars.columns(scalars=states["clearance"].to_numpy(np.float64)))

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
    the same directory and renamed once the stream is closed, so a crash never leaves a
    half-written recording under the final name.
    """
    if path is None and connect is None:
        raise ValueError("build_recording: give a path, a viewer address, or both")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(str(run["study"]), str(run["run_id"])))
    rec.set_log_time_enabled(False)  # no wall clock: the same tables give the same recording
    tmp = tables._atomic_target(path) if path is not None else None
    try:
        sinks: list[Any] = []
        if tmp is not None:
            sinks.append(rr.FileSink(tmp))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        rec.set_sinks(*sinks, default_blueprint=blueprint(_box(run)))
        _log_content(rec, run, bodies, states, events)
        rec.disconnect()  # flush, write the footer and close the file
        if tmp is not None:
            os.replace(tmp, path)
    finally:
        if tmp is not None and tmp.exists():
            with contextlib.suppress(OSError):
                tmp.unlink()


def write_run_recording(spec: RunSpec, res: RunResult, path: Path | None, *, connect: str | None = None) -> None:
    """Stream a run just simulated: the same frames the tables get, through ``build_recording``."""
    build_recording(tables.run_row(spec, res), tables.bodies_frame(spec), tables.states_frame(spec, res),
                    tables.events_frame(spec, res), path, connect=connect)


# ---------------------------------------------------------------------------- viewers
#
# The viewer is the `rerun` binary shipped in the rerun-sdk wheel. We start it ourselves,
# rather than with rr.spawn, so its server listens on the address we choose (the binary's
# default is 0.0.0.0, every interface).


def viewer_executable() -> str:
    """The `rerun` binary of the installed rerun-sdk (the same version as the SDK)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / "rerun"
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("the Rerun viewer binary is missing: reinstall rerun-sdk")
    return found


def viewer_env() -> dict[str, str]:
    # RERUN_APP_ONLY: the viewer is a tool here, skip its first-run analytics banner
    return {**os.environ, "RERUN_APP_ONLY": "true"}


def grpc_url(addr: str) -> str:
    """``PORT``, ``HOST:PORT`` or a full ``rerun+http://HOST:PORT/proxy`` URL -> the URL."""
    a = addr.strip()
    if "://" in a:
        if not a.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not a.rstrip("/").endswith("/proxy"):
            raise InputError(f"--connect {addr}: expected PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
        return a
    host, _, port = a.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--connect {addr}: expected PORT, HOST:PORT or rerun+http://HOST:PORT/proxy")
    return f"rerun+http://{host or '127.0.0.1'}:{port}/proxy"


def _host_port(url: str) -> tuple[str, int]:
    netloc = url.split("://", 1)[1].split("/", 1)[0]
    host, _, port = netloc.rpartition(":")
    return host.strip("[]"), int(port) if port.isdigit() else 443


def _listening(host: str, port: int, timeout: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def check_viewer(addr: str) -> str:
    """The gRPC URL for ``--connect ADDR``, after checking something listens there."""
    url = grpc_url(addr)
    host, port = _host_port(url)
    if not _listening(host, port, timeout=2.0):
        raise InputError(f"--connect {addr}: nothing listens at {host}:{port} (start a viewer with `rerun`, "
                         "or use --spawn / --serve-web)")
    return url


def connect_host(bind: str) -> str:
    return "127.0.0.1" if bind in ("0.0.0.0", "", "::") else bind


def start_viewer(*, web: bool, bind: str = "127.0.0.1", port: int = 9876, web_port: int = 9090,
                 timeout: float = 30.0) -> tuple[subprocess.Popen[bytes] | None, str]:
    """Start a native viewer (``web=False``) or a web-viewer server; return it and its gRPC URL.

    A native viewer is detached: it stays open after the study. A web server is our child and
    is stopped when this process exits (``serve_until_interrupted`` keeps it up until Ctrl-C).
    If a native viewer already listens on ``port`` it is reused, as ``rr.spawn`` would.
    """
    host = connect_host(bind)
    url = f"rerun+http://{host}:{port}/proxy"
    if _listening(host, port):
        if web:
            raise InputError(f"--port {port}: already in use on {host}; pick another port")
        return None, url
    if not web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--spawn: no display (DISPLAY is not set); use --serve-web and open the printed URL, "
                         "or record and use `disk-assembly view RUN --screenshot FILE.png`")
    cmd = [viewer_executable(), "--bind", bind, "--port", str(port)]
    cmd += ["--serve-web", "--web-viewer-port", str(web_port)] if web else ["--expect-data-soon"]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                            env=viewer_env(), start_new_session=not web)
    deadline = time.monotonic() + timeout
    while not _listening(host, port, timeout=0.2):
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                proc.terminate()
            log.seek(0)
            lines = [ln for ln in log.read().decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1].strip() if lines else f"exit status {proc.returncode}"
            raise InputError(f"the Rerun viewer did not start: {why[:300]}")
        time.sleep(0.1)
    if web:
        atexit.register(_stop, proc)
    return proc, url


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


def web_viewer_url(grpc: str, web_port: int) -> str:
    host, _ = _host_port(grpc)
    return f"http://{host}:{web_port}/?url={quote(grpc, safe='')}"


def serve_until_interrupted(proc: subprocess.Popen[bytes], grpc: str, say: Callable[[str], Any],
                            web_port: int = 9090) -> None:
    """Keep the web-viewer server (and the runs it buffers) up until Ctrl-C."""
    say(f"still serving the web viewer at {web_viewer_url(grpc, web_port)}; press Ctrl-C to stop")
    try:
        proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        _stop(proc)


# ---------------------------------------------------------------------------- the log stage

_COLUMNS = {
    "runs.parquet": {"run_id", "study", "goal_tol", "ws_xmin", "ws_xmax", "ws_ymin", "ws_ymax"},
    "bodies.parquet": {"run_id", "body", "radius", "goal_x", "goal_y"},
    "events.parquet": {"run_id", "step", "t", *EVENT_FIELDS},
}
_STATE_COLUMNS = {"step", "t", "mode", "active_part", "robot_x", "robot_y", "potential", "clearance"}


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
    df = tables.read_table(path)
    missing = sorted(_COLUMNS.get(what, set()) - set(df.columns))
    if missing:
        raise InputError(f"{path}: not a {what} table of this project (no column {', '.join(missing)})")
    return df


def plan_log(study_dir: Path, run_ids: list[str] | None = None, out_dir: Path | None = None) -> list[LogTask]:
    """The recordings ``disk-assembly log`` (re)builds, checked before any work starts.

    Everything a run's recording needs is read here except its states table, which is read
    by the worker that builds the recording.
    """
    if not study_dir.is_dir():
        raise InputError(f"{study_dir}: no such study directory (run `disk-assembly simulate` first)")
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
        if not states_path.exists():
            raise InputError(f"{states_path}: missing; the study was simulated with --no-states, so there is "
                             "nothing to record (simulate it again with --states)")
        if rid not in by_body:
            raise InputError(f"{study_dir / 'bodies.parquet'}: no bodies for run {rid}")
        row = {k: _py(v) for k, v in rows.loc[rid].to_dict().items()}
        ev = by_event.get(rid, events.iloc[:0]).reset_index(drop=True)
        tasks.append(LogTask(rid, row, by_body[rid].reset_index(drop=True), ev, states_path, out / f"{rid}.rrd"))
    return tasks


def log_run(task: LogTask) -> str:
    """Rebuild one recording from the tables (runs in a worker); returns the run id."""
    states = tables.read_table(task.states_path)
    n = int((task.bodies["body"] != "robot").sum())
    need = _STATE_COLUMNS | {f"part{i}_{c}" for i in range(n) for c in "xy"}
    missing = sorted(need - set(states.columns))
    if missing:
        raise InputError(f"{task.states_path}: not a states table of run {task.run_id} "
                         f"(no column {', '.join(missing[:3])})")
    build_recording(task.run, task.bodies, states, task.events, task.path)
    return task.run_id


def clean_partial_recordings(directory: Path) -> None:
    """Remove temporary files left by recordings that were cut off (a crash or kill)."""
    if directory.is_dir():
        for tmp in directory.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


# ---------------------------------------------------------------------------- opening recordings


def resolve_recording(target: Path, run_id: str | None = None) -> Path:
    """A recording from ``RUN.rrd``, ``STUDY_DIR --run RUN_ID`` or ``STUDY_DIR/RUN_ID``; checked readable."""
    if target.is_file():
        if run_id is not None:
            raise InputError(f"--run {run_id}: not needed with a recording file ({target})")
        path = target
    elif target.suffix == ".rrd":
        in_study = target.parent.name == "recordings"
        hint = f"disk-assembly log {target.parent.parent}" if in_study else "disk-assembly log STUDY_DIR"
        raise InputError(f"{target}: missing (make it with `{hint}`)")
    else:
        study_dir, rid = (target, run_id) if target.is_dir() else (target.parent, target.name)
        if not (study_dir / "runs.parquet").exists() and not (study_dir / "recordings").is_dir():
            raise InputError(f"{target}: no such recording or study directory")
        have = sorted(p.stem for p in (study_dir / "recordings").glob("*.rrd"))
        if rid is None:
            if len(have) != 1:
                some = ", ".join(have[:5]) + (", ..." if len(have) > 5 else "")
                raise InputError(f"{target}: a study directory; choose a run with --run RUN_ID"
                                 + (f" ({some})" if have else " (it has no recordings yet)"))
            rid = have[0]
        path = study_dir / "recordings" / f"{rid}.rrd"
        if not path.exists():
            known = set()
            if (study_dir / "runs.parquet").exists():
                known = set(tables.read_table(study_dir / "runs.parquet")["run_id"].astype(str))
            if known and rid not in known:
                raise InputError(f"{rid}: no such run in {study_dir}")
            raise InputError(f"{path}: missing; make it with `disk-assembly log {study_dir} --run {rid}`")
    check_recording(path)
    return path


def check_recording(path: Path) -> None:
    """One line instead of a viewer error window when the file is not a (whole) recording."""
    from rerun.chunk import RrdReader

    with path.open("rb") as f:
        magic = f.read(4)
    if magic not in (b"RRF2", b"RRF0", b"RRIS"):
        raise InputError(f"{path}: not a Rerun recording")
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = RrdReader(path).recordings()
    except Exception as exc:  # noqa: BLE001 - any reader failure means a damaged file
        raise InputError(f"{path}: not a readable Rerun recording ({str(exc).splitlines()[0]})") from None
    if not found:
        raise InputError(f"{path}: holds no recording")


def screenshot(recording: Path, png: Path, *, size: tuple[int, int] = (1600, 900), timeout: float = 180.0) -> None:
    """Render ``recording`` headless to ``png`` with the shipped viewer under Xvfb (software GL).

    The default blueprint follows the newest data, so the shot shows the end of the run. The
    virtual screen is wider than the window so the pointer (at the screen centre) does not
    hover over a view. Written atomically like every other output.
    """
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise InputError("--screenshot needs xvfb-run (a virtual X display): install it, e.g. `apt-get install "
                         "xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri libegl1 libvulkan1`")
    w, h = size
    png.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{png.stem}.", suffix=".tmp.png", dir=png.parent)
    os.close(fd)
    tmp = Path(name)
    tmp.unlink()
    try:
        with tempfile.TemporaryDirectory(prefix="rerun-xdg-") as xdg:
            env = {**viewer_env(), "RUST_LOG": "error", "XDG_RUNTIME_DIR": xdg}  # RUST_LOG: no warning toasts
            # --new: a viewer already listening on the default port would otherwise be handed the
            # file, and this one would exit without a screenshot
            cmd = [xvfb, "-a", "-s", f"-screen 0 {2 * w + 200}x{h + 100}x24", viewer_executable(),
                   "--bind", "127.0.0.1", "--new", "--screenshot-to", str(tmp), "--window-size", f"{w}x{h}",
                   str(recording)]
            try:
                proc = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                raise InputError(f"--screenshot: the viewer took more than {timeout:.0f} s") from None
        if proc.returncode != 0 or not tmp.exists() or tmp.stat().st_size == 0:
            lines = [ln for ln in proc.stderr.decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1].strip() if lines else f"exit status {proc.returncode}"
            raise InputError(f"--screenshot: the viewer could not render {recording}: {why[:300]}")
        os.replace(tmp, png)
    finally:
        tmp.unlink(missing_ok=True)
