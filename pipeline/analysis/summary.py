"""Per-goal statistics of a study: the numbers behind the paper's Figs. 6-9, and how runs fail.

Difficulty is the paper's: a goal is harder the smaller its destination log10 beta. Goals are
therefore ordered by decreasing ``log10_beta`` and ranked 1 (easiest) upwards. Every metric
here is "larger is worse", so "worsens with difficulty" means "rises as log10 beta falls".

Beta is a product over the parts, so it only compares goals of as many parts: in a study whose
goals differ in part count (the generated and hard ones, where a "goal" is a cell of random
instances), more parts rank harder first, and log10 beta orders the goals of one part count.
The trend tests pair runs by start only where every goal is run from the same starts.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from pipeline.trajectory import TERMINATIONS

if TYPE_CHECKING:
    from pipeline.analysis.load import StudyTables

METRICS = ("npl", "rpl", "switches", "pi", "pi_budget")
LABELS = {
    "npl": "normalised assembly path length npl",
    "rpl": "normalised robot path length rpl",
    "switches": "number of switches",
    "pi": "final positioning inaccuracy pi",
    "pi_budget": "positioning inaccuracy after 3 switches per part",
    "switches_per_part": "switches per part",
    "failure": "failure (not assembled)",
}
# switch events that are local failures the automaton recovers from (a failed mate, a move
# that achieved nothing); their counts per run say how hard the scheme had to work
EVENT_FAILURES = ("mate_blocked", "move_no_progress")
# scipy.stats.norm.ppf(0.975), as scipy computes it: importing scipy.stats is 0.3-0.5 s, the
# larger part of `simulate`'s summary of a short study, which needs only this quantile
_Z = {0.95: 1.959963984540054}


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a success rate: sound at 0 % and 100 %, unlike the normal one."""
    if n == 0:
        return (np.nan, np.nan)
    if confidence in _Z:
        z = _Z[confidence]
    else:
        from scipy import stats

        z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    # at 0 % (100 %) the bound is exactly 0 (1); the formula misses it by a rounding error
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (float(lo), float(hi))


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
    if by != "goal":
        return out.sort_values("log10_beta", ascending=False, ignore_index=True)
    rank = {g: i for i, g in enumerate(difficulty_order(runs))}
    return out.sort_values("goal", key=lambda c: c.astype(str).map(rank), ignore_index=True)


def beta_ranks_goals(runs: pd.DataFrame) -> bool:
    """Whether log10 beta alone orders the goals: all of them have as many parts."""
    return "n_parts" not in runs or runs["n_parts"].nunique() <= 1


def difficulty_order(runs: pd.DataFrame) -> list[str]:
    """Goal labels from easiest to hardest: by decreasing destination log10 beta, after the
    part count where goals differ in it (the module's docstring says why)."""
    g = runs.groupby("goal", observed=True)
    key = pd.DataFrame({"beta": g["log10_beta"].mean()})
    key["parts"] = g["n_parts"].mean() if "n_parts" in runs else 0
    key = key.sort_values(["parts", "beta"], ascending=[True, False], kind="stable")
    return [str(x) for x in key.index]


def shared_starts(runs: pd.DataFrame) -> bool:
    """Whether every goal is run from the same starts (the paper's common random numbers): each
    start index has one seed and one part count under every goal. A generated study's cells
    draw instances of their own, so its ``config`` 0 of two cells are unrelated problems."""
    if "seed" not in runs or "config" not in runs:
        return False
    cols = ["seed", "n_parts"] if "n_parts" in runs else ["seed"]
    return bool((runs.groupby("config", observed=True)[cols].nunique() <= 1).all().all())


def with_derived(runs: pd.DataFrame) -> pd.DataFrame:
    """``runs`` plus the columns analysis derives per run (switches per part, failure)."""
    out = runs.copy()
    out["switches_per_part"] = out["switches"] / out["n_parts"]
    out["failure"] = (~out["success"].astype(bool)).astype(float)
    return out


