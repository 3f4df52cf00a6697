"""Commands of the recording stage: ``log`` and ``view`` (see pipeline.sinks.recording)."""

from __future__ import annotations

from pipeline.cli import app  # noqa: F401
