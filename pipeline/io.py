"""Files: atomic writes, partial-file cleanup and table reading, for every writer in the package.

Every output is written under a temporary name beside its target (``.NAME.XXXX.tmp``) and
renamed when whole, so a reader never sees a half-written file under its final name and a
crash leaves the old file or none. The temporary file gets the permissions a plain ``open()``
would give (``mkstemp`` makes it owner-only).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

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
