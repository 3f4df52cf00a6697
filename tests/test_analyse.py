"""The analyse stage: every number it writes is recomputed here from the Parquet tables with
plain pandas, its outputs are byte-reproducible, and bad input is one line with exit status 2."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.analysis import compare, frames, summary
from pipeline.analysis.load import read_study
from pipeline.analysis.report import OUTPUT_FILES
from pipeline.cli import app
from pipeline.model.study import load_study
from pipeline.run.executors import InlineExecutor
from pipeline.run.runner import Outputs, run_study

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"
# a switch budget near the paper study's typical switch count: some runs end assembled, some
# by the budget, so the failure paths of the analysis are exercised too
MIXED_BUDGET = 34


@pytest.fixture(scope="session")
def mixed_study(tmp_path_factory, warm):
    """The paper's six goals x 3 starts, with a switch budget that makes some runs fail."""
    st = load_study("paper", {"switch_budget": MIXED_BUDGET}).select(max_starts=3)
    out = tmp_path_factory.mktemp("mixed") / "paper"
    res = run_study(st, Outputs(out), InlineExecutor())
    assert not res.failed
    runs = pd.read_parquet(out / "runs.parquet")
    assert 0 < runs["success"].sum() < len(runs), "the fixture needs both outcomes"
    return out


@pytest.fixture(scope="session")
def analysed(mixed_study, tmp_path_factory):
    out = tmp_path_factory.mktemp("analysis")
    r = runner.invoke(app, ["analyse", str(mixed_study), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return mixed_study, out, r


def by_goal(runs: pd.DataFrame) -> pd.DataFrame:
    """The reference statistics, written independently of pipeline.analysis."""
    g = runs.groupby("goal")
    ref = pd.DataFrame({"log10_beta": g["log10_beta"].first(), "runs": g.size(), "assembled": g["success"].sum()})
    for m in summary.METRICS:
        ref[f"{m}_mean"] = g[m].mean()
        ref[f"{m}_std"] = g[m].std()
    return ref.sort_values("log10_beta", ascending=False)


def test_summary_recomputed_from_tables(analysed):
    study, out, _ = analysed
    runs = pd.read_parquet(study / "runs.parquet")
    ref = by_goal(runs)
    got = pd.read_csv(out / "summary.csv").set_index("goal")
    assert list(got.index) == list(ref.index)  # easiest (largest log10 beta) first
    assert list(got["difficulty"]) == list(range(1, len(ref) + 1))
    for col in ref.columns:
        np.testing.assert_allclose(got[col].to_numpy(float), ref[col].to_numpy(float), rtol=1e-12, err_msg=col)
    np.testing.assert_allclose(got["success_rate"], ref["assembled"] / ref["runs"])
    assert (got["success_lo"] <= got["success_rate"] + 1e-12).all()
    assert (got["success_rate"] <= got["success_hi"] + 1e-12).all()
    spp = (runs["switches"] / runs["n_parts"]).groupby(runs["goal"]).mean()
    np.testing.assert_allclose(got["switches_per_part_mean"], spp[got.index])
    terms = pd.crosstab(runs["goal"], runs["termination"])
    for t in terms.columns:
        assert (got[f"term_{t}"] == terms.loc[got.index, t]).all(), t
    assert (got.filter(like="term_").sum(axis=1) == got["runs"]).all()  # every run has one reason
    events = pd.read_parquet(study / "events.parquet")
    mb = (events["reason"] == "mate_blocked").groupby(events["run_id"]).sum().reindex(runs["run_id"], fill_value=0)
    np.testing.assert_allclose(got["mate_blocked_mean"], mb.groupby(runs["goal"].to_numpy()).mean()[got.index])


def test_parquet_and_csv_agree(analysed):
    _, out, _ = analysed
    pq = pd.read_parquet(out / "summary.parquet")
    csv = pd.read_csv(out / "summary.csv")
    assert list(pq.columns) == list(csv.columns)
    pd.testing.assert_frame_equal(pq.reset_index(drop=True), csv, check_dtype=False, check_exact=False, rtol=1e-12)


def test_metrics_json_recomputed_from_tables(analysed):
    study, out, _ = analysed
    runs = pd.read_parquet(study / "runs.parquet")
    m = json.loads((out / "metrics.json").read_text())
    assert m["runs"] == len(runs)
    assert m["assembled"] == int(runs["success"].sum())
    assert m["success_rate"] == pytest.approx(runs["success"].mean(), rel=1e-5)
    assert m["terminations"] == {**dict.fromkeys(m["terminations"], 0), **runs["termination"].value_counts().to_dict()}
    ref = by_goal(runs)
    assert list(m["goals"]) == list(ref.index)
    for goal, vals in m["goals"].items():
        assert vals["success_rate"] == pytest.approx(ref.loc[goal, "assembled"] / ref.loc[goal, "runs"], rel=1e-5)
        for metric in summary.METRICS:
            assert vals[metric] == pytest.approx(ref.loc[goal, f"{metric}_mean"], rel=1e-5), (goal, metric)
    assert set(m["trend_p"]) >= set(summary.METRICS)


def test_failures_are_the_unassembled_runs(analysed):
    study, out, _ = analysed
    runs = pd.read_parquet(study / "runs.parquet")
    fails = pd.read_csv(out / "failures.csv")
    assert sorted(fails["run_id"]) == sorted(runs.loc[~runs["success"], "run_id"])
    assert (fails["termination"] != "assembled").all()
    # not assembled = some part is not within goal_tol at the end: the table names it
    assert (fails["parts_off_goal"] >= 1).all()
    bodies = pd.read_parquet(study / "bodies.parquet")
    row = fails.iloc[0]
    last = pd.read_parquet(study / "states" / f"{row['run_id']}.parquet").iloc[-1]
    b = bodies[(bodies["run_id"] == row["run_id"]) & (bodies["body"] != "robot")]
    err = np.hypot(last[[f"{p}_x" for p in b["body"]]].to_numpy(float) - b["goal_x"].to_numpy(),
                   last[[f"{p}_y" for p in b["body"]]].to_numpy(float) - b["goal_y"].to_numpy())
    assert row["parts_off_goal"] == int((err > runs["goal_tol"].iloc[0]).sum())


def test_figures_are_pngs(analysed):
    _, out, _ = analysed
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == sorted(["fig6_npl.png", "fig7_rpl.png", "fig8_switches.png", "fig9_pi.png", "fig9b_pi_budget.png",
                            "success_rate.png", "figs6-9.png"])
    for n in names:
        data = (out / "figures" / n).read_bytes()
        assert data.startswith(PNG) and len(data) > 5_000, n


def test_printed_summary(analysed):
    study, _, r = analysed
    runs = pd.read_parquet(study / "runs.parquet")
    for goal, g in runs.groupby("goal"):
        assert f"{int(g['success'].sum())}/{len(g)}" in r.stdout, goal
    assert "switch_budget" in r.stdout  # how the failed runs ended
    assert "rises with difficulty" in r.stdout


def test_outputs_are_byte_reproducible(mixed_study, tmp_path):
    """DVC sees unchanged outputs when the tables are unchanged: no timestamps, fixed formats."""
    for d in ("one", "two"):
        assert runner.invoke(app, ["analyse", str(mixed_study), "-o", str(tmp_path / d), "-q"]).exit_code == 0
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*") if p.is_file())
    assert len(files) == len(OUTPUT_FILES) + 7
    for f in files:
        assert (tmp_path / "one" / f).read_bytes() == (tmp_path / "two" / f).read_bytes(), f


def test_study_without_states_tables(mixed_study, tmp_path):
    """``simulate --no-states``: everything but the parts left off goal can still be computed."""
    study = tmp_path / "study"
    shutil.copytree(mixed_study, study)
    shutil.rmtree(study / "states")
    r = runner.invoke(app, ["analyse", str(study), "--no-figures", "-q"])
    assert r.exit_code == 0, r.output
    fails = pd.read_csv(study / "analysis" / "failures.csv")
    assert len(fails) and (fails["parts_off_goal"] == -1).all()


def test_single_goal_study(mixed_study, tmp_path):
    """One goal: no difficulty axis, so no trend test, but the summary and figures still work."""
    study = tmp_path / "one"
    runs = pd.read_parquet(mixed_study / "runs.parquet")
    study.mkdir()
    ids = runs.loc[runs["goal"] == "c", "run_id"]
    runs[runs["run_id"].isin(ids)].to_parquet(study / "runs.parquet")
    for t in ("bodies", "events"):
        df = pd.read_parquet(mixed_study / f"{t}.parquet")
        df[df["run_id"].isin(ids)].to_parquet(study / f"{t}.parquet")
    shutil.copytree(mixed_study / "states", study / "states")
    r = runner.invoke(app, ["analyse", str(study)])
    assert r.exit_code == 0, r.output
    m = json.loads((study / "analysis" / "metrics.json").read_text())
    assert list(m["goals"]) == ["c"] and all(v is None for v in m["trend_p"].values())
    assert compare.compare_with_paper(pd.read_parquet(study / "runs.parquet"))["verdict"].notna().all()


def test_default_output_dir_and_print_only(mixed_study, tmp_path):
    study = tmp_path / "study"
    shutil.copytree(mixed_study, study)
    r = runner.invoke(app, ["analyse", str(study), "--print-only"])
    assert r.exit_code == 0 and "assembled" in r.stdout
    assert not (study / "analysis").exists()
    r = runner.invoke(app, ["analyse", str(study), "--no-figures", "-q"])
    assert r.exit_code == 0 and r.stdout == ""
    assert sorted(p.name for p in (study / "analysis").iterdir()) == sorted(OUTPUT_FILES)


@pytest.mark.parametrize("damage", ["no_dir", "not_a_study", "corrupt_runs", "missing_bodies", "missing_column",
                                    "corrupt_states"])
def test_bad_input_is_one_line_exit_2(mixed_study, tmp_path, damage):
    study = tmp_path / "study"
    if damage == "no_dir":
        study = tmp_path / "nowhere"
    elif damage == "not_a_study":
        study.mkdir()
    else:
        shutil.copytree(mixed_study, study)
        if damage == "corrupt_runs":
            (study / "runs.parquet").write_bytes(b"not parquet")
        elif damage == "missing_bodies":
            (study / "bodies.parquet").unlink()
        elif damage == "missing_column":
            pd.read_parquet(mixed_study / "runs.parquet").drop(columns=["npl"]).to_parquet(study / "runs.parquet")
        elif damage == "corrupt_states":  # the failure table reads the states of failed runs
            runs = pd.read_parquet(study / "runs.parquet")
            (study / "states" / f"{runs.loc[~runs['success'], 'run_id'].iloc[0]}.parquet").write_bytes(b"oops")
    r = runner.invoke(app, ["analyse", str(study)])
    assert r.exit_code == 2, r.output
    assert r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.output


# --------------------------------------------------------------------- the statistics themselves


def test_wilson_interval_and_per_goal_keep_working():
    assert all(math.isnan(v) for v in summary.wilson_interval(0, 0))
    lo, hi = summary.wilson_interval(25, 25)
    assert hi == 1.0 and 0.85 < lo < 0.9
    lo, hi = summary.wilson_interval(0, 25)
    assert lo == 0.0 and 0.1 < hi < 0.15
    runs = synthetic_runs(lambda rank, cfg: 1.0 + rank)
    pg = summary.per_goal(runs)
    assert list(pg["goal"]) == ["a", "b", "c", "d"] and list(pg["npl_mean"]) == [5.0, 10.0, 15.0, 20.0]


def test_wilson_interval_quantile_is_scipys_to_the_last_bit():
    """The 95 % quantile is a constant (summarising a study must not import scipy.stats); it must
    be scipy's own, bit for bit, so that summary tables do not change by a rounding error."""
    from scipy import stats

    for confidence in (0.95, 0.9):
        z = float(stats.norm.ppf(0.5 + confidence / 2))
        p, n = 7 / 25, 25
        centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
        half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
        assert summary.wilson_interval(7, 25, confidence) == (centre - half, centre + half)


def synthetic_runs(value, goals=("a", "b", "c", "d"), starts=8, n_parts=6, success=True) -> pd.DataFrame:
    """Runs whose metrics are ``value(difficulty rank, start)``; goal a is the easiest."""
    rows = []
    for rank, g in enumerate(goals):
        for cfg in range(starts):
            v = float(value(rank, cfg))
            rows.append({"run_id": f"{g}-{cfg:02d}", "study": "synthetic", "goal": g, "config": cfg,
                         "seed": 1995 + cfg, "log10_beta": 57.0 - 2 * rank, "n_parts": n_parts, "success": success,
                         "termination": "assembled" if success else "fixed_point", "switches": 3 * n_parts * v,
                         "npl": 5 * v, "rpl": 30 * v, "pi": 0.03 * v, "pi_budget": 10 * v, "goal_tol": 0.05})
    return pd.DataFrame(rows)


def test_trend_detects_rise_fall_and_nothing():
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 0.01, (4, 8))
    up = summary.trend_table(synthetic_runs(lambda r, c: 1 + 0.1 * r + noise[r, c])).set_index("metric")
    assert up.loc["npl", "worsens"] and not up.loc["npl", "improves"] and up.loc["npl", "test"] == "page"
    down = summary.trend_table(synthetic_runs(lambda r, c: 1 - 0.1 * r + noise[r, c])).set_index("metric")
    assert down.loc["npl", "improves"] and not down.loc["npl", "worsens"]
    flat = summary.trend_table(synthetic_runs(lambda r, c: 1 + noise[r, c])).set_index("metric")
    assert not flat.loc["npl", "worsens"] and not flat.loc["npl", "improves"]
    two = summary.trend_table(synthetic_runs(lambda r, c: 1 + 0.1 * r + noise[r, c], goals=("a", "f")))
    assert (two["test"].iloc[0], bool(two["worsens"].iloc[0])) == ("wilcoxon", True)


def test_goals_of_different_part_counts_rank_by_parts_and_unshared_starts_are_not_paired():
    """A generated study's cells: beta grows with the part count, so ranking by beta alone made
    the 12-part cell the easiest and every metric "improve" with difficulty; and its cells draw
    instances of their own, so pairing runs by start index paired unrelated problems."""
    rows = []
    for n, beta, v in ((4, 20.0, 1.0), (8, 120.0, 2.0), (12, 300.0, 3.0), (12, 290.0, 3.5)):
        for i in range(5):
            rows.append({"run_id": f"n{n}-{beta:g}-{i}", "goal": f"n{n}-{beta:g}", "config": i,
                         "seed": int(1000 * n + beta + i), "n_parts": n, "log10_beta": beta + 0.1 * i,
                         "npl": v + 0.01 * i, "rpl": v, "switches": v, "pi": v, "pi_budget": v,
                         "success": v < 3, "termination": "assembled"})
    runs = pd.DataFrame(rows)
    assert summary.difficulty_order(runs) == ["n4-20", "n8-120", "n12-300", "n12-290"]
    assert not summary.shared_starts(runs) and not summary.beta_ranks_goals(runs)
    t = summary.trend(runs, "npl")
    assert t["test"] == "kendall" and t["p_value"] < 1e-3 and t["p_fall"] > 0.99 and t["blocks"] == 0
    assert list(summary.per_goal(runs)["goal"]) == summary.difficulty_order(runs)
    assert compare.references(runs) == {}  # the paper's lines stand for one part count
    assert summary.shared_starts(synthetic_runs(lambda r, c: 1.0))


def test_comparison_verdicts_follow_the_data():
    """Same code, different data, different verdicts: nothing is decided in advance."""
    rng = np.random.default_rng(1)
    noise = rng.normal(0, 0.01, (4, 8))
    like_paper = compare.compare_with_paper(synthetic_runs(lambda r, c: 1 + 0.05 * r + (1 + r) * noise[r, c]))
    v = like_paper.set_index("claim")["verdict"]
    assert (v.drop("failure rate") == "agree").all(), like_paper[["claim", "ours", "verdict"]]
    assert v["failure rate"] == "new"
    doubled = compare.compare_with_paper(synthetic_runs(lambda r, c: 2 - 0.05 * r + noise[r, c], success=False))
    v = doubled.set_index("claim")["verdict"]
    assert v["npl ≈ 5"] == "differ" and v["rpl ≈ 30"] == "differ"
    assert v["npl rises with difficulty"] == "differ"  # it falls
    assert v["all four metrics worsen with difficulty"] == "differ"
    assert "0 of 32" in doubled.set_index("claim").loc["failure rate", "statement"]
    md = compare.comparison_markdown(doubled)
    assert md.count("\n| ") == len(doubled) and "**differ**" in md


def test_frame_moments_start_moves_end(mixed_study):
    tables = read_study(mixed_study)
    rid = frames.typical_run(tables.runs, "f")
    m = frames.moments(tables.run_events(rid), n_frames=6)
    ev = tables.run_events(rid)
    assert m["step"].iloc[0] == 0 and m["step"].iloc[-1] == ev["step"].max()
    assert m["step"].is_monotonic_increasing and len(m) <= 6
    fig = frames.frame_strip(tables, rid, n_frames=6)
    assert len([ax for ax in fig.axes if ax.patches]) == len(m)
    assert math.isclose(frames.state_at(tables.states(rid), 10**9)["step"], tables.states(rid)["step"].max())


def test_a_single_runs_spread_is_left_out_not_printed_as_nan():
    from pipeline.cli.common import mean_std

    assert mean_std({"npl_mean": 4.5612, "npl_std": 0.7612}, "npl") == "4.56 ± 0.76"
    assert mean_std({"npl_mean": 4.6, "npl_std": 1.0}, "npl") == "4.60 ± 1.0"  # as the README's table
    assert mean_std({"npl_mean": 19.0, "npl_std": 12.3}, "npl") == "19.0 ± 12"
    assert mean_std({"npl_mean": 123.4, "npl_std": 0.5}, "npl") == "123 ± 0.50"
    assert mean_std({"npl_mean": 4.5612, "npl_std": math.nan}, "npl") == "4.56"


def test_one_goal_is_not_given_a_trend_test(tmp_path, warm):
    """A study of one goal was reported as tested by "Kendall's tau: the goals share no starts"."""
    st = load_study("paper").select(goals=["a"], max_starts=2)
    out = tmp_path / "one"
    assert not run_study(st, Outputs(out, states=False), InlineExecutor()).failed
    r = runner.invoke(app, ["analyse", str(out), "--no-figures"])
    assert r.exit_code == 0, r.output
    assert "rises with difficulty: not tested (one goal" in r.output and "Kendall" not in r.output
