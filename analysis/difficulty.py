# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Difficulty vs. metric: the paper's Figs. 6-9, and the success rate
#
# Bozma & Koditschek (1995), section 3.1: six goal assemblies of increasing difficulty
# (decreasing destination log10 β), each run from the same 25 random starts; every point is
# the mean ± standard deviation over the runs of one goal. The paper's four metrics are the
# normalised assembly path length npl, the normalised robot path length rpl, the number of
# switches and the positioning inaccuracy pi. We add what the paper leaves out: the
# inaccuracy after a fixed budget of 3 switches per part (the final pi is set by the stopping
# tolerance) and the success rate.
#
# Everything is computed from the study's Parquet tables by `pipeline.analysis`, the same
# code as `disk-assembly analyse`.

# %% tags=["parameters"]
from pipeline.analysis.notebook import parameters, show

P = parameters({"study_dir": "runs/paper", "figures_dir": "analysis/figures"})
print({k: str(v) for k, v in P.items()})

# %%
from pipeline.analysis import compare, figures, summary
from pipeline.analysis.load import read_study

tables = read_study(P["study_dir"])
runs = tables.runs
table = summary.summary_table(runs, tables.events)
print(f"{tables.name}: {len(runs)} runs over {table.shape[0]} goals, {int(runs['success'].sum())} assembled")
cols = ["goal", "log10_beta", "runs", "assembled", "success_rate"] + [
    f"{m}_{s}" for m in summary.METRICS for s in ("mean", "std")]
table[cols]

# %% [markdown]
# ## Figs. 6-9: mean ± std against destination log10 β
# The x axis is reversed: difficulty grows to the right. The dashed red lines are the values
# the paper quotes in its text (npl ≈ 5, rpl ≈ 30, 3 switches per part on the easy goals).

# %%
refs = compare.references(runs)
panel = figures.difficulty_panel(table, refs)
show(panel)

# %% [markdown]
# ## Does each metric rise with difficulty?
# The goals share their starting configurations, so the trend is tested within each start
# (Page's L test for an ordered alternative; Wilcoxon signed-rank when there are only two
# goals). `hardest_worse_frac` is the share of starts where the hardest goal scored worse
# than the easiest.

# %%
trends = summary.trend_table(runs)
trends[["metric", "test", "blocks", "easiest_mean", "hardest_mean", "hardest_worse_frac", "spearman_rho",
        "p_value", "worsens"]]

# %% [markdown]
# ## Write the figures

# %%
written = figures.save_difficulty_figures(table, P["figures_dir"], refs)
for path in written:
    print("wrote", path)
