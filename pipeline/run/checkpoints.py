"""A study directory's checkpoints: which runs are finished, and their rows.

Each writer session appends one MessagePack record per finished run to its own log,
``.checkpoints/<session>.msgpack``, and flushes it: the record is in the operating system's
hands before the next run is reported, so a killed process keeps every run it reported, at the
cost of one ``write`` a run. (A JSON file a run, written and renamed, cost the parent about a
millisecond a run, up to several for runs with hundreds of events: as much as a short run.
MessagePack gives back the same Python types as JSON did, NaN included, ten times faster.)
A run is finished iff a whole record with the study's fingerprint (or that of a smaller study the
directory held before, every run of which this one has unchanged) holds it; a record cut off by
a kill does not decode and its run is simply redone. Sessions never share a log (the
directory's writer lock allows one writer at a time, and every session starts a new file), so
a torn record can only be the last of an old log.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import msgpack

from pipeline.sinks.tables import event_rows

SUFFIX = ".msgpack"


def _records(path: Path) -> Iterator[tuple[int, int, dict[str, Any]]]:
    """(offset, length, record) of every whole record of one log, up to the first that is not."""
    with open(path, "rb") as f:
        unpacker = msgpack.Unpacker(f, raw=False, strict_map_key=False)
        offset = 0
        while True:
            try:
                rec = next(unpacker)
            except StopIteration:  # the end, or a record cut off by a kill
                return
            except (ValueError, msgpack.UnpackException):  # not ours, or damaged: keep what came before
                return
            end = unpacker.tell()
            if isinstance(rec, dict):
                yield offset, end - offset, rec
            offset = end


def _decode(blob: bytes) -> dict[str, Any] | None:
    try:
        rec = msgpack.unpackb(blob, raw=False, strict_map_key=False)
    except (ValueError, msgpack.UnpackException):
        return None
    return rec if isinstance(rec, dict) else None


def _event_rows(record: dict[str, Any]) -> int:
    return event_rows(record.get("events", {}))


class Checkpoints:
    """The finished runs of one study directory under one fingerprint."""

    def __init__(self, directory: Path, fingerprint: str, earlier: frozenset[str] = frozenset()):
        """``earlier``: the fingerprints of smaller studies this one took the directory over from
        (``runner.prepare_directory``), whose records hold runs of this study too. New records
        carry ``fingerprint``."""
        self.directory = directory
        self.fingerprint = fingerprint
        self._accepted = frozenset([fingerprint, *earlier])
        self._where: dict[str, tuple[Path, int, int]] = {}  # run id -> (log, offset, length)
        self._events: dict[str, int] = {}  # run id -> its number of event rows
        self._log: IO[bytes] | None = None
        self._path: Path | None = None

    def scan(self) -> Iterator[dict[str, Any]]:
        """Index every whole record under this fingerprint (the first one of a run wins) and yield
        it, log by log."""
        logs = sorted(self.directory.glob(f"*{SUFFIX}")) if self.directory.is_dir() else []
        for log in logs:
            for offset, length, rec in _records(log):
                if rec.get("fingerprint") not in self._accepted:
                    continue
                run_id = rec.get("run", {}).get("run_id")
                if run_id is None or run_id in self._where:
                    continue
                self._where[run_id] = (log, offset, length)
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
        blob = msgpack.packb({"fingerprint": self.fingerprint, **record})
        offset = self._log.tell()
        self._log.write(blob)
        self._log.flush()
        run_id = record["run"]["run_id"]
        self._where[run_id] = (self._path, offset, len(blob))  # a redone run: its newest record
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
                rec = _decode(f.read(length))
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
    """The run ids in a study directory's checkpoint logs (any fingerprint, a redone run as often
    as it was recorded), for tests and tools that watch a study being written."""
    d = directory / ".checkpoints"
    ids = []
    for log in sorted(d.glob(f"*{SUFFIX}")) if d.is_dir() else []:
        ids += [rec["run"]["run_id"] for _, _, rec in _records(log) if "run" in rec]
    return ids
