"""Rerun recordings read back (rerun.chunk.RrdReader) against the Parquet tables they were built from."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
import warnings

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.sinks import recording, viewers
from pipeline.trajectory import MODES

runner = CliRunner()
HALF_QUANTUM_S = recording.SIM_TIME_QUANTUM / 2 * 1e-9 + 1e-12
RUNS = ("a-00", "f-00")  # smoke --starts 1: the easiest and the hardest goal
VIEWS = {"Workspace", "Active potential", "Smallest clearance", "Mode / active part", "Switch events"}


@pytest.fixture(scope="module", autouse=True)
def strict():
    rr.set_strict_mode(True)  # bad input to log/send_columns raises instead of warning
    yield
    rr.set_strict_mode(False)


def cli(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def study(tmp_path_factory, strict):
    out = tmp_path_factory.mktemp("rec") / "smoke"
    r = cli("simulate", "--study", "smoke", "--starts", 1, "--out", out, "-q")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def logged(study, tmp_path_factory):
    """The same study's tables, recordings rebuilt by the log stage."""
    out = tmp_path_factory.mktemp("log") / "smoke"
    shutil.copytree(study, out, ignore=shutil.ignore_patterns("recordings"))
    r = cli("log", out, "-q")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def tables(study):
    return {
        "runs": pd.read_parquet(study / "runs.parquet").set_index("run_id", drop=False),
        "bodies": pd.read_parquet(study / "bodies.parquet"),
        "events": pd.read_parquet(study / "events.parquet"),
        "states": {rid: pd.read_parquet(study / "states" / f"{rid}.parquet") for rid in RUNS},
    }


def store(path):
    return RrdReader(path).stream().collect()


@pytest.fixture(scope="module")
def stores(study):
    return {rid: store(study / "recordings" / f"{rid}.rrd") for rid in RUNS}


def latest_at(st, entity, steps):
    """The entity's components as of each step (a recording holds changes, the table every row)."""
    q = np.asarray(steps, dtype=np.int64)
    t = st.reader(index="step", contents=entity, fill_latest_at=True, using_index_values=q).to_arrow_table()
    return t.sort_by("step")


def points(table: pa.Table, column: str) -> np.ndarray:
    arr = table.column(column).combine_chunks()
    assert np.unique(arr.value_lengths().to_numpy()).tolist() == [1]
    return arr.flatten().flatten().to_numpy().reshape(len(table), 2)


def first(table: pa.Table, column: str) -> list:
    return [v[0] for v in table.column(column).to_pylist()]


def temporal_chunks(st, entity):
    """Raw rows (the dataframe reader keeps one row per step; events can share a step)."""
    batches = [ch.to_record_batch() for ch in st.stream() if ch.entity_path == entity and not ch.is_static]
    return pa.Table.from_batches(batches) if len(batches) == 1 else pa.concat_tables(
        [pa.Table.from_batches([b]) for b in batches], promote_options="permissive")


# ---------------------------------------------------------------------------- identity, metadata


@pytest.mark.parametrize("rid", RUNS)
def test_ids_timelines_and_no_wall_clock(study, rid):
    r = RrdReader(study / "recordings" / f"{rid}.rrd")
    (entry,) = r.recordings()
    assert (entry.application_id, entry.recording_id) == ("disk_assembly", f"smoke_{rid}")
    assert len(r.blueprints()) == 1
    timelines = set()
    for ch in r.stream().collect().stream():
        timelines |= set(ch.timeline_names)
    assert timelines == {"step", "sim_time"}  # no log_time


@pytest.mark.parametrize("rid", RUNS)
def test_run_metadata_as_properties(stores, tables, rid):
    props = stores[rid].reader(index=None, contents="/__properties/**").to_pandas().iloc[0]
    row = tables["runs"].loc[rid]
    assert props["property:RecordingInfo:name"][0] == f"smoke/{rid}"
    for key in ("run_id", "goal", "seed", "termination", "switches", "steps", "success", "config"):
        assert props[f"property:run:{key}"][0] == row[key], key
    for key in ("log10_beta", "npl", "rpl", "pi", "pi_budget", "t_final", "min_clearance"):
        assert props[f"property:run:{key}"][0] == pytest.approx(row[key], rel=0, abs=0), key
    for key in ("k1", "k2", "k3", "goal_tol", "mate_tol", "switch_budget", "max_steps", "variant"):
        assert props[f"property:params:{key}"][0] == row[key], key
    for key in ("ws_xmin", "ws_xmax", "robot_radius", "robot_start_x"):
        assert props[f"property:problem:{key}"][0] == row[key], key


