"""One writer per study directory: a second writer exits 2 at once; a dead holder's lock is taken over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from pipeline.run.lock import LOCK_NAME

SIMULATE = [sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--no-record", "-q", "--jobs", "1"]


def _wait_for_holder(directory: Path, pid: int, timeout: float = 60.0) -> None:
    lock = directory / LOCK_NAME
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if lock.exists() and lock.read_text().strip() == str(pid):
            return
        time.sleep(0.02)
    raise AssertionError(f"process {pid} never took the lock of {directory}")


def _hold(directory: Path) -> subprocess.Popen:
    code = ("import sys, time; from pathlib import Path; from pipeline.run.lock import writer_lock\n"
            "with writer_lock(Path(sys.argv[1])):\n    print('held', flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(directory)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_second_writer_exits_2_and_first_finishes(tmp_path):
    d = tmp_path / "study"
    # the paper's 150 runs on one core: seconds of work, long enough for the second to arrive
    first = subprocess.Popen([*SIMULATE[:5], "paper", *SIMULATE[6:], "--out", str(d)], stderr=subprocess.PIPE,
                             text=True)
    try:
        _wait_for_holder(d, first.pid)
        t0 = time.monotonic()
        second = subprocess.run([*SIMULATE, "--out", str(d)], capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and str(d) in " ".join(lines) and f"process {first.pid}" in lines[0], lines
        assert time.monotonic() - t0 < 30  # at once: it does not wait for the first to finish
    finally:
        assert first.wait(timeout=300) == 0, first.stderr.read()
    runs = pd.read_parquet(d / "runs.parquet")
    assert len(runs) == len(list((d / "states").glob("*.parquet"))) > 0
    assert not list(d.rglob(".*.tmp"))


def test_log_is_refused_while_a_writer_holds_the_directory(tmp_path):
    d = tmp_path / "study"
    subprocess.run([*SIMULATE, "--out", str(d), "--run", "a-00"], check=True, timeout=300)
    holder = _hold(d)
    try:
        log = subprocess.run([sys.executable, "-m", "pipeline", "log", str(d), "-q"], capture_output=True,
                             text=True, timeout=120)
        assert log.returncode == 2 and f"process {holder.pid}" in log.stderr
        assert "--out" not in log.stderr  # log has none to give
        (d / "runs.parquet").unlink()  # a first simulate still writing: its tables are not there yet
        log = subprocess.run([sys.executable, "-m", "pipeline", "log", str(d), "-q"], capture_output=True,
                             text=True, timeout=120)
        assert log.returncode == 2 and f"process {holder.pid} is writing" in log.stderr, log.stderr
    finally:
        holder.kill()
        holder.wait()


def test_lock_of_a_killed_process_is_taken_over(tmp_path):
    d = tmp_path / "study"
    holder = _hold(d)
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait()
    assert (d / LOCK_NAME).read_text().strip() == str(holder.pid)  # the stale lock file is still there
    proc = subprocess.run([*SIMULATE, "--out", str(d), "--run", "a-00"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert len(pd.read_parquet(d / "runs.parquet")) == 1


def test_a_writer_that_fails_before_writing_leaves_the_directory_as_it_was(tmp_path):
    """Refused or failed before writing anything: no lock file among a user's files, no new empty directory.
    A directory it wrote to, or whose lock file was there already, keeps its lock file."""
    import pytest

    from pipeline.run.lock import writer_lock

    new = tmp_path / "new" / "study"
    with pytest.raises(KeyError), writer_lock(new):
        raise KeyError("refused")
    assert not new.exists() and (tmp_path / "new").is_dir()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    with pytest.raises(KeyboardInterrupt), writer_lock(mine):
        raise KeyboardInterrupt
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    with pytest.raises(KeyError), writer_lock(mine):
        (mine / ".checkpoints").mkdir()
        raise KeyError("after writing")
    assert (mine / LOCK_NAME).exists()
    with pytest.raises(KeyError), writer_lock(mine):  # the lock file was there before this writer
        raise KeyError("refused")
    assert (mine / LOCK_NAME).exists()
    with writer_lock(new):
        pass
    assert [p.name for p in new.iterdir()] == [LOCK_NAME]  # a writer that finished keeps it


def test_a_writer_whose_lock_file_is_removed_meanwhile_locks_the_new_one(tmp_path, monkeypatch):
    """A writer that failed removes the lock file it made while it still holds it; another writer that
    had opened that file then locks a file no longer there, and must try again rather than write unlocked."""
    import fcntl

    from pipeline.run import lock

    d = tmp_path / "study"
    d.mkdir()
    real_flock, calls = fcntl.flock, []

    def flock(fd, op):  # the first attempt's file goes away just after this writer locked it
        real_flock(fd, op)
        calls.append(os.fstat(fd).st_ino)
        if len(calls) == 1:
            (d / LOCK_NAME).unlink()

    monkeypatch.setattr(lock.fcntl, "flock", flock)
    with lock.writer_lock(d):
        assert len(calls) == 2 and os.stat(d / LOCK_NAME).st_ino == calls[1]
