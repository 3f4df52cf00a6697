"""Difficulty-vs-metric figures (the paper's Figs. 6-9) and the success rate, from a summary table.

Figures are built on ``matplotlib.figure.Figure`` directly, never through pyplot: no global
state and no GUI backend, so they render the same headless (Agg), in a pipeline stage, in
tests and in a Jupyter kernel. The x axis is the destination log10 beta, reversed so that
difficulty grows to the right, as in the paper; where beta does not order the goals (goals
of different part counts, :mod:`pipeline.analysis.summary`), it is their difficulty rank.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from pipeline.analysis.summary import LABELS
from pipeline.io import atomic_path

# file stem -> (summary column prefix, title); the paper's figure numbers where it has one
DIFFICULTY_FIGURES: dict[str, tuple[str, str]] = {
    "fig6_npl": ("npl", "Fig. 6: normalised assembly path length"),
    "fig7_rpl": ("rpl", "Fig. 7: normalised robot path length"),
    "fig8_switches": ("switches", "Fig. 8: number of switches"),
    "fig9_pi": ("pi", "Fig. 9: final positioning inaccuracy"),
    "fig9b_pi_budget": ("pi_budget", "Positioning inaccuracy after 3 switches per part"),
}
SUCCESS_FIGURE = "success_rate"
PANEL_FIGURE = "figs6-9"
# no "Software: matplotlib x.y" tag: the bytes depend on the drawing only
PNG_METADATA = {"Software": None}
SHORT = {"npl": "npl", "rpl": "rpl", "switches": "switches", "pi": "pi = |b(t_f) - d|",
         "pi_budget": "|b - d| after 3 switches per part"}


def _by_beta(summary: pd.DataFrame) -> bool:
    """Whether the goals, in the summary's (difficulty) order, have falling log10 beta."""
    return bool((summary["log10_beta"].diff().dropna() < 0).all())


def _x(summary: pd.DataFrame) -> list[float]:
    return list(summary["log10_beta"]) if _by_beta(summary) else [float(i) for i in range(1, len(summary) + 1)]


def _difficulty_axis(ax, summary: pd.DataFrame) -> None:
    ax.grid(alpha=0.3)
    labels = [str(g) for g in summary["goal"]]
    if not _by_beta(summary):  # the goals by rank, named below: log10 beta compares only as many parts
        ax.set_xlabel("goal: more parts, then smaller log$_{10}$ β  (harder →)")
        ax.set_xticks(_x(summary), labels, rotation=60, ha="right", fontsize=7)
        return
    ax.set_xlabel("destination log$_{10}$ β  (harder →)")
    ax.invert_xaxis()
    top = ax.secondary_xaxis("top")
    top.set_xticks(list(summary["log10_beta"]), labels)
    top.tick_params(length=0, labelsize=8)


def metric_vs_difficulty(summary: pd.DataFrame, metric: str, ax=None, title: str | None = None,
                         reference: tuple[float, str] | None = None) -> Figure | None:
    """Mean ± std of ``metric`` per goal against destination log10 beta (or difficulty rank).

    ``reference`` = (value, label) draws a dashed line at a value the paper reports (e.g.
    npl ≈ 5). Returns the new Figure when ``ax`` is None, else draws into ``ax`` and returns None.
    """
    fig = None
    if ax is None:
        fig = Figure(figsize=(4.6, 3.2), layout="constrained")
        ax = fig.add_subplot()
    ax.errorbar(_x(summary), summary[f"{metric}_mean"], yerr=summary[f"{metric}_std"],
                fmt="o-", capsize=3, color="tab:blue", ecolor="tab:gray", lw=1.2, ms=5)
    if reference is not None:
        ax.axhline(reference[0], ls="--", lw=1, color="tab:red", label=reference[1])
        ax.legend(fontsize=8, loc="best")
    ax.set_ylabel(SHORT.get(metric, metric), fontsize=9)
    ax.set_title(title or LABELS.get(metric, metric), fontsize=10)
    _difficulty_axis(ax, summary)
    return fig


def success_vs_difficulty(summary: pd.DataFrame, ax=None) -> Figure | None:
    """Success rate per goal with its 95 % Wilson interval: what the paper does not report."""
    fig = None
    if ax is None:
        fig = Figure(figsize=(4.6, 3.2), layout="constrained")
        ax = fig.add_subplot()
    rate = summary["success_rate"]
    # the Wilson bounds can miss 0 or 1 by a rounding error: no negative error bars
    yerr = [(100 * (rate - summary["success_lo"])).clip(lower=0), (100 * (summary["success_hi"] - rate)).clip(lower=0)]
    ax.errorbar(_x(summary), 100 * rate, yerr=yerr, fmt="s-", capsize=3,
                color="tab:green", ecolor="tab:gray", lw=1.2, ms=5)
    for x, k, n in zip(_x(summary), summary["assembled"], summary["runs"], strict=True):
        ax.annotate(f"{k}/{n}", (x, 100 * k / n), textcoords="offset points", xytext=(0, 5), ha="center",
                    fontsize=7)
    ax.set_ylim(-5, 110)
    ax.set_ylabel("assembled runs (%), 95 % CI", fontsize=9)
    ax.set_title("Success rate", fontsize=10)
    _difficulty_axis(ax, summary)
    return fig


def difficulty_panel(summary: pd.DataFrame, references: dict[str, tuple[float, str]] | None = None) -> Figure:
    """Figs. 6-9 and the success rate on one page (2 x 3)."""
    references = references or {}
    fig = Figure(figsize=(12, 6.4), layout="constrained")
    axes = fig.subplots(2, 3)
    for ax, (metric, title) in zip(axes.flat, DIFFICULTY_FIGURES.values(), strict=False):
        metric_vs_difficulty(summary, metric, ax=ax, title=title, reference=references.get(metric))
    success_vs_difficulty(summary, ax=axes.flat[-1])
    return fig


def save_figure(fig: Figure, path: Path, dpi: int = 110) -> Path:
    """Write a PNG atomically (:func:`pipeline.io.atomic_path`), like every other output."""
    with atomic_path(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, metadata=PNG_METADATA)
    return path


def save_difficulty_figures(summary: pd.DataFrame, directory: Path,
                            references: dict[str, tuple[float, str]] | None = None) -> list[Path]:
    """Write one PNG per metric, the success rate and the panel; return their paths."""
    references = references or {}
    paths = []
    for stem, (metric, title) in DIFFICULTY_FIGURES.items():
        fig = metric_vs_difficulty(summary, metric, title=title, reference=references.get(metric))
        assert fig is not None  # a new figure when no axes are given
        paths.append(save_figure(fig, directory / f"{stem}.png"))
    fig = success_vs_difficulty(summary)
    assert fig is not None
    paths.append(save_figure(fig, directory / f"{SUCCESS_FIGURE}.png"))
    paths.append(save_figure(difficulty_panel(summary, references), directory / f"{PANEL_FIGURE}.png", dpi=90))
    return paths
