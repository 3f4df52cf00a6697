"""`disk-assembly serve`: Rerun's catalog server over a study's recordings, queried like the viewer would."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.sinks import viewers
from tests.test_recording import free_port, listen_addresses, wait_listening

runner = CliRunner()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("serve") / "smoke"
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--starts", "2", "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    return out


def test_catalog_query_equals_the_tables(study):
    runs = pd.read_parquet(study / "runs.parquet").set_index("run_id")
    with viewers.catalog_server(study, port=0) as server:
        assert listen_addresses(int(viewers.catalog_url(server, "127.0.0.1").rsplit(":", 1)[1])) == {"127.0.0.1"}
        ds = server.client().get_dataset(viewers.dataset_name(study))
        assert sorted(ds.segment_ids()) == sorted(f"smoke_{rid}" for rid in runs.index)  # ids need no renaming
        table = ds.segment_table().to_pandas().set_index("property:run:run_id")
        for col in ("goal", "success", "switches", "steps", "termination"):
            got = table[f"property:run:{col}"].map(lambda v: v[0] if isinstance(v, (list, np.ndarray)) else v)
            assert got.sort_index().tolist() == runs[col].sort_index().tolist(), col
        for col in ("npl", "rpl"):
            got = table[f"property:run:{col}"].map(lambda v: v[0] if isinstance(v, (list, np.ndarray)) else v)
            np.testing.assert_array_equal(got.sort_index().to_numpy(float), runs[col].sort_index().to_numpy(float))
        # a dataframe query across every recording: the robot's rows per run = the states rows
        df = ds.filter_contents(["/world/robot"]).reader(index="step").to_pandas()
        counts = df.groupby("rerun_segment_id").size()
        want = {f"smoke_{rid}": len(pd.read_parquet(study / "states" / f"{rid}.parquet")) for rid in runs.index}
        assert counts.to_dict() == want
        rid = runs.index[0]
        one = df[df["rerun_segment_id"] == f"smoke_{rid}"].sort_values("step")
        xy = np.array([v[0] for v in one["/world/robot:Points2D:positions"]])
        states = pd.read_parquet(study / "states" / f"{rid}.parquet")
        np.testing.assert_allclose(xy, states[["robot_x", "robot_y"]].to_numpy(), atol=1e-4)


def test_serve_refuses_stale_recordings(study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    shutil.copy(d / "recordings" / "a-01.rrd", d / "recordings" / "a-00.rrd")
    r = runner.invoke(app, ["serve", str(d), "--port", "0"])
    assert r.exit_code == 2 and "stale" in r.stderr and f"disk-assembly log {d}" in r.stderr, r.output
    assert len(r.stderr.strip().splitlines()) == 1


def test_serve_refuses_a_study_with_a_recording_missing(study, tmp_path):
    """A deleted recording left its run out of the catalog without a word (5 segments for 6 runs)."""
    d = tmp_path / "s"
    shutil.copytree(study, d)
    (d / "recordings" / "a-01.rrd").unlink()
    r = runner.invoke(app, ["serve", str(d), "--port", "0"])
    assert r.exit_code == 2 and "a-01.rrd: missing" in r.stderr and f"disk-assembly log {d}" in r.stderr, r.output


def test_serve_names_a_bind_address_it_cannot_use(study):
    r = runner.invoke(app, ["serve", str(study), "--bind", "nohost.invalid", "--port", "0"])
    assert r.exit_code == 2 and r.stderr.startswith("error: --bind nohost.invalid:"), r.output
    assert len(r.stderr.strip().splitlines()) == 1


def test_serve_command_prints_the_address_and_listens_on_localhost(study):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "serve", str(study), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_listening(port, timeout=60)
        assert listen_addresses(port) == {"127.0.0.1"}
        time.sleep(0.5)
    finally:
        proc.terminate()
        stdout, _ = proc.communicate(timeout=30)
    assert f"rerun+http://127.0.0.1:{port}" in stdout


def _damage(path, how: str) -> None:
    data = path.read_bytes()
    if how == "flipped":  # the ends kept (its framing looks whole), bytes in the middle garbled
        mid = len(data) // 2
        path.write_bytes(data[:mid] + bytes(b ^ 0x5A for b in data[mid:mid + 2000]) + data[mid + 2000:])
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    else:
        path.write_bytes(b"")


@pytest.mark.parametrize("how", ["flipped", "truncated", "empty"])
def test_a_damaged_recording_is_one_line_in_serve_view_and_compare(study, tmp_path, how):
    """Rerun's reader raised a bare RuntimeError (lz4, 'exceeds file size'), printed as a traceback."""
    d = tmp_path / "s"
    shutil.copytree(study, d)
    bad = d / "recordings" / "a-01.rrd"
    _damage(bad, how)
    for args in (["serve", str(d), "--port", "0"], ["view", str(d / "a-01"), "--web", "--port", str(free_port())],
                 ["compare", str(d / "a-00"), str(d / "a-01"), "--out", str(tmp_path / "c.rrd")]):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert str(bad) in r.stderr and "Traceback" not in r.output, (args, r.output)
        assert len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    assert not (tmp_path / "c.rrd").exists()
    r = runner.invoke(app, ["log", str(d), "--run", "a-01"])  # the hint: rebuilding it mends it
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", str(d / "a-00"), str(d / "a-01"), "--out", str(tmp_path / "c.rrd")])
    assert r.exit_code == 0, r.output


