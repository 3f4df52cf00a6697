"""The warm daemon: imports everything a command needs once, then forks a copy of itself per command.

Started by ``disk-assembly daemon start`` as ``python -m pipeline.cli.daemon_server SOCKET IDLE_S``
in a session of its own. A command's client (:mod:`pipeline.daemon_link`) sends its arguments,
working directory, environment and terminal; the daemon forks, and the fork becomes that command:
it takes the client's stdin, stdout and stderr, directory and environment, runs the typer app
as a cold command would, and sends the exit status back. Its local pool forks its workers from
itself (already warm) rather than starting a fork server. The daemon runs no Python thread and only
accepts, checks and forks; its native threads (pyarrow's allocator, rerun's runtime) are idle when it
forks, as in the fork server a cold command's workers come from.

What a fork inherits is what a cold command would have built for itself (the same modules and
kernels): a command's tables do not depend on whether a daemon ran it (``tests/test_daemon.py``).
"""

from __future__ import annotations

import atexit
import gc
import io
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from pipeline import daemon_link

_STARTED = time.time()


def warm() -> None:
    """What every command would import or load itself: the app, the table libraries, rerun, the kernels,
    and what typer and a study import on their first use (pydantic alone is a fifth of a second)."""
    import multiprocessing.popen_fork  # noqa: F401
    import multiprocessing.synchronize  # noqa: F401

    import pandas  # noqa: F401
    import pyarrow.pandas_compat  # noqa: F401
    import pyarrow.parquet  # noqa: F401
    import typer.main

    import pipeline.cli
    import pipeline.cli.progress  # noqa: F401
    import pipeline.model.sweep  # noqa: F401
    import pipeline.sinks.recording  # noqa: F401 - rerun
    import pipeline.studies  # noqa: F401
    from pipeline.run.runner import warm_up

    try:  # the dask extra: a Dask client's imports, 0.7-0.8 s of every `--executor dask` command
        import distributed  # noqa: F401
    except ImportError:
        pass
    group = typer.main.get_command(pipeline.cli.app)
    for name, args in (("simulate", ["--study", "paper"]), ("sweep", ["--study", "paper", "--grid", "k3=16"])):
        group.commands[name].make_context(name, args, resilient_parsing=True)  # type: ignore[attr-defined]
    warm_up()


def _text_stream(fd: int, write: bool) -> io.TextIOWrapper:
    raw = io.open(fd, "wb" if write else "rb", buffering=-1, closefd=False)  # noqa: UP020 - a raw fd
    tty = os.isatty(fd)
    return io.TextIOWrapper(raw, encoding="utf-8", errors="backslashreplace" if fd == 2 else "strict",
                            line_buffering=tty or fd == 2)


class _ClientGone(Exception):
    """The client went away (or was interrupted) before its command started: run nothing, say nothing."""


def _become_command(conn: socket.socket, msg: dict[str, Any]) -> int:
    """In the fork: take the client's terminal, directory and environment, and run its command.

    The client's stdin, stdout and stderr come with its GO, once this fork has answered: a
    daemon that is stopped or stuck never holds them (a pipe's reader, ``cmd | less``, would
    wait for their end while the client has long run the command cold)."""
    os.setpgid(0, 0)  # a group of its own with its workers: the client stops (Ctrl-Z) or ends them together
    os.chdir(msg["cwd"])
    os.umask(int(msg.get("umask", 0o022)))
    os.environ.clear()
    os.environ.update(msg["env"])
    if "dask.config" in sys.modules:  # read the Dask config files again, as a cold command would now
        import dask.config

        dask.config.refresh()
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    atexit._clear()  # the daemon's exit handlers (rerun's, multiprocessing's) are not this command's

    from pipeline.cli import app, common
    from pipeline.run import executors, lock

    executors.fork_workers_from_this_process()
    lock.CLIENT_PID = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                          struct.calcsize("3i")))[0]
    try:
        daemon_link.send(conn, {"pid": os.getpid()})
        conn.settimeout(None)
        go, fds, _, _ = socket.recv_fds(conn, 1, 3)
    except OSError:
        raise _ClientGone from None
    if go != daemon_link.GO or len(fds) != 3:  # the client gave up waiting, or was interrupted
        for fd in fds:
            os.close(fd)
        raise _ClientGone
    for target, fd in zip((0, 1, 2), fds, strict=True):
        os.dup2(fd, target)
        os.close(fd)
    sys.stdin, sys.stdout, sys.stderr = _text_stream(0, False), _text_stream(1, True), _text_stream(2, True)
    common.bind_consoles()

    def watch() -> None:  # the client's Ctrl-C, or the client gone: stop as a cold command would
        while True:
            try:
                data = conn.recv(64)
            except OSError:
                data = b""
            os.kill(os.getpid(), signal.SIGINT)
            if not data:
                return

    threading.Thread(target=watch, name="daemon-client", daemon=True).start()
    sys.argv = ["disk-assembly", *msg["run"]]
    code: int | str | None = 1
    try:
        app(args=msg["run"], prog_name="disk-assembly")
        code = 0
    except SystemExit as exc:
        code = exc.code
    finally:
        atexit._run_exitfuncs()
    if isinstance(code, str):
        print(code, file=sys.stderr)
        code = 1
    return int(code or 0)


