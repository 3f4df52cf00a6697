"""The client's side of the warm daemon (``disk-assembly daemon start``): standard library only.

A command started cold pays about a second before its first run: Python, typer, numpy, pandas,
numba and the kernels from numba's cache (``benchmarks/scale.md``). The daemon pays that once
and forks a warm copy of itself for each command. This module is all a command imports
before it knows whether a daemon serves it, so it stays a few milliseconds: the socket's
path, the fingerprint of the code and environment a daemon must share with the command,
the messages, and ``run_in_daemon``, which hands the command line, the working directory,
the environment and the terminal's file descriptors over and relays Ctrl-C and the exit status.

A daemon started from other code (an edited package, another install) or another environment
refuses the command, which then runs cold, as it would without a daemon: the daemon never
changes what a command computes, only how soon it starts.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import struct
import sys
from pathlib import Path
from typing import Any

# the commands a daemon runs; the others start viewers or servers of their own and gain nothing
SERVED = frozenset({"simulate", "sweep", "log", "analyse", "policies", "studies"})
OFF_VALUES = frozenset({"0", "off", "no", "false"})
ON_VALUES = frozenset({"1", "on", "yes", "true", "auto"})  # the default: the daemon when one runs
# environment variables read at import time by the libraries a daemon has already imported:
# a command whose values differ runs cold rather than under the daemon's
IMPORT_TIME_ENV = ("NUMBA_", "PYTHON", "OMP_", "OPENBLAS_", "MKL_", "RERUN", "ARROW_", "PANDAS_", "DASK_")
_HEADER = struct.Struct("!I")
INTERRUPT = b"I"  # client -> command: Ctrl-C (or SIGTERM, SIGHUP) reached the client
GO = b"G"  # client -> command: start (the client has the command's pid and waits for its status)
ANSWER_TIMEOUT_S = 10.0


def package_dir() -> Path:
    return Path(__file__).resolve().parent


def socket_path() -> Path:
    """One daemon per checkout and interpreter, in a directory only this user can open.

    ``DISK_ASSEMBLY_DAEMON_DIR`` moves it (tests give each test its own)."""
    base = os.environ.get("DISK_ASSEMBLY_DAEMON_DIR") or (
        os.path.join(os.environ["XDG_RUNTIME_DIR"], "disk-assembly") if os.environ.get("XDG_RUNTIME_DIR")
        else f"/tmp/disk-assembly-{os.getuid()}")
    key = hashlib.sha1(f"{package_dir()}\0{sys.executable}".encode()).hexdigest()[:12]
    return Path(base) / f"{key}.sock"


def fingerprint() -> str:
    """The package's source files (path, size, mtime), the interpreter, and the installed
    packages' directories: any edit or install changes it. About a millisecond."""
    h = hashlib.sha1(f"{sys.executable}\0{sys.version}".encode())
    root = package_dir()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for name in sorted(filenames):
            if name.endswith((".py", ".yaml", ".toml")):
                st = os.stat(os.path.join(dirpath, name))
                h.update(f"{os.path.relpath(os.path.join(dirpath, name), root)}\0{st.st_size}\0{st.st_mtime_ns}\n"
                         .encode())
    for entry in sys.path:  # an install or uninstall adds or removes a directory here
        if entry.endswith("site-packages") and os.path.isdir(entry):
            h.update(f"{entry}\0{os.stat(entry).st_mtime_ns}\n".encode())
    return h.hexdigest()


def import_time_env(env: dict[str, str] | os._Environ[str]) -> dict[str, str]:
    return {k: v for k, v in env.items() if k.startswith(IMPORT_TIME_ENV) and not k.startswith("DISK_ASSEMBLY")}


def send(sock: socket.socket, message: dict[str, Any], fds: list[int] | None = None) -> None:
    data = json.dumps(message).encode()
    data = _HEADER.pack(len(data)) + data
    sent = socket.send_fds(sock, [data], fds) if fds else sock.send(data)
    if sent < len(data):
        sock.sendall(data[sent:])


def _read_exactly(sock: socket.socket, n: int, got: bytes = b"") -> bytes:
    while len(got) < n:
        chunk = sock.recv(n - len(got))
        if not chunk:
            raise ConnectionError("the other side closed the connection")
        got += chunk
    return got


def receive(sock: socket.socket, max_fds: int = 0) -> tuple[dict[str, Any], list[int]]:
    if max_fds:
        data, fds, _, _ = socket.recv_fds(sock, 65536, max_fds)
    else:
        data, fds = b"", []
    try:
        if max_fds and not data:
            raise ConnectionError("the other side closed the connection")
        data = _read_exactly(sock, _HEADER.size, data)
        (n,) = _HEADER.unpack(data[:_HEADER.size])
        body = _read_exactly(sock, _HEADER.size + n, data)[_HEADER.size:]
        return json.loads(body), list(fds)
    except BaseException:
        for fd in fds:  # a request cut short: its descriptors are not left open in the daemon
            os.close(fd)
        raise


def connect(path: Path | None = None, timeout_s: float = 2.0) -> socket.socket | None:
    """A connection to this checkout's daemon, or None when none is listening."""
    path = path or socket_path()
    if not path.exists():
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout_s)
    try:
        sock.connect(str(path))
    except OSError:  # a socket file left by a daemon that died: nobody listens
        sock.close()
        return None
    return sock


