"""Files: atomic writes, partial-file cleanup, table reading and input-file parsing, for the whole package.

Every output is written under a temporary name beside its target (``.NAME.XXXX.tmp``) and
renamed when whole, so a reader never sees a half-written file under its final name and a
crash leaves the old file or none. The temporary file gets the permissions a plain ``open()``
would give (``mkstemp`` makes it owner-only).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.errors import InputError

if TYPE_CHECKING:  # imported where used: a local worker that writes no table never loads them
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

PARTIAL_GLOB = ".*.tmp"  # the temporary names below, for clean_partial_files


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temp_beside(path: Path, suffix: str = ".tmp") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.fchmod(fd, 0o666 & ~_umask())
    os.close(fd)
    return Path(name)


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit it replaces ``path``, on an error
    it is removed.
    """
    tmp = _temp_beside(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    """Write a table atomically (zstd; no pandas index)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp, compression="zstd")


class ParquetAppender:
    """One table written chunk by chunk (a row group each), so no caller holds it whole; it
    appears under ``path`` only on ``commit()``. Later chunks take the first chunk's schema.
    A single chunk gives the same bytes as ``write_parquet``.
    """

    def __init__(self, path: Path):
        self.path = path
        self.tmp = _temp_beside(path)
        self.writer: pq.ParquetWriter | None = None
        self.schema: pa.Schema | None = None

    def write(self, df: pd.DataFrame) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(df, schema=self.schema, preserve_index=False)
        if self.writer is None:
            self.schema = table.schema
            self.writer = pq.ParquetWriter(self.tmp, table.schema, compression="zstd")
        self.writer.write_table(table)

    def commit(self) -> None:
        if self.writer is None:
            import pandas as pd

            self.write(pd.DataFrame())
        assert self.writer is not None
        self.writer.close()
        os.replace(self.tmp, self.path)

    def discard(self) -> None:
        if self.writer is not None:
            self.writer.close()
        with contextlib.suppress(OSError):
            self.tmp.unlink(missing_ok=True)


def write_bytes(content: bytes, path: Path) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(content)


def write_text(text: str, path: Path) -> None:
    write_bytes(text.encode("utf-8"), path)


def parquet_is_whole(path: Path) -> bool:
    """Whether ``path`` begins and ends with Parquet's magic (``PAR1``): a file cut short, or
    overwritten with something else, does not. Eight bytes read, not the footer parsed."""
    try:
        with path.open("rb") as f:
            head = f.read(4)
            if f.seek(0, 2) < 12:
                return False
            f.seek(-4, 2)
            return head == b"PAR1" and f.read(4) == b"PAR1"
    except OSError:
        return False


def clean_partial_files(directory: Path, recursive: bool = True) -> None:
    """Remove the temporary files of writes that were cut off (a crash or a kill)."""
    if directory.is_dir():
        for tmp in directory.rglob(PARTIAL_GLOB) if recursive else directory.glob(PARTIAL_GLOB):
            tmp.unlink(missing_ok=True)


def read_table(path: Path) -> pd.DataFrame:
    """Read a Parquet table, turning a missing or corrupt file into a one-line InputError."""
    if not path.exists():
        raise InputError(f"{path}: missing (run `disk-assembly simulate` first)")
    import pandas as pd
    import pyarrow as pa

    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise InputError(f"{path}: not a readable Parquet table ({str(exc).splitlines()[0]}); if a study wrote "
                         "it, delete it and run the `simulate` or `sweep` that did again, which remakes it") from None


def no_tables(directory: Path) -> InputError:
    """Why ``directory`` has no study tables to read, and what to run: a study still running or
    cut short has its checkpoints but no runs.parquet yet, and is finished by its own command."""
    if not directory.is_dir():
        return InputError(f"{directory}: no such study directory (run `disk-assembly simulate` or `sweep` first)")
    if (directory / ".checkpoints").is_dir() or (directory / "study.json").exists():
        return InputError(f"{directory}: its study has not finished (no runs.parquet yet); run the `simulate` or "
                          "`sweep` command that started it again to finish it")
    return InputError(f"{directory}: not a study directory (no runs.parquet; run `disk-assembly simulate` first)")


def read_structured(path: Path) -> Any:
    """Parse a YAML or JSON input file (a study, a sweep, a problem), every failure a one-line InputError.

    Stricter than PyYAML and json in two ways a user would otherwise never see: a key given
    twice in one mapping is refused (both parsers keep the last one silently, so a study
    file's second ``k3:`` quietly replaced its first), and YAML floats in exponent form
    without a dot or a sign (``1e-9``, ``2.4e1``), which YAML 1.1 reads as strings, are numbers, as
    in YAML 1.2.
    """
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    if path.suffix.lower() == ".json":
        try:
            return json.loads(text, object_pairs_hook=_json_object(path))
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: not valid JSON ({str(exc).splitlines()[0]})") from None
    import yaml

    try:
        data = yaml.load(text, Loader=_strict_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0]
        raise InputError(f"{path}: not valid {path.suffix.lstrip('.').upper() or 'YAML'} ({first})") from None
    except _DuplicateKey as exc:
        raise InputError(f"{path}: {exc}") from None
    if data is None:  # an empty file (or comments only): every input file is a mapping
        raise InputError(f"{path}: empty; expected a mapping (a problem, study or sweep)")
    return data


class _DuplicateKey(Exception):
    pass


def _json_object(path: Path) -> Any:
    def build(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise InputError(f"{path}: key {key!r} is given twice in one object; give it once")
            out[key] = value
        return out

    return build


@functools.cache
def _strict_loader() -> type:
    import yaml

    class StrictLoader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    hash(key)
                except TypeError:
                    continue  # SafeLoader's own error follows
                if key in seen:
                    line = key_node.start_mark.line + 1
                    raise _DuplicateKey(f"key {key!r} is given twice in one mapping (lines {seen[key]} and {line}); "
                                        "give it once")
                seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep=deep)

    # YAML 1.2's floats with an exponent that has no dot or no sign (1e-9, 2.4e1): PyYAML (YAML 1.1) reads strings
    StrictLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
        list("-+.0123456789"))
    return StrictLoader