# ---------------------------------------------------------------------------- content vs tables


@pytest.mark.parametrize("rid", RUNS)
def test_robot_and_parts_positions_equal_states(stores, tables, rid):
    st, states = stores[rid], tables["states"][rid]
    steps = states["step"].to_numpy()
    robot = st.reader(index="step", contents="/world/robot").to_arrow_table().sort_by("step")
    assert robot.column("step").to_pylist() == steps.tolist()
    np.testing.assert_allclose(points(robot, "/world/robot:Points2D:positions"),
                               states[["robot_x", "robot_y"]].to_numpy(), rtol=1e-6, atol=1e-5)  # float32
    bodies = tables["bodies"][tables["bodies"]["run_id"] == rid]
    n = len(bodies) - 1
    for i in range(n):
        t = latest_at(st, f"/world/parts/p{i}", steps)
        np.testing.assert_allclose(points(t, f"/world/parts/p{i}:Points2D:positions"),
                                   states[[f"part{i}_x", f"part{i}_y"]].to_numpy(), rtol=1e-6, atol=1e-5)
        assert first(t, f"/world/parts/p{i}:Points2D:radii")[0] == pytest.approx(bodies["radius"].iloc[i + 1])
    goals = st.reader(index=None, contents="/world/goals").to_arrow_table()
    g = np.array(goals.column("/world/goals:Points2D:positions")[0].as_py())
    np.testing.assert_allclose(g, bodies[["goal_x", "goal_y"]].to_numpy()[1:], atol=1e-5)


@pytest.mark.parametrize("rid", RUNS)
def test_sim_time_timeline_equals_t(stores, tables, rid):
    robot = stores[rid].reader(index="step", contents="/world/robot").to_arrow_table().sort_by("step")
    ns = robot.column("sim_time").cast(pa.int64()).to_numpy()
    assert (ns % recording.SIM_TIME_QUANTUM == 0).all()  # rounded, so that the column compresses
    np.testing.assert_allclose(ns * 1e-9, tables["states"][rid]["t"].to_numpy(), atol=HALF_QUANTUM_S)
    assert (np.diff(ns) > 0).all()  # still one distinct time per logged state


@pytest.mark.parametrize("rid", RUNS)
def test_modes_and_active_part_equal_states(stores, tables, rid):
    st, states = stores[rid], tables["states"][rid]
    steps = states["step"].to_numpy()
    mode = latest_at(st, "/status/mode", steps)
    assert first(mode, "/status/mode:StateChange:state") == states["mode"].astype(str).tolist()
    active = latest_at(st, "/status/active_part", steps)
    want = [f"part{a}" if a >= 0 else "none" for a in states["active_part"]]
    assert first(active, "/status/active_part:StateChange:state") == want
    # the lane holds changes only
    changes = st.reader(index="step", contents="/status/mode").to_arrow_table()
    assert len(changes) < len(states) / 5


@pytest.mark.parametrize("rid", RUNS)
def test_active_part_highlighted_in_its_mode_colour(stores, tables, rid):
    st, states = stores[rid], tables["states"][rid]
    steps = states["step"].to_numpy()
    n = sum(1 for c in states.columns if c.endswith("_x")) - 1
    packed = np.stack([np.array(first(latest_at(st, f"/world/parts/p{i}", steps),
                                      f"/world/parts/p{i}:Points2D:colors"), dtype=np.uint32) for i in range(n)], 1)
    rgba = np.stack([(packed >> s) & 0xFF for s in (24, 16, 8, 0)], axis=-1)
    mode = states["mode"].astype(str).to_numpy()
    active = states["active_part"].to_numpy()
    for m in ("mate-part", "move-part"):
        rows = np.flatnonzero(mode == m)
        assert len(rows)
        assert (rgba[rows, active[rows]] == recording.MODE_COLORS[m]).all()
    idle = np.flatnonzero(mode == "next-part")
    assert not np.isin(rgba[idle].reshape(-1, 4).tolist(), [list(recording.MODE_COLORS["move-part"])]).all(-1).any()


