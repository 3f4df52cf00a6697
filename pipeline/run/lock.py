"""One writer per study directory: an OS file lock taken by simulate, sweep and log.

The lock is ``fcntl.flock`` on ``DIR/.writer.lock``: the kernel releases it when the holder
exits, however it exits, so a lock left by a dead (even SIGKILLed) process is simply taken
over by the next writer. The file holds the holder's process id, for the one-line message
a second writer gets. Readers (analyse, view) take no lock: every file is replaced
atomically (:mod:`pipeline.io`), so they never see a partial one.

A command refused or failed before it wrote anything leaves the directory as it found it: the
lock file it made is removed (and the directory, if it made that too and it is empty), so a
refused ``--fresh`` or a mistyped ``--out`` leaves no ``.writer.lock`` among a user's files. A
writer that locked a file which another removed meanwhile sees it and locks the new one.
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
    made_dir = not directory.exists()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_NAME
    while True:
        made_file = not path.exists()
        before = set(os.listdir(directory)) if made_file else set()
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DirectoryBusy(f"{directory}: {_holder(path)} is writing to this directory; wait for it to "
                                f"finish{', or give this command another --out' if has_out else ''}") from None
        if _same_file(fd, path):
            break
        os.close(fd)  # removed by a writer that failed before writing: lock the file there now
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}{f' {CLIENT_PID}' if CLIENT_PID else ''}\n".encode())
        yield
    except BaseException:
        if made_file and set(os.listdir(directory)) - {LOCK_NAME} <= before:  # nothing written: as it was
            path.unlink(missing_ok=True)  # while locked: a writer that opened it meanwhile retries
            if made_dir:
                with contextlib.suppress(OSError):  # not empty after all: leave it
                    directory.rmdir()
        raise
    finally:
        os.close(fd)  # releases the lock; the file stays (removing it would race a waiting writer)


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fd), os.stat(path))
    except FileNotFoundError:
        return False
