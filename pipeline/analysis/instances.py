"""Instances (goal-start) on which the runs of a sweep differ most, for `disk-assembly compare`."""

from __future__ import annotations

import re

import pandas as pd


def instance_of(run_id: str) -> str:
    """``p3-a-07`` -> ``a-07`` (a sweep's run id is ``p<point>-<goal>-<start>``)."""
    return re.sub(r"^p\d+-", "", run_id)


def most_different(runs: pd.DataFrame, by: str = "policy", metric: str = "switches", k: int = 3) -> pd.DataFrame:
    """The ``k`` instances whose runs differ most in ``metric`` across the values of ``by``
    (range of the metric), with that range; empty unless ``by`` takes several values."""
    if by not in runs.columns or metric not in runs.columns or runs[by].nunique() < 2:
        return pd.DataFrame(columns=["instance", "low", "high", "spread"])
    df = runs.assign(instance=runs["run_id"].astype(str).map(instance_of))
    g = df.groupby("instance")[metric].agg(["min", "max"]).rename(columns={"min": "low", "max": "high"})
    g["spread"] = g["high"] - g["low"]
    return g.sort_values(["spread", "high"], ascending=False).head(k).reset_index()