def summary_table(runs: pd.DataFrame, events: pd.DataFrame | None = None) -> pd.DataFrame:
    """The study's summary: ``per_goal`` plus difficulty rank, switches per part, the count of
    each termination reason and (with ``events``) the mean number of local failures per run.

    Every termination reason gets a column, zero or not, so that the schema does not depend
    on what happened to occur.
    """
    runs = with_derived(runs)
    out = per_goal(runs)
    out.insert(1, "difficulty", np.arange(1, len(out) + 1))
    grouped = runs.groupby("goal", observed=True)
    spp = grouped["switches_per_part"]
    out["switches_per_part_mean"] = out["goal"].map(spp.mean())
    out["switches_per_part_std"] = out["goal"].map(spp.std(ddof=1))
    counts = pd.crosstab(runs["goal"], runs["termination"])
    for t in TERMINATIONS:
        out[f"term_{t}"] = out["goal"].map(counts[t] if t in counts else {}).fillna(0).astype(np.int64)
    other = sorted(set(counts.columns) - set(TERMINATIONS))
    for t in other:  # a reason this code does not know yet: keep it visible, never drop runs
        out[f"term_{t}"] = out["goal"].map(counts[t]).fillna(0).astype(np.int64)
    if events is not None:
        per_run = _event_counts(runs, events)
        for reason in EVENT_FAILURES:
            out[f"{reason}_mean"] = out["goal"].map(per_run.groupby("goal", observed=True)[reason].mean())
    return out


def _event_counts(runs: pd.DataFrame, events: pd.DataFrame) -> pd.DataFrame:
    """One row per run: how many events of each local-failure reason it had (0 if none)."""
    counts = pd.DataFrame(index=runs["run_id"].astype(str))
    ev = events[events["reason"].astype(str).isin(EVENT_FAILURES)] if len(events) else events
    for reason in EVENT_FAILURES:
        n = ev[ev["reason"].astype(str) == reason].groupby("run_id").size() if len(ev) else pd.Series(dtype=int)
        counts[reason] = counts.index.map(n).fillna(0).astype(np.int64)
    counts["goal"] = runs["goal"].to_numpy()
    return counts.reset_index(names="run_id")