def request(message: dict[str, Any], path: Path | None = None) -> dict[str, Any] | None:
    """One question to the daemon (``ping``, ``stop``); None when none is listening."""
    sock = connect(path)
    if sock is None:
        return None
    with sock:
        try:
            send(sock, message)
            return receive(sock)[0]
        except (OSError, ConnectionError, ValueError):
            return None


class _Stop(BaseException):
    """A signal that reached the client before its command started: end here, run nothing."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def ensure_std_fds() -> None:
    """Open the null device on a closed stdin, stdout or stderr (``cmd >&-``): a socket opened
    later would take its number, and a command would write its output into that socket."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        if getattr(sys, name) is None:  # Python leaves it None when the descriptor was closed at its start
            setattr(sys, name, open(fd, "r" if fd == 0 else "w", closefd=False))  # noqa: SIM115


def run_in_daemon(argv: list[str]) -> int | None:
    """Run ``disk-assembly ARGV`` in the daemon and return its exit status; None when no daemon
    serves it (none running, another code or environment, a command it does not run, or
    ``DISK_ASSEMBLY_DAEMON=off``): the caller then runs it cold.

    Signals do to the command what they would do to a cold one: Ctrl-C interrupts it (it keeps
    its finished runs), SIGTERM and SIGHUP reach it and its workers (this client then returns the
    command's exit status, or dies of the signal if the command did), Ctrl-Z stops them with
    this client and ``fg`` or ``bg`` resumes them. Before the command has started, any of them
    ends the client and nothing runs."""
    setting = os.environ.get("DISK_ASSEMBLY_DAEMON", "").lower()
    if setting and setting not in OFF_VALUES | ON_VALUES and argv and argv[0] in SERVED:
        print(f"note: DISK_ASSEMBLY_DAEMON={setting}: expected one of {', '.join(sorted(OFF_VALUES | ON_VALUES))}; "
              "using the daemon if one runs", file=sys.stderr)
    if setting in OFF_VALUES or not argv or argv[0] not in SERVED:
        return None
    if sys.getprofile() is not None or sys.gettrace() is not None:  # a profiler wants this process
        return None
    sock = connect()
    if sock is None:
        return None
    group: list[int] = []  # the command's process group, once it has started
    forwarded: list[int] = []  # SIGTERM or SIGHUP passed on to it

    def on_signal(signum: int, frame: Any) -> None:
        if not group:
            raise _Stop(signum)
        if signum == signal.SIGINT:  # the command's watcher raises KeyboardInterrupt there
            try:
                sock.send(INTERRUPT)
            except OSError:
                pass
            return
        try:  # a command that handles it unwinds and reports its status; one that dies of it takes this client too
            os.killpg(group[0], signum)
        except OSError:
            pass
        forwarded.append(signum)

    def on_stop(signum: int, frame: Any) -> None:
        if group:
            try:
                os.killpg(group[0], signal.SIGSTOP)
            except OSError:
                pass
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTSTP)  # this client stops here, until fg or bg
        signal.signal(signal.SIGTSTP, on_stop)
        if group:
            try:
                os.killpg(group[0], signal.SIGCONT)
            except OSError:
                pass

    caught = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    before = {sig: signal.signal(sig, on_signal) for sig in caught}
    before[signal.SIGTSTP] = signal.signal(signal.SIGTSTP, on_stop)
    umask = os.umask(0)
    os.umask(umask)
    try:
        with sock:
            try:
                send(sock, {"run": argv, "cwd": os.getcwd(), "env": dict(os.environ), "umask": umask,
                            "fingerprint": fingerprint()})
                sock.settimeout(ANSWER_TIMEOUT_S)
                reply, _ = receive(sock)
                if "pid" in reply:
                    group.append(int(reply["pid"]))
                    # the command starts only now, with this terminal: a client that gave up never has it
                    # run too, and a daemon that never answered never held its descriptors
                    socket.send_fds(sock, [GO], [0, 1, 2])
                sock.settimeout(None)
            except TimeoutError:
                reply = {"refused": f"the daemon did not answer within {ANSWER_TIMEOUT_S:.0f} s (stopped or stuck? "
                         "see `disk-assembly daemon status`)", "say": True}
            except (OSError, ConnectionError, ValueError):
                reply = {"refused": "no answer from the daemon"}
            if "refused" in reply:
                for sig, handler in before.items():
                    signal.signal(sig, handler)
                if reply.get("say"):
                    print(f"disk-assembly: {reply['refused']}; running without the daemon", file=sys.stderr)
                return None
            while True:
                try:
                    reply, _ = receive(sock)
                except (OSError, ConnectionError, ValueError):
                    if forwarded:  # it died of the signal: so does this client, as a cold command would
                        signal.signal(forwarded[0], signal.SIG_DFL)
                        os.kill(os.getpid(), forwarded[0])
                    print("disk-assembly: the daemon's command ended without an exit status (it was killed); "
                          "see `disk-assembly daemon status`", file=sys.stderr)
                    return 1
                if "exit" in reply:
                    return int(reply["exit"])
    except _Stop as stop:
        for sig, handler in before.items():
            signal.signal(sig, handler)
        if stop.signum == signal.SIGINT:
            return 130
        signal.signal(stop.signum, signal.SIG_DFL)
        os.kill(os.getpid(), stop.signum)
        return 128 + stop.signum