def _child(conn: socket.socket, msg: dict[str, Any], listener: socket.socket) -> None:
    listener.close()
    code = 1
    try:
        code = _become_command(conn, msg)
    except _ClientGone:
        os._exit(0)
    except KeyboardInterrupt:
        code = 130
    except BaseException:  # noqa: BLE001 - reported on the client's stderr, as a cold command's would be
        sys.excepthook(*sys.exc_info())  # typer's formatted traceback, when it installed its hook
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the client closing after the status must not interrupt this
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    try:
        daemon_link.send(conn, {"exit": code})
    except OSError:
        pass
    os._exit(code)


def _refusal(msg: dict[str, Any], fingerprint: str, env: dict[str, str]) -> tuple[str, bool] | None:
    """Why this daemon must not run the command (and whether it should then exit), or None."""
    if msg.get("fingerprint") != fingerprint:
        return ("the daemon was started from other code (pipeline/ or an installed package has changed "
                "since) and has stopped; start it again with `disk-assembly daemon start`"), True
    theirs = daemon_link.import_time_env(msg.get("env", {}))
    if theirs != env:
        keys = sorted(k for k in set(theirs) | set(env) if theirs.get(k) != env.get(k))
        return (f"the daemon was started with other values of {', '.join(keys)}, which its libraries read "
                "when they were imported"), False
    return None


def serve(path: Path, idle_s: float) -> None:
    """Accept commands on ``path`` until ``stop``, SIGTERM, or ``idle_s`` without one running or starting."""
    fingerprint = daemon_link.fingerprint()  # before the imports: an edit made while they run is seen
    warm()
    gc.collect()
    gc.freeze()  # a fork's collections skip the daemon's objects: no pauses over them, no pages copied
    env = daemon_link.import_time_env(os.environ)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.unlink(missing_ok=True)
    listener.bind(str(tmp))
    os.chmod(tmp, 0o600)
    listener.listen(64)
    os.replace(tmp, path)  # only now can a client connect: the daemon is warm
    inode = path.stat().st_ino
    stop = False

    def on_term(signum: int, frame: Any) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    children: set[int] = set()
    served = 0
    last = time.monotonic()
    try:
        while not stop:
            ready, _, _ = select.select([listener], [], [], 1.0)
            while children:
                try:
                    pid, _ = os.waitpid(-1, os.WNOHANG)
                except ChildProcessError:
                    children.clear()
                    break
                if not pid:
                    break
                children.discard(pid)
                last = time.monotonic()
            if not children and time.monotonic() - last > idle_s:
                break
            if not ready:
                continue
            conn, _ = listener.accept()
            fds: list[int] = []
            with conn:
                try:
                    uid = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                             struct.calcsize("3i")))[1]
                    if uid != os.getuid():
                        continue
                    conn.settimeout(1.0)  # a client sends its request at once; one that stalls is dropped
                    msg, fds = daemon_link.receive(conn, max_fds=3)
                    conn.settimeout(None)
                    if "ping" in msg:
                        daemon_link.send(conn, {"pid": os.getpid(), "fingerprint": fingerprint, "served": served,
                                                "running": len(children), "started": _STARTED, "idle_s": idle_s,
                                                "python": sys.executable})
                    elif "stop" in msg:
                        daemon_link.send(conn, {"stopping": os.getpid(), "running": len(children)})
                        stop = True
                    elif "run" in msg:
                        why = _refusal(msg, fingerprint, env)
                        if why is not None:
                            daemon_link.send(conn, {"refused": why[0], "say": True})
                            stop = why[1]
                            continue
                        sys.stdout.flush()
                        sys.stderr.flush()
                        pid = os.fork()
                        if pid == 0:
                            try:
                                _child(conn, msg, listener)
                            finally:
                                os._exit(1)  # never back into this loop: the fork is a command, not a daemon
                        children.add(pid)
                        served += 1
                        last = time.monotonic()  # a command, not a ping, keeps the daemon alive
                except (OSError, ConnectionError, ValueError, KeyError):
                    traceback.print_exc()
                finally:
                    for fd in fds:
                        os.close(fd)
    finally:
        try:
            if path.stat().st_ino == inode:
                path.unlink()
        except OSError:
            pass
        listener.close()


if __name__ == "__main__":  # pragma: no cover - started by `disk-assembly daemon start`
    serve(Path(sys.argv[1]), float(sys.argv[2]))