@pytest.mark.parametrize("rid", RUNS)
def test_potential_and_clearance_series_exact(stores, tables, rid):
    """Both series ride on the robot's rows (one row per state): [potential, clearance]."""
    st, states = stores[rid], tables["states"][rid]
    t = st.reader(index="step", contents="/world/robot").to_arrow_table().sort_by("step")
    assert t.column("step").to_pylist() == states["step"].tolist()
    series = np.array(t.column("/world/robot:Scalars:scalars").to_pylist())
    np.testing.assert_array_equal(series, states[["potential", "clearance"]].to_numpy())  # float64
    names = st.reader(index=None, contents="/world/robot").to_arrow_table().column("/world/robot:SeriesLines:names")
    assert names[0].as_py() == ["active potential", "smallest clearance"]


@pytest.mark.parametrize("rid", RUNS)
def test_switch_events_equal_events_table(stores, tables, rid):
    ev = tables["events"][tables["events"]["run_id"] == rid].reset_index(drop=True)
    t = temporal_chunks(stores[rid], "/events")
    assert len(t) == len(ev)
    order = np.lexsort((t.column("rerun.controls.RowId").to_numpy(), t.column("step").to_numpy()))
    t = t.take(order)
    assert t.column("step").to_pylist() == ev["step"].tolist()
    np.testing.assert_allclose(t.column("sim_time").cast(pa.int64()).to_numpy() * 1e-9, ev["t"], atol=HALF_QUANTUM_S)
    for c in ("from_mode", "to_mode", "reason", "cause"):
        assert first(t, c) == ev[c].astype(str).tolist(), c
    assert first(t, "part") == ev["part"].tolist()
    texts = first(t, "TextLog:text")
    assert all(r in s and f in s and to in s for s, r, f, to in zip(texts, ev["reason"].astype(str),
                                                                     ev["from_mode"].astype(str),
                                                                     ev["to_mode"].astype(str), strict=True))
    levels = dict(zip(ev["reason"].astype(str), first(t, "TextLog:level"), strict=True))
    assert levels.get("selected", "INFO") == "INFO" and levels.get("move_blocked", "WARN") == "WARN"


def test_blueprint_holds_the_views(study):
    r = RrdReader(study / "recordings" / "a-00.rrd")
    bp = r.stream(store=r.blueprints()[0]).collect()
    names, origins, classes = set(), set(), set()
    for ch in bp.stream():
        rb = ch.to_record_batch()
        for name in rb.schema.names:
            if not name.endswith(("display_name", "space_origin", "class_identifier")):
                continue
            vals = [v[0] for v in rb.column(name).to_pylist() if v]
            if name.endswith("display_name"):
                names.update(vals)
            elif name.endswith("space_origin"):
                origins.update(vals)
            elif name.endswith("class_identifier"):
                classes.update(vals)
    assert VIEWS <= names
    assert {"/world", "/", "/status", "/events"} <= origins
    # each series view shows one of the robot's two series
    shown = []
    for ch in bp.stream():
        rb = ch.to_record_batch()
        shown += [v for name in rb.schema.names if name.endswith("visible_series")
                  for v in rb.column(name).to_pylist() if v]
    assert sorted(shown) == [[False, True], [True, False]]
    assert {"2D", "TimeSeries", "StateTimeline", "TextLog"} <= classes


def test_workspace_entities_present(stores):
    entities = {ch.entity_path for ch in stores["a-00"].stream()}
    assert {"/world/workspace", "/world/goals", "/world/robot", "/world/trails/robot",
            "/world/trails/parts"} <= entities
    assert {f"/world/parts/p{i}" for i in range(6)} <= entities


# ---------------------------------------------------------------------------- the log stage


def content(path):
    """Every entity's data as queried (chunking may differ; the data may not), minus the start time."""
    st = store(path)
    out = {}
    for entity in sorted({ch.entity_path for ch in st.stream()}):
        for index in (None, "step"):
            t = st.reader(index=index, contents=entity).to_arrow_table()
            t = t.drop_columns([c for c in t.column_names if c.endswith("RecordingInfo:start_time")])
            if index is not None and len(t):
                t = t.sort_by("step")
            out[entity, index] = t
    return out


@pytest.mark.parametrize("rid", RUNS)
def test_log_stage_gives_the_streamed_content(study, logged, rid):
    streamed = content(study / "recordings" / f"{rid}.rrd")
    rebuilt = content(logged / "recordings" / f"{rid}.rrd")
    assert streamed.keys() == rebuilt.keys()
    for key in streamed:
        assert streamed[key].equals(rebuilt[key]), key


