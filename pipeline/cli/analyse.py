"""Command of the analysis stage: ``analyse`` (see pipeline.analysis)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.cli.common import err, mean_std, out, user_errors
from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.analysis.report import Analysis


@user_errors
def analyse(
    study_dir: Annotated[Path, typer.Argument(help="A study directory written by `simulate` or `sweep`, e.g. runs/paper.")],
    out_dir: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory \\[default: STUDY_DIR/analysis].")] = None,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the figures (PNG).")] = True,
    print_only: Annotated[bool, typer.Option("--print-only", help="Print the summary, write nothing.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")] = False,
) -> None:
    """Per-goal statistics of a study from its Parquet tables, with figures.

    Success rate (95 % CI), npl, rpl, switches, positioning inaccuracy (final and after 3
    switches per part), terminations.

    Writes summary.parquet/.csv, metrics.json, trends.csv, failures.csv and figures/*.png
    under [bold]STUDY_DIR/analysis/[/bold]. For a sweep also a row per grid point (points.parquet/.csv,
    printed as a second table) and figures/sensitivity.png.
    """
    if print_only and quiet:
        raise InputError("--print-only with --quiet: nothing would be written or printed")
    from pipeline.analysis.report import analyse as run_analysis
    from pipeline.analysis.report import default_output_dir, write_outputs

    result = run_analysis(study_dir)
    if not print_only:
        target = out_dir or default_output_dir(study_dir)
        write_outputs(result, target, with_figures=figures)
    if not quiet:
        _print(result, None if print_only else target)
        if not print_only:
            err.print(f"wrote {len(result.written)} files -> {target}", highlight=False)


FAILURES_SHOWN = 10  # a sweep can have thousands; the rest are one line and failures.csv


def _print(result: Analysis, target: Path | None) -> None:
    from rich.table import Table

    s = result.summary
    n, k = len(result.tables.runs), int(result.tables.runs["success"].sum())
    table = Table(title=f"{result.tables.name}: {n} runs, {k} assembled ({result.tables.directory})",
                  title_justify="left")
    for col in ("goal", "log10 β", "assembled (95 % CI)", "npl", "rpl", "switches", "pi", "pi@3/part"):
        table.add_column(col, justify="right")
    for _, r in s.iterrows():
        table.add_row(str(r["goal"]), f"{r['log10_beta']:.2f}",
                      f"{r['assembled']}/{r['runs']} ({100 * r['success_lo']:.0f}-{100 * r['success_hi']:.0f} %)",
                      mean_std(r, "npl"), mean_std(r, "rpl"), mean_std(r, "switches"), mean_std(r, "pi", ".2g"),
                      mean_std(r, "pi_budget"))
    out.print(table)
    runs = result.tables.runs
    if result.points is not None:
        pts = Table(title=f"by grid point ({len(result.points)}; the goals' rows above pool them, and so does the "
                          "trend test)", title_justify="left")
        longest = int(result.points["point"].astype(str).str.len().max())
        pts.add_column("point", no_wrap=True, min_width=min(longest, 48))
        for col in ("runs", "assembled (95 % CI)", "npl", "rpl", "switches", "pi", "pi@3/part"):
            pts.add_column(col, justify="right")
        for _, r in result.points.iterrows():
            pts.add_row(str(r["point"]), str(r["runs"]),
                        f"{r['assembled']}/{r['runs']} ({100 * r['success_lo']:.0f}-{100 * r['success_hi']:.0f} %)",
                        mean_std(r, "npl"), mean_std(r, "rpl"), mean_std(r, "switches"), mean_std(r, "pi", ".2g"),
                        mean_std(r, "pi_budget"))
        out.print(pts)
    terms = [c for c in s.columns if c.startswith("term_") and c != "term_assembled"]
    why = [f"{r['goal']}: " + ", ".join(f"{c[5:]} {r[c]}" for c in terms if r[c]) for _, r in s.iterrows()
           if any(r[c] for c in terms)]
    out.print("not assembled: " + ("; ".join(why) if why else "none"), highlight=False)
    t = result.trends
    rises = [f"{m} (p={p:.2g})" for m, p, w in zip(t["metric"], t["p_value"], t["worsens"], strict=True) if w]
    from pipeline.analysis.summary import beta_ranks_goals

    if runs["goal"].nunique() < 2:  # one difficulty: no trend to test
        out.print("rises with difficulty: not tested (one goal: nothing to compare it with)", highlight=False)
    else:
        how = "one-sided, paired by shared starts" if set(t["test"]) & {"page", "wilcoxon"} else \
            "one-sided Kendall's tau over all runs: the goals share no starts"
        if not beta_ranks_goals(runs):
            how += "; goals with more parts rank harder, then those with smaller log10 β"
        out.print(f"rises with difficulty ({how}): " + (", ".join(rises) or "none"), highlight=False,
                  soft_wrap=True)
    from pipeline.analysis.instances import instance_of, most_different
    from pipeline.sinks.viewers import replay_hint

    d = result.tables.directory
    for _, m in most_different(runs).iterrows():
        ids = [r for r in runs["run_id"].astype(str) if instance_of(r) == m["instance"]]
        compare = f"disk-assembly compare {d} --run {m['instance']} --by policy --out {m['instance']}.rrd"
        out.print(f"policies differ most on {m['instance']} (switches {m['low']:g}-{m['high']:g}): replay them side "
                  f"by side with {replay_hint(d, ids, compare)}", highlight=False, soft_wrap=True)
    for _, f in result.failures.head(FAILURES_SHOWN).iterrows():
        view = f"disk-assembly view {d / f['run_id']}"
        out.print(f"not assembled: {f['run_id']} ({f['termination']}, {f['switches']} switches; off goal: "
                  f"{f['off_goal'] or '-'}; last: {f['last_block'] or '-'}); see it with "
                  f"{replay_hint(d, [str(f['run_id'])], view)}", highlight=False, soft_wrap=True)
    if len(result.failures) > FAILURES_SHOWN:
        where = f"in {target / 'failures.csv'}" if target is not None else "in failures.csv (without --print-only)"
        out.print(f"... and {len(result.failures) - FAILURES_SHOWN} more not assembled: all "
                  f"{len(result.failures)} {where}", highlight=False, soft_wrap=True)
