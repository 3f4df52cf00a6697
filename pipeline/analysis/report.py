"""The analyse stage: a study directory's tables in, summary / metrics / figures out.

Outputs (default ``runs/<study>/analysis/``), all computed from the Parquet tables alone and
byte-for-byte reproducible from them (no timestamps, fixed float formatting), so DVC sees
an unchanged output when the tables are unchanged:

- ``summary.parquet``, ``summary.csv``: one row per goal (``summary.summary_table``).
- ``metrics.json``: overall and per-goal numbers and the trend tests (``dvc metrics show``).
- ``trends.csv``: does each metric rise with difficulty (``summary.trend_table``).
- ``failures.csv``: one row per run that was not assembled, and how it ended.
- ``figures/*.png``: Figs. 6-9, the success rate and a panel of all (``figures``).
- a sweep only: ``points.parquet``, ``points.csv`` (one row per grid point, ``groups.by_group``)
  and ``figures/sensitivity.png`` (each grid key's values against the metrics): the per-goal
  rows above pool the grid points, which alone would hide what the sweep varied.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from pipeline.analysis import compare, figures, groups, summary
from pipeline.analysis.load import StudyTables, read_study
from pipeline.io import write_parquet, write_text

OUTPUT_FILES = ("summary.parquet", "summary.csv", "metrics.json", "trends.csv", "failures.csv")


@dataclass
class Analysis:
    tables: StudyTables
    summary: pd.DataFrame
    trends: pd.DataFrame
    failures: pd.DataFrame
    metrics: dict[str, Any]
    points: pd.DataFrame | None = None  # a sweep: one row per grid point, in the sweep's order
    written: list[Path] = field(default_factory=list)


def analyse(directory: Path | str) -> Analysis:
    """Compute everything the stage reports; write nothing."""
    tables = read_study(directory)
    table = summary.summary_table(tables.runs, tables.events)
    trends = summary.trend_table(tables.runs)
    failures = summary.failure_table(tables)
    runs = tables.runs
    points = None
    if "point" in runs and runs["point"].nunique() > 1:  # each grid key a column too, to pivot on
        points = groups.by_group(with_grid_values(runs), ["point", *grid_keys(runs["point"])])
    return Analysis(tables, table, trends, failures, summary.metrics(runs, table, trends), points)


def grid_keys(points: pd.Series) -> list[str]:
    """The parameters a sweep's grid varied, read from its point labels (``k1=8,k3=16``)."""
    keys: dict[str, None] = {}
    for label in points.astype(str).unique():
        keys.update({kv.split("=", 1)[0]: None for kv in label.split(",") if "=" in kv})
    return list(keys)


def with_grid_values(runs: pd.DataFrame) -> pd.DataFrame:
    """``runs`` with each grid key's value as the sweep's point gave it (a number where it is one).

    Not the run's own column of that name: ``policy`` names the policy a run's parameters are,
    so ``--grid policy=printed,planner --set next_part=farthest`` labels both points ``custom``,
    and grouping by that column pooled two grid points into one."""
    labels = runs["point"].astype(str)
    values: dict[str, dict[str, Any]] = {}
    for label in labels.unique():
        values[label] = {}
        for kv in label.split(","):
            if "=" in kv:
                key, text = kv.split("=", 1)
                try:
                    values[label][key] = float(text)
                except ValueError:
                    values[label][key] = text
    keys = grid_keys(runs["point"])
    return runs.assign(**{k: labels.map({lab: v.get(k) for lab, v in values.items()}) for k in keys})


def default_output_dir(directory: Path | str) -> Path:
    return Path(directory) / "analysis"


def write_outputs(result: Analysis, out_dir: Path, with_figures: bool = True) -> list[Path]:
    """Write the tables, the metrics JSON and (optionally) the figures; return the paths."""
    out_dir = Path(out_dir)
    written = []
    write_parquet(result.summary, out_dir / "summary.parquet")
    for name, df in (("summary.csv", result.summary), ("trends.csv", result.trends),
                     ("failures.csv", result.failures)):
        write_text(df.to_csv(index=False, lineterminator="\n"), out_dir / name)
    write_text(json.dumps(result.metrics, indent=2, allow_nan=False) + "\n", out_dir / "metrics.json")
    written += [out_dir / f for f in OUTPUT_FILES]
    if result.points is not None:
        write_parquet(result.points, out_dir / "points.parquet")
        write_text(result.points.to_csv(index=False, lineterminator="\n"), out_dir / "points.csv")
        written += [out_dir / "points.parquet", out_dir / "points.csv"]
    if with_figures:
        refs = compare.references(result.tables.runs)
        written += figures.save_difficulty_figures(result.summary, out_dir / "figures", refs)
        if result.points is not None:
            import matplotlib.pyplot as plt

            runs = result.tables.runs
            fig = groups.sensitivity_figure(with_grid_values(runs), grid_keys(runs["point"]))
            written.append(figures.save_figure(fig, out_dir / "figures" / "sensitivity.png"))
            plt.close(fig)
    if result.points is None:  # a sweep's breakdown left in this directory by an earlier analysis is not this one's
        for stale in (out_dir / "points.parquet", out_dir / "points.csv", out_dir / "figures" / "sensitivity.png"):
            stale.unlink(missing_ok=True)
    result.written = written
    return written