def test_log_single_run_and_no_record(tmp_path):
    out = tmp_path / "s"
    r = cli("simulate", "--study", "smoke", "--goal", "a", "--starts", 1, "--out", out, "-q", "--no-record")
    assert r.exit_code == 0, r.output
    assert not (out / "recordings").exists()
    r = cli("log", out, "--run", "a-00")
    assert r.exit_code == 0, r.output
    assert [p.name for p in (out / "recordings").iterdir()] == ["a-00.rrd"]


# ---------------------------------------------------------------------------- atomic writes


def test_no_temporary_files_left(study, logged):
    for d in (study, logged):
        assert not [p for p in d.rglob("*") if p.name.endswith(".tmp")]


def test_failed_build_leaves_old_file_and_no_temp(study, tables, tmp_path, monkeypatch):
    rid = "a-00"
    target = tmp_path / "recordings" / f"{rid}.rrd"
    target.parent.mkdir()
    target.write_bytes(b"old")
    row = tables["runs"].loc[rid].to_dict()
    bodies = tables["bodies"][tables["bodies"]["run_id"] == rid]
    events = tables["events"][tables["events"]["run_id"] == rid]

    def boom(*args, **kwargs):
        raise RuntimeError("killed mid-recording")

    monkeypatch.setattr(recording, "_log_content", boom)
    with pytest.raises(RuntimeError):
        recording.build_recording(row, bodies, tables["states"][rid], events, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in target.parent.iterdir()] == [f"{rid}.rrd"]
    monkeypatch.undo()
    recording.build_recording(row, bodies, tables["states"][rid], events, target)
    assert RrdReader(target).recordings()[0].recording_id == f"smoke_{rid}"
    assert [p.name for p in target.parent.iterdir()] == [f"{rid}.rrd"]


# ---------------------------------------------------------------------------- bad input: one line, exit 2


def one_line_error(r):
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert "Traceback" not in r.output
    return lines[0]


def test_log_missing_study_dir(tmp_path):
    assert "no such study directory" in one_line_error(cli("log", tmp_path / "nope"))


