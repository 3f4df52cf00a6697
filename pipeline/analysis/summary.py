"""Per-goal statistics of a study: the numbers behind the paper's Figs. 6-9."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

METRICS = ("npl", "rpl", "switches", "pi", "pi_budget")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a success rate: sound at 0 % and 100 %, unlike the normal one."""
    if n == 0:
        return (np.nan, np.nan)
    z = stats.norm.ppf(0.5 + confidence / 2)
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def per_goal(runs: pd.DataFrame, by: str = "goal") -> pd.DataFrame:
    """One row per goal (difficulty): success rate with its 95 % Wilson interval, and the
    mean and sample standard deviation of each metric over all runs of that goal.
    """
    rows = []
    for key, g in runs.groupby(by, sort=False, observed=True):
        n = len(g)
        k = int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        row = {by: key, "log10_beta": float(g["log10_beta"].mean()), "runs": n,
               "assembled": k, "success_rate": k / n, "success_lo": lo, "success_hi": hi}
        for m in METRICS:
            row[f"{m}_mean"] = float(g[m].mean())
            row[f"{m}_std"] = float(g[m].std(ddof=1)) if n > 1 else np.nan
        rows.append(row)
    out = pd.DataFrame(rows)
    return out.sort_values("log10_beta", ascending=False, ignore_index=True)
