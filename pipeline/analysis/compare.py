"""Our study against what the paper reports in section 3.1 (Figs. 6-9).

The paper gives its numbers in words ("about five times", "about 30 times", "each part
switched three times", "rises with difficulty"); each becomes a claim checked against the
tables. Every verdict and sentence is computed here from the data, none is written in
advance: a different study (or a bug) gives different sentences.

Verdicts: ``agree``; ``differ``; ``partly`` (a claim about several metrics that holds for
some); ``inconclusive`` (the data neither confirm nor contradict it at this sample size);
``new`` (something the paper does not report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from pipeline.analysis.summary import LABELS, difficulty_order, summary_table, trend_table, wilson_interval


@dataclass(frozen=True)
class PaperValue:
    """A number the paper reports, where it says it, and how close counts as agreement."""

    value: float
    where: str
    quote: str
    rel_tol: float = 0.25


PAPER = {
    "npl": PaperValue(5.0, "Fig. 6", "path length is on average about five times longer than the euclidean distance"),
    "rpl": PaperValue(30.0, "Fig. 7", "the path travelled by the robot is of magnitude about 30 times"),
    "switches_per_part": PaperValue(3.0, "Fig. 8", "the easy assemblies require on average each part to be "
                                    "switched three times"),
}
# the paper's figure and wording for "this metric rises with difficulty"
RISES = {
    "npl": ("Fig. 6", "the closer the parts need to be packed together, a greater distance they need to be moved"),
    "rpl": ("Fig. 7", "the tightly packed assembly of figure 4(f) cause the robot to travel a longer path"),
    "switches": ("Fig. 8", "the number of switches required to complete an assembly rises as a function of the "
                 "assembly difficulty"),
    "pi": ("Fig. 9", "the positional accuracy of the assembled parts decreases with the difficulty"),
}


def references(runs: pd.DataFrame) -> dict[str, tuple[float, str]]:
    """Reference lines for the figures: the paper's npl, rpl and switches (3 per part); none for
    a study whose goals differ in part count, where one line cannot stand for all of them."""
    if runs["n_parts"].nunique() > 1:
        return {}
    n_parts = int(runs["n_parts"].median())
    sw = PAPER["switches_per_part"].value * n_parts
    return {"npl": (PAPER["npl"].value, f"paper ≈ {PAPER['npl'].value:g}"),
            "rpl": (PAPER["rpl"].value, f"paper ≈ {PAPER['rpl'].value:g}"),
            "switches": (sw, f"paper ≈ {sw:g} (3 per part, easy goals)")}


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _level(ours: float, pv: PaperValue) -> tuple[str, str]:
    rel = ours / pv.value - 1
    verdict = "agree" if abs(rel) <= pv.rel_tol else "differ"
    how = "higher" if rel > 0 else "lower"
    return verdict, f"{_pct(abs(rel))} {how} than the paper's ≈ {pv.value:g}"


def _p(p: float) -> str:
    """``p = 0.094`` or ``p < 1e-4``."""
    return "p n/a" if not math.isfinite(p) else (f"p = {p:.2g}" if p >= 1e-4 else "p < 1e-4")


def compare_with_paper(runs: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """One row per claim: claim, where, paper, ours, verdict, statement (a full sentence)."""
    summary = summary_table(runs).set_index("goal")
    trends = trend_table(runs, alpha=alpha).set_index("metric")
    order = difficulty_order(runs)
    easy, hard = order[0], order[-1]
    rows: list[dict[str, str]] = []

    def add(claim: str, where: str, paper: str, ours: str, verdict: str, statement: str) -> None:
        rows.append({"claim": claim, "where": where, "paper": paper, "ours": ours, "verdict": verdict,
                     "statement": statement})

    for m in ("npl", "rpl"):
        pv = PAPER[m]
        mean = float(runs[m].mean())
        lo, hi = float(summary[f"{m}_mean"].min()), float(summary[f"{m}_mean"].max())
        verdict, how = _level(mean, pv)
        add(f"{m} ≈ {pv.value:g}", pv.where, f"≈ {pv.value:g} ({pv.quote})",
            f"{mean:.3g} (goal means {lo:.3g}-{hi:.3g})", verdict,
            f"{LABELS[m].capitalize()}: {mean:.3g} on average over {len(runs)} runs (goal means {lo:.3g} to {hi:.3g}), "
            f"{how}: we {'agree' if verdict == 'agree' else 'differ'} (tolerance ±{_pct(pv.rel_tol)}).")

    pv = PAPER["switches_per_part"]
    spp = float(summary.loc[easy, "switches_per_part_mean"])
    sw = float(summary.loc[easy, "switches_mean"])
    verdict, how = _level(spp, pv)
    add(f"≈ {pv.value:g} switches per part on the easiest goal", pv.where, f"≈ {pv.value:g} ({pv.quote})",
        f"{spp:.3g} (goal {easy}: {sw:.3g} switches)", verdict,
        f"On the easiest goal ({easy}) a run takes {sw:.3g} switches, {spp:.3g} per part, {how}: "
        f"we {'agree' if verdict == 'agree' else 'differ'}.")

    for m, (where, quote) in RISES.items():
        t = trends.loc[m]
        e, h = float(summary.loc[easy, f"{m}_mean"]), float(summary.loc[hard, f"{m}_mean"])
        test = {"page": f"Page's trend test over {t['blocks']} shared starts",
                "wilcoxon": f"Wilcoxon signed-rank test, {hard} vs {easy}, over {t['blocks']} shared starts"
                }.get(t["test"], "no test possible")
        if bool(t["worsens"]):
            verdict, what = "agree", f"rises significantly (one-sided {_p(t['p_value'])})"
        elif bool(t["improves"]):
            verdict, what = "differ", f"falls significantly (one-sided {_p(t['p_fall'])})"
        else:
            verdict, what = "inconclusive", f"shows no significant trend ({_p(t['p_value'])} for a rise)"
        extra = ""
        if m == "pi":
            tol = float(runs["goal_tol"].iloc[0]) if "goal_tol" in runs else math.nan
            bound = tol * math.sqrt(float(runs["n_parts"].max()))
            pb = trends.loc["pi_budget"]
            extra = (f" The final pi is set by the stopping tolerance (every part within {tol:g} of its goal, so "
                     f"pi ≤ {bound:.3g}); after 3 switches per part the inaccuracy goes from "
                     f"{summary.loc[easy, 'pi_budget_mean']:.3g} to {summary.loc[hard, 'pi_budget_mean']:.3g} and "
                     + ("rises significantly" if bool(pb["worsens"]) else "does not rise significantly")
                     + f" ({_p(pb['p_value'])}).")
        add(f"{m} rises with difficulty", where, f"rises ({quote})",
            f"{e:.3g} ({easy}) → {h:.3g} ({hard}), {_p(t['p_value'])}", verdict,
            f"{LABELS[m].capitalize()} goes from {e:.3g} (goal {easy}) to {h:.3g} (goal {hard}) and {what}, by {test}: "
            f"we {'agree' if verdict == 'agree' else 'differ' if verdict == 'differ' else 'cannot confirm it'}."
            + extra)

    rises = [m for m in RISES if bool(trends.loc[m, "worsens"])]
    falls = [m for m in RISES if bool(trends.loc[m, "improves"])]
    verdict = ("agree" if len(rises) == len(RISES) else "differ" if falls else "partly" if rises
               else "inconclusive")
    add("all four metrics worsen with difficulty", "Figs. 6-9", "all four rise",
        f"{len(rises)} of {len(RISES)} rise significantly", verdict,
        f"Of the four metrics, {len(rises)} rise significantly with difficulty"
        + (f" ({', '.join(rises)})" if rises else "")
        + (f"; not {', '.join(m for m in RISES if m not in rises)}" if len(rises) < len(RISES) else "") + ".")

    se, sh = float(summary.loc[easy, "switches_std"]), float(summary.loc[hard, "switches_std"])
    verdict = "agree" if sh > se else "differ"
    add("harder goals: more variance in switches", "Fig. 8", "higher variance on harder goals",
        f"std {se:.3g} ({easy}) vs {sh:.3g} ({hard})", verdict,
        f"The standard deviation of the switch count is {se:.3g} on goal {easy} and {sh:.3g} on goal {hard}: "
        f"{'larger' if sh > se else 'not larger'} on the hardest goal, so we {'agree' if sh > se else 'differ'}.")

    n, k = len(runs), int(runs["success"].sum())
    lo, hi = wilson_interval(k, n)
    fails = runs.loc[~runs["success"].astype(bool), "termination"].value_counts()
    how = ", ".join(f"{v} by {t}" for t, v in fails.items()) if len(fails) else "none"
    tf = trends.loc["failure"]
    add("failure rate", "-", "not reported", f"{n - k}/{n} not assembled ({how})", "new",
        f"The paper reports no failure rate. We assembled {k} of {n} runs ({_pct(k / n)}, 95 % CI "
        f"{100 * lo:.1f}-{100 * hi:.1f} %); runs not assembled: {how}"
        + (f"; failures rise with difficulty ({_p(tf['p_value'])})" if bool(tf["worsens"]) else "") + ".")
    return pd.DataFrame(rows)


def comparison_markdown(table: pd.DataFrame) -> str:
    """The comparison as a Markdown table plus the sentences, for the README or a report."""
    lines = ["| claim | paper | ours | verdict |", "|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {r['claim']} ({r['where']}) | {r['paper']} | {r['ours']} | **{r['verdict']}** |")
    lines.append("")
    lines += [f"- {r['statement']}" for _, r in table.iterrows()]
    return "\n".join(lines) + "\n"