def test_serve_names_a_leftover_recording_as_one_to_remove(study, tmp_path):
    """A recording of no run of the tables: `log` never removes it, so 'rebuild with log' sent the user round."""
    d = tmp_path / "s"
    shutil.copytree(study, d)
    shutil.copy(d / "recordings" / "a-00.rrd", d / "recordings" / "zz-01.rrd")
    r = runner.invoke(app, ["serve", str(d), "--port", "0"])
    assert r.exit_code == 2 and "zz-01.rrd: not a run of runs.parquet" in r.stderr, r.output
    assert "delete it" in r.stderr and "disk-assembly log" not in r.stderr
    r = runner.invoke(app, ["view", str(d / "zz-01"), "--web", "--port", str(free_port())])
    assert r.exit_code == 2 and "delete it" in r.stderr, r.output
    (d / "recordings" / "zz-01.rrd").unlink()
    with viewers.catalog_server(d, port=0):
        pass


def test_view_web_refuses_a_busy_grpc_port_before_it_starts(study):
    """It printed the web viewer's URL as if it worked, then the viewer's own 'Address already in use'."""
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = runner.invoke(app, ["view", str(study / "a-00"), "--web", "--port", str(port),
                                "--web-port", str(free_port())])
    assert r.exit_code == 2 and f"--port {port}: already in use" in r.stderr and "web viewer:" not in r.output
    same = free_port()
    r = runner.invoke(app, ["view", str(study / "a-00"), "--web", "--port", str(same), "--web-port", str(same)])
    assert r.exit_code == 2 and "must differ" in r.stderr, r.output


def _group_gone(pgid: int, timeout: float = 30.0) -> bool:
    import os

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
@pytest.mark.parametrize("command", ["view", "serve", "simulate"])
def test_a_served_viewer_ends_with_its_command_on_sigterm_and_sighup(study, tmp_path, command, sig):
    """The command died of the signal and left the `rerun` web server running (orphaned, holding its
    port, busy), and view its scratch directory; Ctrl-C alone cleaned up."""
    import contextlib
    import os
    import signal

    web = free_port()
    args = {"view": ["view", str(study / "a-00"), "--web", "--port", str(free_port()), "--web-port", str(web)],
            "serve": ["serve", str(study), "--port", "0", "--web", "--web-port", str(web)],
            "simulate": ["simulate", "--study", "smoke", "--run", "a-00", "--out", str(tmp_path / "s"), "-q",
                         "--serve-web", "--port", str(free_port()), "--web-port", str(web)]}[command]
    scratch = tmp_path / "tmp"
    scratch.mkdir()

    def defaults() -> None:  # as a shell starts it, whatever this test runner ignores (nohup)
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_DFL)

    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=defaults,
                            env={**os.environ, "TMPDIR": str(scratch), "DISK_ASSEMBLY_DAEMON": "off"})
    try:
        seen = ""
        if command == "simulate":  # the serving phase proper, after the study (a signal then was handled)
            while "still serving" not in seen and proc.poll() is None:
                seen += proc.stderr.readline()
        wait_listening(web, timeout=120)
        time.sleep(1.0)
        proc.send_signal(getattr(signal, sig))
        _, stderr = proc.communicate(timeout=60)
        stderr = seen + stderr
        gone = _group_gone(proc.pid)
    finally:
        with contextlib.suppress(ProcessLookupError):  # whatever is left, even when the test fails: no orphans
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + getattr(signal, sig), stderr
    assert "Traceback" not in stderr, stderr
    assert gone, "a child of the command outlived it"
    assert not [p.name for p in scratch.iterdir() if p.name.startswith("disk-assembly-view-")]
