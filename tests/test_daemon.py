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


def test_a_dask_command_the_daemon_runs_gives_the_cold_tables(tmp_path, daemon, reference):
    """The daemon has imported distributed (the dask extra) too; its command starts a local cluster."""
    pytest.importorskip("distributed")
    before = ping(daemon)["served"]
    r = cli(daemon, *STUDY, "--executor", "dask", "-j", "2", "--out", str(tmp_path / "dask"))
    assert r.returncode == 0, r.stderr
    assert ping(daemon)["served"] == before + 1
    assert read_all(tmp_path / "dask") == reference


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
    assert f"process {first.pid} (through the daemon's" in " ".join(second.stderr.split())  # the one the user started
    assert first.wait(timeout=300) == 0


@pytest.mark.parametrize("setting", ["NUMBA_OPT=2", "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=7"])
def test_a_command_with_other_import_time_settings_runs_cold(tmp_path, daemon, setting):
    before = ping(daemon)["served"]
    name, value = setting.split("=")
    env = {**daemon, name: value}
    r = cli(env, "simulate", "--study", "smoke", "--run", "a-00", "-q", "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    assert name in r.stderr and "running without the daemon" in r.stderr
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


def test_a_stuck_daemon_is_waited_for_ten_seconds_then_the_command_runs_cold_once(tmp_path):
    env = _start()
    try:
        pid = int(ping(env)["pid"])
        out = tmp_path / "s"
        os.kill(pid, signal.SIGSTOP)
        try:
            t0 = time.time()
            # pipes, read to their end (as `cmd | less` would): the stopped daemon was never sent the
            # client's descriptors (they go with the GO to a fork that answered), so it holds none of them
            done = subprocess.run([sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--run",
                                   "a-00", "--no-record", "-q", "--out", str(out)], env=env, capture_output=True,
                                  text=True, timeout=120)
            waited = time.time() - t0
        finally:
            os.kill(pid, signal.SIGCONT)
        rc, stderr = done.returncode, done.stderr
        assert rc == 0 and "did not answer within 10 s" in stderr, stderr
        assert waited >= daemon_link.ANSWER_TIMEOUT_S
        deadline = time.time() + 10  # the daemon takes the abandoned request now: its fork must not run it
        while ping(env)["served"] == 0 and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        assert ping(env)["running"] == 0
        assert checkpointed(out) == ["a-00"]
    finally:
        _stop(env)


def _command_pid(env: dict[str, str], timeout: float = 30) -> int:
    """The daemon's fork running the one command in flight (a child of the daemon)."""
    daemon_pid = int(ping(env)["pid"])
    deadline = time.time() + timeout
    while time.time() < deadline:
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == daemon_pid:
                return int(stat.parent.name)
        time.sleep(0.05)
    pytest.fail("no command process found")


def _wait_no_command(env: dict[str, str]) -> None:
    deadline = time.time() + 30
    while ping(env)["running"] and time.time() < deadline:
        time.sleep(0.05)
    assert ping(env)["running"] == 0


def test_a_killed_command_takes_its_workers_and_its_lock_with_it(tmp_path, daemon, reference):
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *STUDY, "-j", "2", "--out", str(out)], env=daemon,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoints(out, 3, proc)
    os.kill(_command_pid(daemon), signal.SIGKILL)
    _, stderr = proc.communicate(timeout=30)  # the workers die with it: nothing holds the client's connection
    assert proc.returncode == 1 and "ended without an exit status" in stderr, stderr
    _wait_no_command(daemon)
    r = cli(daemon, *STUDY, "--out", str(out))  # the lock is free, the study resumes
    assert r.returncode == 0, r.stderr
    assert read_all(out) == reference


def test_sigterm_ends_the_command_and_ctrl_z_stops_it(tmp_path, daemon, reference):
    out = tmp_path / "study"
    args = [sys.executable, "-m", "pipeline", *STUDY, "-j", "1", "--out", str(out)]
    # a process group of its own under this one: in an orphaned group (a session leader's, as under
    # CI or setsid) the kernel discards the stop of SIGTSTP, for a cold command as much as for this client
    proc = subprocess.Popen(args, env=daemon, stdout=subprocess.PIPE, stderr=subprocess.PIPE, process_group=0)
    _wait_for_checkpoints(out, 2, proc)
    proc.send_signal(signal.SIGTSTP)
    time.sleep(1.0)
    stopped_at = len(checkpointed(out))
    time.sleep(1.5)
    assert len(checkpointed(out)) == stopped_at, "the command went on while its client was stopped"
    proc.send_signal(signal.SIGCONT)
    _wait_for_checkpoints(out, stopped_at + 2, proc)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 143, stderr  # as a cold command exits, unwinding as from Ctrl-C
    assert "terminated (SIGTERM): finished runs are kept" in stderr.decode(), stderr
    assert "Traceback" not in stderr.decode(), stderr
    _wait_no_command(daemon)
    assert cli(daemon, *STUDY, "--out", str(out)).returncode == 0
    assert read_all(out) == reference


def test_a_closed_stdout_is_not_the_daemons_socket(tmp_path, daemon):
    for env in (daemon, {**daemon, "DISK_ASSEMBLY_DAEMON": "off"}):
        r = subprocess.run(["bash", "-c", f"'{sys.executable}' -m pipeline studies >&-"], env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and r.stderr == "", r.stderr


def test_a_request_cut_short_leaves_no_descriptor_in_the_daemon(daemon):
    read, write = os.pipe()
    sock = daemon_link.connect(next(Path(daemon["DISK_ASSEMBLY_DAEMON_DIR"]).glob("*.sock")))
    assert sock is not None
    with sock:
        socket_header = (1000).to_bytes(4, "big") + b'{"run": '  # promises 1000 bytes, sends 12
        import socket as socket_module

        socket_module.send_fds(sock, [socket_header], [write, write, write])
        os.close(write)
        time.sleep(2.0)  # the daemon gives up on the request after a second
    os.set_blocking(read, False)
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            if os.read(read, 1) == b"":  # every write end closed: the daemon kept none
                break
        except BlockingIOError:
            time.sleep(0.1)
    else:
        pytest.fail("the daemon still holds the request's descriptors")
    os.close(read)


def test_an_unknown_daemon_setting_is_noted_not_silently_taken_as_on(tmp_path, monkeypatch, capsys):
    from pipeline import daemon_link

    monkeypatch.setenv("DISK_ASSEMBLY_DAEMON_DIR", str(tmp_path))  # no daemon there
    monkeypatch.setenv("DISK_ASSEMBLY_DAEMON", "bogus")
    assert daemon_link.run_in_daemon(["simulate", "--study", "smoke"]) is None
    err = capsys.readouterr().err
    assert "DISK_ASSEMBLY_DAEMON=bogus: expected one of" in err and "off" in err
    for value in ("off", "on", "1", ""):
        monkeypatch.setenv("DISK_ASSEMBLY_DAEMON", value)
        assert daemon_link.run_in_daemon(["simulate", "--study", "smoke"]) is None
        assert capsys.readouterr().err == ""