def termination_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Long form: goal x termination reason -> number of runs (only reasons that occurred)."""
    order = difficulty_order(runs)
    t = runs.groupby(["goal", "termination"], observed=True).size().rename("runs").reset_index()
    t["difficulty"] = t["goal"].map({g: i + 1 for i, g in enumerate(order)})
    return t.sort_values(["difficulty", "termination"], ignore_index=True)


def trend(runs: pd.DataFrame, metric: str) -> dict[str, Any]:
    """Does ``metric`` rise with difficulty? A one-sided test that uses the shared starts.

    Where every goal is run from the same starting configurations (common random numbers, as
    in the paper), the test compares goals within each start: Page's L test for an ordered
    alternative (goals in increasing difficulty) when there are three goals or more, the
    Wilcoxon signed-rank test on hardest minus easiest when there are two. Where the goals'
    runs are unrelated (``shared_starts`` is false), it is Kendall's tau between the goal's
    difficulty rank and the metric over all runs (the Jonckheere-Terpstra test for ordered
    groups). Spearman's rho over all runs is reported as the descriptive effect size.
    """
    from scipy import stats

    runs = with_derived(runs) if metric in ("switches_per_part", "failure") else runs
    order = difficulty_order(runs)
    rank = runs["goal"].astype(str).map({g: i for i, g in enumerate(order)})
    res: dict[str, Any] = {"metric": metric, "goals": len(order), "test": "", "blocks": 0,
                           "p_value": math.nan, "p_fall": math.nan, "spearman_rho": math.nan,
                           "easiest_mean": math.nan, "hardest_mean": math.nan, "hardest_worse_frac": math.nan}
    values = runs[metric].astype(float)
    if values.nunique() > 1 and rank.nunique() > 1:
        res["spearman_rho"] = float(stats.spearmanr(rank, values).statistic)
    if len(order) < 2:
        return res
    by_goal = runs.groupby("goal", observed=True)[metric].mean()
    res["easiest_mean"] = float(by_goal[order[0]])
    res["hardest_mean"] = float(by_goal[order[-1]])
    if not shared_starts(runs):
        ok = np.isfinite(values.to_numpy())
        if values[ok].nunique() > 1 and rank[ok].nunique() > 1:
            res["test"] = "kendall"
            res["p_value"] = float(stats.kendalltau(rank[ok], values[ok], alternative="greater").pvalue)
            res["p_fall"] = float(stats.kendalltau(rank[ok], values[ok], alternative="less").pvalue)
        return res
    wide = runs.pivot_table(index="config", columns="goal", values=metric, aggfunc="mean", observed=True)
    wide = wide.reindex(columns=order).dropna()
    res["blocks"] = len(wide)
    if len(wide) == 0:
        return res
    diff = wide[order[-1]] - wide[order[0]]
    res["hardest_worse_frac"] = float((diff > 0).mean())
    if len(order) >= 3 and len(wide) >= 2:
        res["test"] = "page"
        res["p_value"] = float(stats.page_trend_test(wide.to_numpy()).pvalue)
        res["p_fall"] = float(stats.page_trend_test(wide.to_numpy()[:, ::-1]).pvalue)
    elif len(order) == 2 and (diff != 0).any():
        res["test"] = "wilcoxon"
        res["p_value"] = float(stats.wilcoxon(diff[diff != 0], alternative="greater").pvalue)
        res["p_fall"] = float(stats.wilcoxon(diff[diff != 0], alternative="less").pvalue)
    return res


def trend_table(runs: pd.DataFrame, metrics: tuple[str, ...] = (*METRICS, "switches_per_part", "failure"),
                alpha: float = 0.05) -> pd.DataFrame:
    """``trend`` for every metric; ``worsens`` (``improves``) = the one-sided test for a rise
    (a fall) with difficulty rejects at ``alpha``.
    """
    t = pd.DataFrame([trend(runs, m) for m in metrics])
    t["worsens"] = t["p_value"] < alpha
    t["improves"] = t["p_fall"] < alpha
    return t


def failure_table(tables: StudyTables) -> pd.DataFrame:
    """One row per run that was not assembled: how it ended and which parts were left off goal.

    The parts left off goal come from the last logged state and the goals in bodies.parquet;
    for a study simulated with ``--no-states`` they are unknown (``parts_off_goal`` = -1).
    """
    runs = tables.runs
    failed = runs[~runs["success"].astype(bool)]
    rows = []
    for _, r in failed.iterrows():
        rid = str(r["run_id"])
        parts = tables.run_bodies(rid)
        parts = parts[parts["body"] != "robot"]
        tol = float(r["goal_tol"]) if "goal_tol" in r.index else 0.05
        off: list[str] | None = None
        if tables.has_states(rid):
            last = tables.states(rid).iloc[-1]
            off = []
            for _, b in parts.iterrows():
                err = math.hypot(last[f"{b['body']}_x"] - b["goal_x"], last[f"{b['body']}_y"] - b["goal_y"])
                if err > tol:
                    off.append(f"{b['body']} ({err:.2f})")
        ev = tables.run_events(rid)
        last_fail = ev[ev["reason"].astype(str).isin(("mate_blocked", "move_blocked", "move_no_progress"))]
        rows.append({
            "run_id": rid, "goal": r["goal"], "log10_beta": r["log10_beta"], "termination": r["termination"],
            "switches": r["switches"], "pi": r["pi"], "parts_off_goal": -1 if off is None else len(off),
            "off_goal": "(no states table)" if off is None else ", ".join(off),
            "last_block": (f"{last_fail['reason'].iloc[-1]} of part{last_fail['part'].iloc[-1]}"
                           if len(last_fail) else ""),
        })
    cols = ["run_id", "goal", "log10_beta", "termination", "switches", "pi", "parts_off_goal", "off_goal",
            "last_block"]
    return pd.DataFrame(rows, columns=cols)


def _clean(v: Any, digits: int = 6) -> Any:
    """JSON-safe and diff-friendly: NaN -> None, floats to ``digits`` significant digits."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return None if not math.isfinite(v) else float(f"{v:.{digits}g}")
    return v


def metrics(runs: pd.DataFrame, summary: pd.DataFrame, trends: pd.DataFrame) -> dict[str, Any]:
    """The metrics JSON (``dvc metrics show``, ``dvc exp show``): the overall outcome, each
    goal's success rate and metric means, and the trend tests' p-values.

    Kept to the headline numbers so that DVC's tables stay readable; the standard deviations
    and intervals per goal are in the summary table.
    """
    n, k = len(runs), int(runs["success"].sum())
    lo, hi = wilson_interval(k, n)
    terms = runs["termination"].value_counts()
    out: dict[str, Any] = {
        "runs": n, "assembled": k, "success_rate": _clean(k / n),
        "success_lo": _clean(lo), "success_hi": _clean(hi),
        "terminations": {t: int(terms.get(t, 0)) for t in sorted(set(TERMINATIONS) | set(terms.index))},
        "goals": {},
        "trend_p": {},
    }
    for _, r in summary.iterrows():
        g = {"success_rate": _clean(r["success_rate"])}
        g.update({m: _clean(r[f"{m}_mean"]) for m in METRICS})
        out["goals"][str(r["goal"])] = g
    for _, t in trends.iterrows():
        out["trend_p"][t["metric"]] = _clean(t["p_value"])
    return out
