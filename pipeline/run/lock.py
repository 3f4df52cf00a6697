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


def _holder(path: Path) -> str:
    try:
        pid = path.read_text(encoding="utf-8").strip()
    except OSError:
        pid = ""
    return f"process {pid}" if pid.isdigit() else "another process"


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
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays (removing it would race a waiting writer)
