"""The warm daemon: a command it runs gives a cold command's tables, output, exit status and Ctrl-C."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from pipeline import daemon_link
from pipeline.run.checkpoints import checkpointed

from .test_study import read_all

STUDY = ["simulate", "--study", "paper", "--goal", "a", "--goal", "f", "-q"]  # 50 runs
N_RUNS = 50


def _env(directory: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "DISK_ASSEMBLY_DAEMON_DIR": str(directory), "DISK_ASSEMBLY_DAEMON": "on",
            "PYTHONUNBUFFERED": "1", **extra}


def cli(env: dict[str, str], *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def ping(env: dict[str, str]) -> dict | None:
    path = Path(env["DISK_ASSEMBLY_DAEMON_DIR"])
    socks = list(path.glob("*.sock"))
    return daemon_link.request({"ping": True}, socks[0]) if socks else None


def _start(idle_min: float = 10.0) -> dict[str, str]:
    directory = Path(tempfile.mkdtemp(prefix="da-", dir="/tmp"))  # a socket's path is at most 107 bytes
    env = _env(directory)
    r = cli(env, "daemon", "start", "--idle", str(idle_min), timeout=900)
    if r.returncode != 0 or "daemon ready" not in r.stdout:
        _stop(env)
        pytest.fail(r.stdout + r.stderr)
    return env


def _stop(env: dict[str, str]) -> None:
    info = ping(env)
    cli(env, "daemon", "stop")
    if info is not None:
        try:
            os.kill(int(info["pid"]), signal.SIGKILL)
        except ProcessLookupError:
            pass
    shutil.rmtree(env["DISK_ASSEMBLY_DAEMON_DIR"], ignore_errors=True)


@pytest.fixture(scope="module")
def daemon():
    env = _start()
    yield env
    _stop(env)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "study"
    r = cli(_env(Path("/nonexistent"), DISK_ASSEMBLY_DAEMON="off"), *STUDY, "--out", str(out))
    assert r.returncode == 0, r.stderr
    return read_all(out)


def test_a_command_the_daemon_runs_gives_the_cold_tables(tmp_path, daemon, reference):
    before = ping(daemon)["served"]
    r = cli(daemon, *STUDY, "-j", "2", "--out", str(tmp_path / "warm"))
    assert r.returncode == 0, r.stderr
    assert ping(daemon)["served"] == before + 1  # it did run in the daemon
    got = read_all(tmp_path / "warm")
    assert got.keys() == reference.keys() and len(got) == 3 + N_RUNS
    for k in got:
        assert got[k] == reference[k], k
    assert len(list((tmp_path / "warm" / "recordings").glob("*.rrd"))) == N_RUNS


def test_its_output_and_exit_status_reach_the_client(tmp_path, daemon):
    before = ping(daemon)["served"]
    r = cli(daemon, "studies")
    assert r.returncode == 0 and "paper:" in r.stdout, r.stderr
    r = cli(daemon, "simulate", "--study", "no-such-study", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "no-such-study" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = cli(daemon, "analyse", str(tmp_path / "nothing-here"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert ping(daemon)["served"] == before + 3


def _wait_for_checkpoints(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if len(checkpointed(out)) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the study ended before it could be interrupted: {proc.stderr.read().decode()}")
        time.sleep(0.005)
    pytest.fail("no checkpoints appeared")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_a_stopped_client_stops_its_command_which_resumes_to_the_same_tables(tmp_path, daemon, reference, sig):
    """Ctrl-C reaches the command through its client; a client killed outright stops it too
    (the command sees the connection close), and leaves the directory to the next writer."""
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *STUDY, "-j", "1", "--out", str(out)], env=daemon,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_checkpoints(out, 3, proc)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        assert "resume" in proc.stderr.read().decode()
    deadline = time.time() + 30
    while ping(daemon)["running"] and time.time() < deadline:  # the command, not only its client, stops
        time.sleep(0.05)
    assert ping(daemon)["running"] == 0
    done = len(checkpointed(out))
    assert done < N_RUNS, "the study finished before the signal: nothing was interrupted"
    r = cli(daemon, *STUDY, "--out", str(out))
    assert r.returncode == 0, r.stderr
    got = read_all(out)
    assert got.keys() == reference.keys()
    for k in got:
        assert got[k] == reference[k], k
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_a_second_writer_through_the_daemon_is_refused_by_the_lock(tmp_path, daemon):
    out = tmp_path / "study"
    first = subprocess.Popen([sys.executable, "-m", "pipeline", *STUDY, "-j", "1", "--out", str(out)], env=daemon,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_checkpoints(out, 1, first)
    second = cli(daemon, *STUDY, "--out", str(out))
    assert second.returncode == 2 and "is writing to this directory" in second.stderr, second.stderr
    assert first.wait(timeout=300) == 0


def test_a_command_with_other_import_time_settings_runs_cold(tmp_path, daemon):
    before = ping(daemon)["served"]
    env = {**daemon, "NUMBA_OPT": "2"}
    r = cli(env, "simulate", "--study", "smoke", "--run", "a-00", "-q", "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    assert "NUMBA_OPT" in r.stderr and "running without the daemon" in r.stderr
    assert ping(daemon)["served"] == before
    r = cli({**daemon, "DISK_ASSEMBLY_DAEMON": "off"}, "studies")
    assert r.returncode == 0 and r.stderr == "" and ping(daemon)["served"] == before


def test_a_daemon_from_other_code_refuses_and_stops(tmp_path):
    env = _start()
    try:
        sock = daemon_link.connect(next(Path(env["DISK_ASSEMBLY_DAEMON_DIR"]).glob("*.sock")))
        assert sock is not None
        with sock:
            daemon_link.send(sock, {"run": ["studies"], "cwd": str(tmp_path), "env": dict(os.environ),
                                    "fingerprint": "an older checkout"}, fds=[0, 1, 2])
            reply, _ = daemon_link.receive(sock)
        assert "refused" in reply and "other code" in reply["refused"]
        deadline = time.time() + 10
        while ping(env) is not None and time.time() < deadline:
            time.sleep(0.05)
        assert ping(env) is None
        r = cli(env, "daemon", "status")
        assert r.returncode == 1 and "no daemon running" in r.stdout
    finally:
        _stop(env)


def test_start_status_stop_and_the_idle_exit():
    env = _start(idle_min=0.05)  # 3 s
    try:
        r = cli(env, "daemon", "status")
        assert r.returncode == 0 and "code current" in r.stdout, r.stdout
        r = cli(env, "daemon", "start")
        assert r.returncode == 0 and "already running" in r.stdout
        deadline = time.time() + 30
        while ping(env) is not None and time.time() < deadline:
            time.sleep(0.1)
        assert ping(env) is None, "the daemon did not exit when idle"
        assert not list(Path(env["DISK_ASSEMBLY_DAEMON_DIR"]).glob("*.sock"))
    finally:
        _stop(env)
    env = _start()
    try:
        r = cli(env, "daemon", "stop")
        assert r.returncode == 0 and "daemon stopped" in r.stdout
        assert cli(env, "daemon", "status").returncode == 1
        assert "no daemon running" in cli(env, "daemon", "stop").stdout
    finally:
        _stop(env)


def test_a_daemon_directory_others_can_open_is_refused(tmp_path):
    directory = Path(tempfile.mkdtemp(prefix="da-", dir="/tmp"))
    try:
        directory.chmod(0o755)
        r = cli(_env(directory), "daemon", "start")
        assert r.returncode == 2 and "chmod 700" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not list(directory.glob("*.sock"))
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def test_files_get_the_commands_umask_not_the_daemons(tmp_path, daemon):
    args = [sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--run", "a-00", "-q"]
    modes = {}
    for name, env in (("cold", {**daemon, "DISK_ASSEMBLY_DAEMON": "off"}), ("warm", daemon)):
        out = tmp_path / name
        r = subprocess.run([*args, "--out", str(out)], env=env, capture_output=True, text=True, timeout=300,
                           preexec_fn=lambda: os.umask(0o077))
        assert r.returncode == 0, r.stderr
        modes[name] = {str(p.relative_to(out)) if p.parent.name != ".checkpoints" else "checkpoint":
                       p.stat().st_mode & 0o777 for p in out.rglob("*")}  # a checkpoint is named by its process
    assert modes["warm"] == modes["cold"]
    assert all(not mode & 0o077 for mode in modes["warm"].values())
