"""Command of the analysis stage: ``analyse`` (see pipeline.analysis)."""

from __future__ import annotations

from pipeline.cli import app  # noqa: F401
