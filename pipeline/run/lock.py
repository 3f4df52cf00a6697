"""One writer per study directory: an OS file lock taken by simulate, sweep and log.

The lock is ``fcntl.flock`` on ``DIR/.writer.lock``: the kernel releases it when the holder
exits, however it exits, so a lock left by a dead (even SIGKILLed) process is simply taken
over by the next writer. The file holds the holder's process id, for the one-line message
a second writer gets. Readers (analyse, view) take no lock: every file is replaced
atomically (:mod:`pipeline.io`), so they never see a partial one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from pipeline.errors import InputError

LOCK_NAME = ".writer.lock"


class DirectoryBusy(InputError):
    """Another process is writing to the directory."""


# set in a command the warm daemon runs: the pid of the client the user started, for the message
CLIENT_PID: int | None = None


def _holder(path: Path) -> str:
    try:
        words = path.read_text(encoding="utf-8").split()
    except OSError:
        words = []
    if not words or not words[0].isdigit():
        return "another process"
    if len(words) == 2 and words[1].isdigit():
        return f"process {words[1]} (through the daemon's process {words[0]})"
    return f"process {words[0]}"


@contextlib.contextmanager
def writer_lock(directory: Path, has_out: bool = True) -> Iterator[None]:
    """Hold the directory's writer lock for the block, or raise DirectoryBusy at once. ``has_out``:
    the command can be given another directory (simulate, sweep; not log)."""
    if directory.exists() and not directory.is_dir():
        raise InputError(f"{directory}: not a directory (--out names a directory: a new one, or a study's)")
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DirectoryBusy(f"{directory}: {_holder(path)} is writing to this directory; wait for it to "
                                f"finish{', or give this command another --out' if has_out else ''}") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}{f' {CLIENT_PID}' if CLIENT_PID else ''}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays (removing it would race a waiting writer)