def test_log_corrupt_runs_table(study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    (d / "runs.parquet").write_bytes(b"not parquet")
    assert "runs.parquet" in one_line_error(cli("log", d))


def test_log_missing_events_table(study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    (d / "events.parquet").unlink()
    assert "events.parquet: missing" in one_line_error(cli("log", d))


def test_log_corrupt_states_table(study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    (d / "states" / "f-00.parquet").write_bytes(b"PAR1 garbage")
    msg = one_line_error(cli("log", d))
    assert "f-00.parquet" in msg and "Parquet" in msg
    assert not [p for p in d.rglob("*") if p.name.endswith(".tmp")]


def test_log_without_states(tmp_path):
    out = tmp_path / "s"
    r = cli("simulate", "--study", "smoke", "--goal", "a", "--starts", 1, "--out", out, "-q",
            "--no-states", "--no-record")
    assert r.exit_code == 0, r.output
    assert "--no-states" in one_line_error(cli("log", out))


def test_log_unknown_run(study):
    assert "--run zz-99" in one_line_error(cli("log", study, "--run", "zz-99"))


def test_view_bad_targets(study, tmp_path):
    assert "--goal z" in one_line_error(cli("view", study, "--goal", "z"))
    assert "--run zz-99" in one_line_error(cli("view", study, "--run", "a-00", "--run", "zz-99"))
    assert "no such run" in one_line_error(cli("view", study / "zz-99"))
    assert "no such recording" in one_line_error(cli("view", tmp_path / "nothing" / "a-00"))
    assert "disk-assembly log" in one_line_error(cli("view", study / "recordings" / "zz-99.rrd"))
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"garbage")
    assert "not a Rerun recording" in one_line_error(cli("view", bad))
    cut = tmp_path / "cut.rrd"
    cut.write_bytes((study / "recordings" / "a-00.rrd").read_bytes()[:5000])
    assert "not a readable Rerun recording" in one_line_error(cli("view", cut, "--screenshot", tmp_path / "x.png"))
    assert "--size" in one_line_error(cli("view", study / "a-00", "--size", "big"))


def test_view_without_display(study, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "no display" in one_line_error(cli("view", study / "a-00"))
    assert "no display" in one_line_error(cli("view", study))  # every run, in one viewer
    assert "no display" in one_line_error(cli("simulate", "--study", "smoke", "--goal", "a", "--starts", 1,
                                              "--spawn", "--out", study.parent / "spawned"))


def test_live_options_exclusive_and_checked(tmp_path):
    assert "choose one" in one_line_error(cli("simulate", "--study", "smoke", "--spawn", "--serve-web",
                                              "--out", tmp_path / "x"))
    assert "expected PORT" in one_line_error(cli("simulate", "--study", "smoke", "--connect", "nowhere",
                                                 "--out", tmp_path / "x"))
    # as typed: rich read ":abc:" as an emoji code and printed a symbol in its place
    assert "--connect nonsense:abc: expected" in one_line_error(cli("simulate", "--connect", "nonsense:abc"))
    port = free_port()
    assert "nothing listens" in one_line_error(cli("simulate", "--study", "smoke", "--connect", port,
                                                   "--out", tmp_path / "x"))


# ---------------------------------------------------------------------------- live streaming


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_listening(port: int, timeout: float = 30.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.1)
    pytest.fail(f"nothing listens on {port}")


def listen_addresses(port: int) -> set[str]:
    """Local addresses bound to ``port`` (from /proc/net/tcp, state LISTEN)."""
    found = set()
    for line in open("/proc/net/tcp").read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        ip, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            found.add(socket.inet_ntoa(bytes.fromhex(ip)[::-1]))
    return found


def test_connect_streams_each_run_to_a_viewer(tmp_path, tables, study):
    """--connect: a gRPC server (`rerun --save`, headless) receives every simulated run."""
    port = free_port()
    saved = tmp_path / "live.rrd"
    server = subprocess.Popen([viewers.viewer_executable(), "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(saved)], env=viewers.viewer_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_listening(port)
        assert listen_addresses(port) == {"127.0.0.1"}
        r = cli("simulate", "--study", "smoke", "--starts", 1, "--out", tmp_path / "s", "-q", "--connect", port)
        assert r.exit_code == 0, r.output
        time.sleep(1.0)
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a server stopped by a signal may write no footer
        reader = RrdReader(saved)
        ids = {e.recording_id for e in reader.recordings()}
        assert ids == {f"smoke_{rid}" for rid in RUNS}
        (entry,) = [e for e in reader.recordings() if e.recording_id == "smoke_a-00"]
        st = reader.stream(store=entry).collect()
    robot = st.reader(index="step", contents="/world/robot").to_arrow_table().sort_by("step")
    np.testing.assert_allclose(points(robot, "/world/robot:Points2D:positions"),
                               tables["states"]["a-00"][["robot_x", "robot_y"]].to_numpy(), atol=1e-5)
    # the files written beside the live stream (a binary stream, its footer dropped) hold the same
    from pipeline.sinks import rrd_framing

    for rid in RUNS:
        path = tmp_path / "s" / "recordings" / f"{rid}.rrd"
        assert rrd_framing.is_whole(path) and rrd_framing.without_footer(path.read_bytes()) == path.read_bytes()
    assert content(tmp_path / "s" / "recordings" / "a-00.rrd") == content(study / "recordings" / "a-00.rrd")


def test_a_viewer_that_goes_away_mid_study_is_not_streamed_to_again(tmp_path, monkeypatch):
    """Closing the viewer window mid-study made every later run wait 5 s in Rerun's shutdown (a
    150-run study took minutes), with a stream of Rust errors, and the command said nothing."""
    from pipeline.model.study import load_study
    from pipeline.run import runner

    monkeypatch.setattr(runner, "LIVE_GONE", set())
    port = free_port()
    server = subprocess.Popen([viewers.viewer_executable(), "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(tmp_path / "live.rrd")], env=viewers.viewer_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_listening(port)
        study = load_study("smoke").select(max_starts=1)
        done: list[str] = []

        def on_progress(run_id, row, reused):  # the user closes the viewer once the first run is in
            done.append(run_id)
            if len(done) == 1:
                server.kill()
                server.wait(timeout=30)

        out = runner.Outputs(tmp_path / "s", states=False, record=True, live=viewers.grpc_url(str(port)))
        outcome = runner.run_study(study, out, on_progress=on_progress)
    finally:
        server.kill()
        server.wait(timeout=30)
    assert outcome.not_streamed == done[1:] and len(done) == len(study.runs) == 2 and not outcome.failed
    assert sorted(p.stem for p in (tmp_path / "s" / "recordings").glob("*.rrd")) == sorted(done)


def test_simulate_warns_once_of_runs_not_streamed(tmp_path, monkeypatch):
    from pipeline.run import runner

    monkeypatch.setattr(runner, "LIVE_GONE", set())
    monkeypatch.setattr(viewers, "viewer_answers", lambda url: False)  # gone right after --connect's check
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        r = cli("simulate", "--study", "smoke", "--starts", 1, "--out", tmp_path / "s", "-q", "-j", 1,
                "--connect", port, "--no-record")
    assert r.exit_code == 0, r.output
    warning = [line for line in r.stderr.splitlines() if "went away" in line]
    assert len(warning) == 1 and "2 runs simulated after it were not streamed" in warning[0], r.stderr
    assert "after `disk-assembly log`" in warning[0]
    assert len(pd.read_parquet(tmp_path / "s" / "runs.parquet")) == 2


def test_serve_web_binds_localhost(tables, study):
    port, web = free_port(), free_port()
    proc, url = viewers.start_viewer(web=True, port=port, web_port=web)
    try:
        assert url == f"rerun+http://127.0.0.1:{port}/proxy"
        wait_listening(web)
        assert listen_addresses(port) == {"127.0.0.1"} and listen_addresses(web) == {"127.0.0.1"}
        rid = "a-00"
        row = tables["runs"].loc[rid].to_dict()
        recording.build_recording(row, tables["bodies"][tables["bodies"]["run_id"] == rid], tables["states"][rid],
                                  tables["events"][tables["events"]["run_id"] == rid], connect=url)
        assert proc.poll() is None
        assert "127.0.0.1" in viewers.web_viewer_url(url, web)
    finally:
        viewers._stop(proc)
    assert proc.poll() is not None


@pytest.mark.parametrize("addr,url", [("9876", "rerun+http://127.0.0.1:9876/proxy"),
                                      ("host:1234", "rerun+http://host:1234/proxy"),
                                      ("rerun+http://h:1/proxy", "rerun+http://h:1/proxy")])
def test_grpc_url(addr, url):
    assert viewers.grpc_url(addr) == url


def test_modes_constant_matches_engine():
    assert set(recording.MODE_COLORS) == set(MODES)
    assert os.path.basename(viewers.viewer_executable()) == "rerun"


# ---------------------------------------------------------------------------- recordings match their tables


def test_source_digests_streamed_equal_rebuilt_and_tables(study, logged):
    from pipeline.sinks import logstage

    for task in logstage.plan_log(study):
        src = recording.read_source(task.path)
        assert src == logstage.expected_source(task) and src["states"] and src["layout"] == recording.LAYOUT
        assert recording.read_source(logged / "recordings" / task.path.name) == src
        assert logstage.staleness(task.path, task) is None


def test_log_manifest_lists_digests(logged, tmp_path):
    r = cli("log", logged, "--run", "a-00", "-q", "--manifest", tmp_path / "m.txt")
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "m.txt").read_text().splitlines()
    assert [ln.split()[0] for ln in lines] == sorted(p.name for p in (logged / "recordings").glob("*.rrd"))
    src = recording.read_source(logged / "recordings" / "a-00.rrd")
    assert lines[0] == f"a-00.rrd layout={recording.LAYOUT} runs={src['runs']} states={src['states']}"
    before = (logged / "recordings" / "a-00.rrd").stat().st_mtime_ns
    msg = one_line_error(cli("log", logged, "--run", "a-00", "-q", "--manifest", tmp_path))  # a directory
    assert "--manifest" in msg and "a directory" in msg
    assert (logged / "recordings" / "a-00.rrd").stat().st_mtime_ns == before  # refused before rebuilding anything


def test_view_of_one_run_refuses_another_in_run(study):
    """`view STUDY/a-00 --run f-00` opened a-00 and said nothing of f-00."""
    msg = one_line_error(cli("view", study / "a-00", "--run", "f-00", "--web"))
    assert "--run f-00" in msg and "names run a-00 already" in msg


def test_view_refuses_stale_recordings(study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    shot = tmp_path / "x.png"
    # another run's recording under this run's name
    shutil.copy(d / "recordings" / "f-00.rrd", d / "recordings" / "a-00.rrd")
    msg = one_line_error(cli("view", d / "a-00", "--screenshot", shot))
    assert "stale" in msg and f"`disk-assembly log {d} --run a-00`" in msg
    assert cli("log", d, "--run", "a-00", "-q").exit_code == 0
    viewers.resolve_recording(d / "a-00")
    # the states table changed after the recording was built (e.g. DVC restored other tables)
    states = pd.read_parquet(d / "states" / "f-00.parquet")
    states.loc[3, "robot_x"] += 1e-9
    states.to_parquet(d / "states" / "f-00.parquet", index=False)
    msg = one_line_error(cli("view", d / "recordings" / "f-00.rrd", "--screenshot", shot))
    assert "stale" in msg and "f-00.parquet" in msg and "--run f-00" in msg
    # a runs row changed (another parameter) -> stale too
    runs = pd.read_parquet(d / "runs.parquet")
    runs.loc[runs["run_id"] == "a-00", "k3"] = 48
    runs.to_parquet(d / "runs.parquet", index=False)
    assert "--run a-00" in one_line_error(cli("view", d, "--run", "a-00", "--screenshot", shot))
    # rebuilt: fresh again; a recording outside any study directory is not checked
    assert cli("log", d, "-q").exit_code == 0
    from pipeline.sinks import logstage

    for rid in RUNS:
        viewers.resolve_recording(d / rid)
    loose = tmp_path / "loose.rrd"
    shutil.copy(study / "recordings" / "f-00.rrd", loose)
    logstage.check_fresh(loose)
    assert not shot.exists()


def test_a_missing_recording_names_the_command_that_can_make_it(study, tmp_path):
    """With the states kept, `log` makes the recording; without them only a new simulation can,
    so the hint must not send the user to a `log` that fails."""
    d = tmp_path / "s"
    shutil.copytree(study, d, ignore=shutil.ignore_patterns("recordings"))
    shot = tmp_path / "x.png"
    msg = one_line_error(cli("view", d / "a-00", "--screenshot", shot))
    assert f"`disk-assembly log {d} --run a-00`, then `disk-assembly view {d / 'a-00'}`" in msg
    (d / "states" / "a-00.parquet").unlink()
    msg = one_line_error(cli("view", d / "a-00", "--screenshot", shot))
    assert "disk-assembly log" not in msg and "--states --record" in msg
    assert "--states" in one_line_error(cli("log", d, "--run", "a-00", "-q"))
    assert viewers.replay_hint(study, list(RUNS), "X") == "`X`"
    assert not shot.exists()


def seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (k, 2) to the segment a-b."""
    d = b - a
    u = np.clip(((p - a) @ d) / max(float(d @ d), 1e-30), 0, 1)
    return np.linalg.norm(p - (a + u[:, None] * d), axis=1)


@pytest.mark.parametrize("rid", RUNS)
def test_robot_trail_is_its_path_and_hides_under_the_robot(stores, tables, rid):
    """The trail is logged as polylines (one per ~robot radius of path, each at its last state),
    simplified far below the line width: at every state the drawn trail ends under the robot's
    disk, and every state's position lies on the trail drawn by the end."""
    st, states = stores[rid], tables["states"][rid]
    bodies = tables["bodies"][tables["bodies"]["run_id"] == rid]
    radius = float(bodies.loc[bodies["body"] == "robot", "radius"].iloc[0])
    t = temporal_chunks(st, "/world/trails/robot").sort_by("step")
    strips = [np.array(s[0], dtype=np.float64) for s in t.column("LineStrips2D:strips").to_pylist()]
    ends = np.array([s[-1] for s in strips])
    at = np.searchsorted(t.column("step").to_numpy(), states["step"].to_numpy(), side="right") - 1
    xy = states[["robot_x", "robot_y"]].to_numpy()
    assert (at >= 0).all()
    hidden = np.linalg.norm(ends[at] - xy, axis=1)
    assert hidden.max() < radius - recording.ROBOT_TRAIL_RADIUS, hidden.max()
    assert len(t) < len(states) / 4  # far fewer rows than states
    steps = states["step"].to_numpy()
    tsteps = t.column("step").to_numpy()
    for k in range(1, len(strips)):  # the states each strip covers lie on it (within the tolerance)
        rows = np.flatnonzero((steps >= tsteps[k - 1]) & (steps <= tsteps[k]))
        s = strips[k]
        d = np.min([seg_distance(xy[rows], s[j], s[j + 1]) for j in range(len(s) - 1)], axis=0)
        assert d.max() <= recording.TRAIL_TOLERANCE + 1e-4, (k, d.max())


def test_trail_breaks_and_simplify():
    rng = np.random.default_rng(0)
    xy = np.cumsum(rng.normal(size=(500, 2)) * 0.1, axis=0)
    br = recording.trail_breaks(xy, 1.0)
    assert br[0] == 0 and br[-1] == len(xy) - 1 and (np.diff(br) > 0).all()
    length = np.r_[0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    for a, b in zip(br[:-1], br[1:], strict=True):  # within a strip, every point is < 1.0 of path from its start
        assert length[b - 1] - length[a] < 1.0
    keep = recording.simplify(xy, br, 0.05)
    assert keep[br].all() and keep.sum() < len(xy)
    line = np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]])
    assert recording.simplify(line, np.array([0, 3]), 1e-6).tolist() == [True, False, False, True]
    assert recording.trail_breaks(xy[:1], 1.0).tolist() == [0]


def test_several_runs_of_a_study_in_one_viewer(study, tmp_path):
    """`view STUDY_DIR [--goal G] [--run ID ...]`: the chosen recordings plus one layout (.rbl) for
    them all, with the recordings list (the blueprint panel) shown."""
    rec = study / "recordings"
    assert viewers.resolve_study_recordings(study) == [rec / "a-00.rrd", rec / "f-00.rrd"]
    assert viewers.resolve_study_recordings(study, goals=["f"]) == [rec / "f-00.rrd"]
    assert viewers.resolve_study_recordings(study, run_ids=["f-00", "a-00"]) == [rec / "a-00.rrd", rec / "f-00.rrd"]
    def panel_state(path):  # PanelState: 2 collapsed, 3 expanded
        r = RrdReader(path)
        (entry,) = r.blueprints()
        assert entry.application_id == recording.APPLICATION_ID
        for ch in r.stream(store=entry).collect().stream():
            if ch.entity_path == "/blueprint_panel":
                return ch.to_record_batch().column("PanelBlueprint:state").to_pylist()[0][0]

    assert panel_state(viewers.layout_file(study, tmp_path)) == 3
    assert panel_state(rec / "a-00.rrd") == 2


def test_viewers_module_does_not_import_rerun():
    """simulate imports it before forking its workers; rerun's runtime in the parent made Ctrl-C
    crash the parent (exit -11, tests/test_resume.py)."""
    import sys

    code = "import sys, pipeline.sinks.viewers; assert 'rerun' not in sys.modules, 'rerun imported'"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_full_disk_is_an_error_not_a_cut_off_recording(study, tables, tmp_path, monkeypatch):
    """Rerun's FileSink logged a failed write and went on, and the cut-off file was renamed into
    place; the stream is now written by Python, so the error reaches the run (and no file)."""
    import errno
    import pathlib

    rid = "a-00"
    target = tmp_path / f"{rid}.rrd"
    row = tables["runs"].loc[rid].to_dict()
    bodies = tables["bodies"][tables["bodies"]["run_id"] == rid]
    events = tables["events"][tables["events"]["run_id"] == rid]
    real = pathlib.Path.write_bytes

    def full(self, data):
        real(self, data[: len(data) // 2])  # what fitted
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(pathlib.Path, "write_bytes", full)
    with pytest.raises(OSError, match="No space"):
        recording.build_recording(row, bodies, tables["states"][rid], events, target)
    assert list(tmp_path.iterdir()) == []


def test_the_framing_tells_a_whole_recording_from_a_cut_one(study, tmp_path):
    from pipeline.sinks import rrd_framing

    whole = study / "recordings" / "a-00.rrd"
    data = whole.read_bytes()
    assert rrd_framing.is_whole(whole) and rrd_framing.without_footer(data) == data  # written without one
    cut = tmp_path / "cut.rrd"
    for n in (0, 11, 12 + 7, len(data) // 3, len(data) - 1):
        cut.write_bytes(data[:n])
        assert not rrd_framing.is_whole(cut), n
    cut.write_bytes(data + b"\0" * 5)  # bytes that are not a message after the last one
    assert not rrd_framing.is_whole(cut)
    # a stream with its footer (Rerun's own encoding) is whole, and without it reads the same
    rec = rr.RecordingStream(recording.APPLICATION_ID, recording_id="framing")
    memory = rec.memory_recording()
    rec.log("p", rr.Points2D([[1.0, 2.0]]), static=True)
    rec.log("q", rr.TextLog("hello"), static=True)
    full = memory.drain_as_bytes()
    (tmp_path / "footer.rrd").write_bytes(full)
    (tmp_path / "bare.rrd").write_bytes(rrd_framing.without_footer(full))
    assert len(rrd_framing.without_footer(full)) < len(full)
    assert rrd_framing.is_whole(tmp_path / "footer.rrd") and rrd_framing.is_whole(tmp_path / "bare.rrd")
    entities = [sorted(ch.entity_path for ch in store(tmp_path / f).stream()) for f in ("footer.rrd", "bare.rrd")]
    assert entities[0] == entities[1] and "/p" in entities[0]
    assert rrd_framing.without_footer(b"not an rrd") == b"not an rrd"
