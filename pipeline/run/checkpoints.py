"""A study directory's checkpoints: which runs are finished, and their rows.

Each writer session appends one JSON line per finished run to its own log,
``.checkpoints/<session>.jsonl``, and flushes it: the line is in the operating system's hands
before the next run is reported, so a killed process keeps every run it reported, at the cost
of one ``write`` a run (a file a run, written and renamed, cost a millisecond of the parent's
time: a tenth of a short run). A run is finished iff a whole line with the study's fingerprint
holds it; a line cut off by a kill does not parse and its run is simply redone. Sessions never
share a log (the directory's writer lock allows one writer at a time, and every session starts
a new file), so a torn line can only be the last of an old log.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

SUFFIX = ".jsonl"


def _lines(path: Path) -> Iterator[tuple[int, bytes]]:
    """(offset, line) of every newline-terminated line of one log."""
    offset = 0
    with open(path, "rb") as f:
        for line in f:
            if line.endswith(b"\n"):
                yield offset, line
            offset += len(line)


def _parse(line: bytes) -> dict[str, Any] | None:
    try:
        blob = json.loads(line)
    except ValueError:
        return None
    return blob if isinstance(blob, dict) else None


def _event_rows(record: dict[str, Any]) -> int:
    return len(record.get("events", {}).get("run_id", ()))


class Checkpoints:
    """The finished runs of one study directory under one fingerprint."""

    def __init__(self, directory: Path, fingerprint: str):
        self.directory = directory
        self.fingerprint = fingerprint
        self._where: dict[str, tuple[Path, int, int]] = {}  # run id -> (log, offset, length)
        self._events: dict[str, int] = {}  # run id -> its number of event rows
        self._log: IO[bytes] | None = None
        self._path: Path | None = None

    def scan(self) -> Iterator[dict[str, Any]]:
        """Index every whole line under this fingerprint (the first one of a run wins) and yield
        its record, log by log."""
        logs = sorted(self.directory.glob(f"*{SUFFIX}")) if self.directory.is_dir() else []
        for log in logs:
            for offset, line in _lines(log):
                rec = _parse(line)
                if rec is None or rec.get("fingerprint") != self.fingerprint:
                    continue
                run_id = rec.get("run", {}).get("run_id")
                if run_id is None or run_id in self._where:
                    continue
                self._where[run_id] = (log, offset, len(line))
                self._events[run_id] = _event_rows(rec)
                yield rec

    def __contains__(self, run_id: str) -> bool:
        return run_id in self._where

    def append(self, record: dict[str, Any]) -> None:
        """Persist one finished run (``record["run"]["run_id"]`` names it)."""
        if self._log is None:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._path = self.directory / f"{os.getpid()}-{uuid.uuid4().hex[:12]}{SUFFIX}"
            self._log = open(self._path, "ab")  # noqa: SIM115 - held for the session, closed in close()
        assert self._path is not None
        line = json.dumps({"fingerprint": self.fingerprint, **record}, allow_nan=True).encode() + b"\n"
        offset = self._log.tell()
        self._log.write(line)
        self._log.flush()
        run_id = record["run"]["run_id"]
        self._where[run_id] = (self._path, offset, len(line))  # a redone run: its newest line
        self._events[run_id] = _event_rows(record)

    def event_rows(self, run_id: str) -> int:
        """How many event rows a finished run has (to size the chunks the tables are built in)."""
        return self._events[run_id]

    def read(self, run_ids: list[str]) -> list[dict[str, Any]]:
        """The records of ``run_ids`` (all finished), in that order, read back from the logs, so a
        resumed study and an uninterrupted one give the same types."""
        if self._log is not None:
            self._log.flush()
        out = []
        handles: dict[Path, IO[bytes]] = {}
        try:
            for run_id in run_ids:
                path, offset, length = self._where[run_id]
                f = handles.get(path)
                if f is None:
                    f = handles[path] = open(path, "rb")  # noqa: SIM115 - closed below
                f.seek(offset)
                rec = _parse(f.read(length))
                if rec is None:
                    raise OSError(f"{path}: the checkpoint of {run_id} changed while the tables were built")
                out.append(rec)
        finally:
            for f in handles.values():
                f.close()
        return out

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def checkpointed(directory: Path) -> list[str]:
    """The run ids in a study directory's checkpoint logs (any fingerprint), for tests and tools
    that watch a study being written."""
    d = directory / ".checkpoints"
    ids = []
    for log in sorted(d.glob(f"*{SUFFIX}")) if d.is_dir() else []:
        for _, line in _lines(log):
            rec = _parse(line)
            if rec is not None and "run" in rec:
                ids.append(rec["run"]["run_id"])
    return ids
