"""A study killed (or interrupted) at any moment resumes to exactly the uninterrupted tables."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.run.checkpoints import checkpointed

from .test_study import read_all

ARGS = ["-m", "pipeline", "simulate", "--study", "paper", "--goal", "a", "--goal", "f", "--jobs", "1", "-q"]
N_RUNS = 50


def start(out):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, *ARGS, "--out", str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_for_checkpoints(out, n, proc, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if len(checkpointed(out)) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the study ended before it could be interrupted: {proc.stderr.read().decode()}")
        time.sleep(0.005)
    pytest.fail("no checkpoints appeared")


def finish(out):
    r = subprocess.run([sys.executable, *ARGS, "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def reference(tmp_path_factory, ):
    out = tmp_path_factory.mktemp("ref") / "study"
    finish(out)
    return read_all(out)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT, signal.SIGTERM])
def test_interrupted_study_resumes_to_the_same_tables(tmp_path, reference, sig):
    out = tmp_path / "study"
    proc = start(out)
    wait_for_checkpoints(out, 3, proc)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    if sig != signal.SIGKILL:  # caught: the command unwinds, says so, and exits 128 + the signal
        assert proc.returncode == 128 + sig
        assert "finished runs are kept" in proc.stderr.read().decode()
    done = len(checkpointed(out))
    assert done < N_RUNS, "the study finished before the signal: nothing was interrupted"
    assert not (out / "runs.parquet").exists()  # the combined tables come only at the end
    finish(out)
    got = read_all(out)
    assert got.keys() == reference.keys()
    for k in got:
        assert got[k] == reference[k], k
    stray = [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert not stray
    assert len(list((out / "states").glob("*.parquet"))) == N_RUNS


def test_a_ctrl_c_swallowed_mid_run_still_stops_the_study():
    """A KeyboardInterrupt can be dropped where it lands (a destructor, a callback); the signal
    is remembered and raised again after the run in flight, and the handlers are put back."""
    from pipeline.run.stopping import stoppable

    for sig in (signal.SIGINT, signal.SIGTERM):
        with stoppable() as stop:
            stop.check()  # nothing yet
            try:
                os.kill(os.getpid(), sig)
                time.sleep(1)  # the handler runs here
            except KeyboardInterrupt:
                pass  # dropped, as in a destructor
            with pytest.raises(KeyboardInterrupt):
                stop.check()
        assert stop.exit_code == 128 + sig
    with stoppable() as stop:  # a repeat while the command unwinds is noted, not raised into the clean-up
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)
    assert stop.seen == [signal.SIGTERM, signal.SIGINT] and stop.exit_code == 143
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_signal_the_process_ignores_stays_ignored():
    """Started under ``nohup`` (SIGHUP ignored), a command must not start dying of a hang-up."""
    from pipeline.run.stopping import stoppable

    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stoppable():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, before)


def test_a_study_leaves_what_it_did_not_write_alone(tmp_path, warm):
    """--fresh empties only a directory a study wrote; the clean-up of cut-off writes looks only
    where a study writes (a user's `.notes.tmp` deeper down is not one of them)."""
    from typer.testing import CliRunner

    from pipeline.cli import app

    project = tmp_path / "project"
    (project / "recordings").mkdir(parents=True)
    (project / "recordings" / "mine.rrd").write_text("x")
    (project / "notes" / "deep").mkdir(parents=True)
    (project / "notes" / "deep" / ".draft.tmp").write_text("x")
    args = ["simulate", "--study", "smoke", "--run", "a-00", "--no-record", "-q", "-j", "1", "--out", str(project)]
    r = CliRunner().invoke(app, [*args, "--fresh"])
    assert r.exit_code == 2 and "not a study directory" in r.stderr, r.output
    assert (project / "recordings" / "mine.rrd").exists()
    assert sorted(p.name for p in project.iterdir()) == ["notes", "recordings"]  # no .writer.lock left either
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert (project / "notes" / "deep" / ".draft.tmp").exists() and (project / "runs.parquet").exists()
    (project / "states" / ".a-00.parquet.x.tmp").write_text("cut off")
    r = CliRunner().invoke(app, [*args, "--fresh"])  # now it is a study directory
    assert r.exit_code == 0, r.output
    assert not (project / "recordings").exists() or not (project / "recordings" / "mine.rrd").exists()
    assert not list((project / "states").glob(".*.tmp"))


def test_fresh_into_a_new_directory_runs(tmp_path, warm):
    """The writer lock is taken first and makes the directory: --fresh then saw a non-empty
    directory that no study wrote (only the lock in it) and refused to run."""
    from typer.testing import CliRunner

    from pipeline.cli import app

    out = tmp_path / "new"
    r = CliRunner().invoke(app, ["simulate", "--study", "smoke", "--run", "a-00", "--no-record", "-q", "-j", "1",
                                 "--out", str(out), "--fresh"])
    assert r.exit_code == 0, r.output
    assert (out / "runs.parquet").exists()


def test_a_damaged_per_run_file_is_made_again_not_reused(tmp_path, warm):
    """A resume reused any states table or recording that existed; one cut short (a full disk,
    a copy broken off) is now found and its run simulated again, the rest reused."""
    from typer.testing import CliRunner

    from pipeline.cli import app
    from pipeline.sinks import rrd_framing

    out = tmp_path / "s"
    args = ["simulate", "--study", "smoke", "--starts", "1", "-q", "-j", "1", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    before = read_all(out)
    rec, states = out / "recordings" / "a-00.rrd", out / "states" / "f-00.parquet"
    rec.write_bytes(rec.read_bytes()[:-100])
    states.write_bytes(states.read_bytes()[:-10])
    kept = (out / "recordings" / "f-00.rrd").stat().st_mtime_ns
    assert not rrd_framing.is_whole(rec)
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "note: 2 finished runs simulated again" in r.stderr and "a-00, f-00" in r.stderr
    assert rrd_framing.is_whole(rec)
    assert (out / "recordings" / "f-00.rrd").stat().st_mtime_ns != kept  # f-00 ran again for its states
    assert read_all(out) == before  # the states tables and the study's tables, bit for bit


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc").is_dir() or not hasattr(os, "pidfd_open"), reason="Linux only")
def test_a_killed_command_takes_its_pool_with_it(tmp_path):
    """The pool's workers are the fork server's children, not the command's: once they outlived a
    SIGKILLed command for ever (each blocked writing a batch to the result pipe nobody read), and
    kept the fork server and the resource tracker alive with them."""
    out = tmp_path / "study"
    cmd = [sys.executable, *ARGS[:-3], "--jobs", "2", "-q", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for_checkpoints(out, 3, proc)
    pool = _descendants(proc.pid)
    assert len(pool) >= 4, pool  # the resource tracker, the fork server and two workers
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.time() + 30
    while {p for p in pool if _alive(p)} and time.time() < deadline:
        time.sleep(0.05)
    assert not {p for p in pool if _alive(p)}
    finish(out)  # and the study resumes


def _signals_at_their_defaults() -> None:
    """In the child: a test run under ``nohup`` (or as a script's background job) passes SIGHUP (or
    SIGINT) on ignored, and the command, rightly, keeps ignoring it."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


@pytest.mark.skipif(not Path("/proc").is_dir() or not hasattr(os, "pidfd_open"), reason="Linux only")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_job_ended_by_its_scheduler_or_terminal_cleans_up(tmp_path, reference, sig):
    """SLURM or PBS end a job with SIGTERM to all its processes, a closed terminal sends SIGHUP
    to its process group. Both killed the command on the spot: multiprocessing's temporary
    directory was left behind, with a warning about leaked semaphores (or a dead resource
    tracker). Now the command unwinds as from Ctrl-C (to the group as a terminal sends it),
    leaves nothing, and the study resumes."""
    out, scratch = tmp_path / "study", tmp_path / "tmp"
    scratch.mkdir()
    cmd = [sys.executable, *ARGS[:-3], "--jobs", "2", "-q", "--out", str(out)]
    env = {**os.environ, "TMPDIR": str(scratch), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=_signals_at_their_defaults)
    wait_for_checkpoints(out, 3, proc)
    pool = _descendants(proc.pid)
    os.killpg(proc.pid, sig)
    stderr = proc.stderr.read().decode()  # to its end: the resource tracker holds it too
    proc.wait(timeout=60)
    assert proc.returncode == 128 + sig, stderr
    assert "finished runs are kept" in stderr and "resume" in stderr, stderr
    assert "leak" not in stderr and "Traceback" not in stderr, stderr
    assert not list(scratch.iterdir())
    deadline = time.time() + 30  # a worker killed by the signal may still be exiting
    while {p for p in pool if _alive(p)} and time.time() < deadline:
        time.sleep(0.05)
    assert not {p for p in pool if _alive(p)}
    assert len(checkpointed(out)) < N_RUNS, "the study finished before the signal: nothing was interrupted"
    finish(out)
    assert read_all(out) == reference
