"""Statistics grouped by a parameter or a policy: the numbers behind sweeps and comparisons.

Sweeps and policy comparisons write ordinary study tables in which every run carries all of
its parameters (and ``point``, ``params.policy``), so one grouping function serves both.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from pipeline.analysis.summary import METRICS, wilson_interval


def by_group(runs: pd.DataFrame, keys: str | list[str], timings: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per group: runs, success rate with its 95 % Wilson interval, mean and std of each
    metric over all runs, the same over assembled runs only, and compute time per run."""
    keys = [keys] if isinstance(keys, str) else list(keys)
    df = runs
    if timings is not None and len(timings):
        df = df.merge(timings, on="run_id", how="left")
    rows = []
    for key, g in df.groupby(keys, sort=False, observed=True):
        key = key if isinstance(key, tuple) else (key,)
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        row: dict[str, Any] = dict(zip(keys, key))
        row.update({"runs": n, "assembled": k, "success_rate": k / n, "success_lo": lo, "success_hi": hi})
        ok = g[g["success"]]
        for m in METRICS:
            row[f"{m}_mean"] = float(g[m].mean())
            row[f"{m}_std"] = float(g[m].std(ddof=1)) if n > 1 else np.nan
            row[f"{m}_ok_mean"] = float(ok[m].mean()) if len(ok) else np.nan
        if "compute_s" in g:
            row["compute_s_mean"] = float(g["compute_s"].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def versus(table: pd.DataFrame, key: str, reference: Any,
           metrics: tuple[str, ...] = ("switches", "rpl")) -> pd.DataFrame:
    """Each group against the reference group: relative change of each metric's mean over
    runs both assembled (paired by run where the tables allow it is left to the caller),
    and whether the success rate is at least the reference's."""
    ref = table[table[key] == reference]
    if ref.empty:
        raise ValueError(f"no group {reference!r} in column {key!r}")
    ref = ref.iloc[0]
    out = table[[key, "runs", "success_rate"]].copy()
    out["success_at_least_reference"] = table["success_rate"] >= ref["success_rate"] - 1e-12
    for m in metrics:
        out[f"{m}_change"] = table[f"{m}_mean"] / ref[f"{m}_mean"] - 1.0
    return out


def winners(vs: pd.DataFrame, key: str, reference: Any, threshold: float = 0.2,
            metrics: tuple[str, ...] = ("switches", "rpl")) -> list[str]:
    """Plain sentences: which groups beat the reference by ``threshold`` or more in a metric
    at an equal or higher success rate; computed, never written by hand."""
    lines = []
    ref_rate = float(vs.loc[vs[key] == reference, "success_rate"].iloc[0])
    for _, r in vs.iterrows():
        if r[key] == reference:
            continue
        for m in metrics:
            ch = r[f"{m}_change"]
            if ch <= -threshold and r["success_at_least_reference"]:
                lines.append(f"{r[key]} beats {reference} on {m} by {-ch:.0%} at a success rate of "
                             f"{r['success_rate']:.0%} (reference {ref_rate:.0%}).")
    if not lines:
        best = {m: vs.loc[vs[key] != reference].sort_values(f"{m}_change").iloc[0] for m in metrics}
        for m, r in best.items():
            lines.append(f"No group beats {reference} on {m} by {threshold:.0%} at an equal or higher success rate; "
                         f"the largest reduction is {r[key]}'s {-r[f'{m}_change']:.0%} at a success rate of "
                         f"{r['success_rate']:.0%}.")
    return lines


def swept_parameters(runs: pd.DataFrame) -> list[str]:
    """The parameters that take more than one value across the runs (what a sweep varied)."""
    from dataclasses import fields

    from pipeline.model.params import Params

    names = [f.name for f in fields(Params)]
    return [n for n in names if n in runs and runs[n].nunique(dropna=False) > 1]


def sensitivity_figure(runs: pd.DataFrame, params: list[str] | None = None):
    """One column per swept parameter: success rate (95 % Wilson interval) and each metric's mean
    (± std) against the parameter's value, pooled over the other parameters' values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = params or swept_parameters(runs)
    rows = ("success_rate", "npl", "rpl", "switches", "pi_budget")
    fig, axes = plt.subplots(len(rows), max(1, len(params)), figsize=(3.2 * max(1, len(params)), 2.2 * len(rows)),
                             squeeze=False, sharex="col")
    for j, p in enumerate(params):
        t = by_group(runs, p)  # in the order the values appear: a sweep's grid order for names
        numeric = pd.api.types.is_numeric_dtype(t[p])
        t = t.sort_values(p) if numeric else t
        x = t[p] if numeric else t[p].astype(str)
        for i, m in enumerate(rows):
            ax = axes[i, j]
            if m == "success_rate":
                ax.errorbar(x, t[m], yerr=[t[m] - t["success_lo"], t["success_hi"] - t[m]], fmt="o-", capsize=3)
                ax.set_ylim(-0.05, 1.05)
            else:
                ax.errorbar(x, t[f"{m}_mean"], yerr=t[f"{m}_std"], fmt="o-", capsize=3)
            if j == 0:
                ax.set_ylabel(m.replace("_", " "))
            if i == len(rows) - 1:
                ax.set_xlabel(p)
            ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def policy_figure(table: pd.DataFrame, key: str = "policy"):
    """Bars per policy: success rate and the mean of each metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ("success_rate", "switches_mean", "rpl_mean", "npl_mean", "pi_budget_mean")
    fig, axes = plt.subplots(1, len(cols), figsize=(3.0 * len(cols), 3.4))
    labels = table[key].astype(str).tolist()
    for ax, c in zip(axes, cols):
        ax.bar(range(len(labels)), table[c], color="tab:blue")
        ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=8)
        ax.set_title(c.replace("_mean", "").replace("_", " "))
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def success_vs_n_figure(runs: pd.DataFrame, key: str = "policy", panels: tuple[str, str] = ("fill", "layout")):
    """Success rate against N, one line per ``key`` value with its 95 % Wilson interval, one
    panel per (fill, layout) cell: how each policy scales, at a glance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows_key, cols_key = panels
    row_vals = sorted(runs[rows_key].dropna().unique())
    col_vals = sorted(runs[cols_key].dropna().unique())
    fig, axes = plt.subplots(len(row_vals), len(col_vals), figsize=(4.2 * len(col_vals), 2.9 * len(row_vals)),
                             squeeze=False, sharex=True, sharey=True)
    names = list(dict.fromkeys(runs[key].astype(str)))
    colors = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    for i, rv in enumerate(row_vals):
        for j, cv in enumerate(col_vals):
            ax = axes[i, j]
            cell = runs[(runs[rows_key] == rv) & (runs[cols_key] == cv)]
            if len(cell):
                t = by_group(cell, [key, "n_parts"]).sort_values([key, "n_parts"])
                for k, (name, g) in enumerate(t.groupby(key, sort=False)):
                    x = g["n_parts"] + 0.25 * (k - (len(names) - 1) / 2)  # dodge the bars apart
                    ax.errorbar(x, g["success_rate"], yerr=[g["success_rate"] - g["success_lo"],
                                                            g["success_hi"] - g["success_rate"]],
                                fmt="o-", capsize=2, ms=3, lw=1.2, color=colors[str(name)], label=str(name))
            ax.set_title(f"{rows_key} {rv:g}, {cols_key} {cv}" if isinstance(rv, float) else f"{rv}, {cv}",
                         fontsize=9)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel("assembled")
            if i == len(row_vals) - 1:
                ax.set_xlabel("N (parts)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig
