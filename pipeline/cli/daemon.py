"""``disk-assembly daemon start | stop | status``: a warm process that commands start from.

With a daemon running, ``simulate``, ``sweep``, ``log``, ``analyse``, ``policies`` and ``studies``
from this checkout start in milliseconds instead of about a second, and their local pool's
workers are forks of a process that has loaded the kernels already (:mod:`pipeline.cli.daemon_server`).
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from pipeline import daemon_link
from pipeline.cli.common import err, out, user_errors
from pipeline.errors import InputError

START_TIMEOUT_S = 600.0
SOCKET_PATH_MAX = 107  # bytes of a Unix socket's path on Linux  # a fresh checkout compiles numba's cache first: a minute or two


def _private_dir(path: Path) -> None:
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = path.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise InputError(f"{path}: the daemon's directory must belong to you and be closed to others "
                         "(chmod 700), or set DISK_ASSEMBLY_DAEMON_DIR to another one")


def _wait_gone(pid: int, path: Path, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass
        if daemon_link.request({"ping": True}, path) is None and not path.exists():
            return True
        time.sleep(0.05)
    return False


@user_errors
def start(
    idle: Annotated[float, typer.Option("--idle", min=0.05, help="Minutes without a command after which the "
                                        "daemon exits.")] = 60.0,
) -> None:
    """Start a warm daemon for this checkout: later commands fork from it instead of starting cold.

    The daemon imports the package and loads the kernels once (2-3 s; a minute or two on a fresh
    checkout, which compiles them), then runs each `simulate`, `sweep`, `log`, `analyse`, `policies`
    or `studies` command of this checkout in a fork of itself, with the command's own directory,
    environment, umask and terminal; Ctrl-C, Ctrl-Z and kill reach it as they would a cold command.
    Results are the same as without it. A daemon started before the code or an installed package
    changed refuses the next command, which then runs without it, and stops; a command whose
    import-time settings (NUMBA_*, PYTHON*, OMP_*, ...) differ from the daemon's runs without it.
    Set DISK_ASSEMBLY_DAEMON=off to bypass a running daemon. Its socket and log are in
    $XDG_RUNTIME_DIR/disk-assembly/ or /tmp/disk-assembly-$UID/ (DISK_ASSEMBLY_DAEMON_DIR moves them).
    """
    path = daemon_link.socket_path()
    if len(os.fsencode(path.parent / f".{path.name}.{2**22}")) > SOCKET_PATH_MAX:
        raise InputError(f"{path.parent}: too long a directory for the daemon's socket (at most {SOCKET_PATH_MAX} "
                         "bytes in all); set DISK_ASSEMBLY_DAEMON_DIR to a shorter one")
    _private_dir(path.parent)
    with open(path.with_suffix(".start.lock"), "w") as lock:  # two starts at once: the second waits, then finds it
        fcntl.flock(lock, fcntl.LOCK_EX)
        _start(path, idle)


def _start(path: Path, idle: float) -> None:
    info = daemon_link.request({"ping": True}, path)
    if info is not None and info.get("fingerprint") == daemon_link.fingerprint():
        out.print(f"daemon already running (pid {info['pid']}, {path})")
        return
    if info is not None:  # started from other code: replace it
        daemon_link.request({"stop": True}, path)
        _wait_gone(int(info["pid"]), path)
    log = path.with_suffix(".log")
    t0 = time.perf_counter()
    with open(log, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli.daemon_server", str(path), str(idle * 60)],
                                stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                                cwd=daemon_link.package_dir().parent,  # the package it imports is this one
                                start_new_session=True)
    with err.status("starting the daemon (importing the package, loading the kernels)"):
        while True:
            info = daemon_link.request({"ping": True}, path)
            if info is not None and info.get("pid") == proc.pid:
                break
            if proc.poll() is not None:
                tail = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-5:]
                raise InputError(f"the daemon exited with status {proc.returncode} before it was ready; "
                                 f"its log {log}: " + " | ".join(tail))
            if time.perf_counter() - t0 > START_TIMEOUT_S:
                proc.terminate()
                raise InputError(f"the daemon was not ready after {START_TIMEOUT_S:.0f} s; see its log {log}")
            time.sleep(0.05)
    out.print(f"daemon ready in {time.perf_counter() - t0:.1f} s (pid {proc.pid}): simulate, sweep, log, analyse, "
              f"policies and studies now start warm. It exits after {idle:g} min without a command; "
              "`disk-assembly daemon stop` stops it now.")


@user_errors
def stop() -> None:
    """Stop this checkout's daemon. Commands it is running finish first; new ones start cold."""
    path = daemon_link.socket_path()
    reply = daemon_link.request({"stop": True}, path)
    if reply is None:
        out.print("no daemon running")
        return
    pid = int(reply["stopping"])
    if not _wait_gone(pid, path):
        raise InputError(f"the daemon (pid {pid}) did not stop within 30 s")
    running = int(reply.get("running", 0))
    out.print(f"daemon stopped (pid {pid})" + (f"; {running} command(s) it started still finishing" if running else ""))


@user_errors
def status() -> None:
    """Whether a daemon serves this checkout: its process, age, commands run, and whether its code is
    current. Exits 1 when none is running."""
    path = daemon_link.socket_path()
    info = daemon_link.request({"ping": True}, path)
    if info is None:
        out.print(f"no daemon running (it would listen at {path}); `disk-assembly daemon start` starts one")
        raise typer.Exit(1)
    current = info.get("fingerprint") == daemon_link.fingerprint()
    age = time.time() - float(info["started"])
    out.print(f"daemon running: pid {info['pid']}, up {age / 60:.1f} min, {info['served']} command(s) run, "
              f"{info['running']} running now, exits after {float(info['idle_s']) / 60:g} min idle; "
              f"code {'current' if current else 'changed since it started (the next command stops it)'}; {path}")
