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
# # Sensitivity to the controller parameters (a sweep)
#
# A sweep (`disk-assembly sweep --file sweeps/k-grid.yaml`) runs a study at every point of a
# parameter grid and writes one set of tables in which every run carries its parameter
# values. This notebook finds the swept parameters and shows, for each, the success rate
# (95 % Wilson interval) and the mean ± std of each metric against its values, pooled over
# the other parameters; then the full grid.

# %% tags=["parameters"]
from pipeline.analysis.notebook import parameters, show

P = parameters({"sweep_dir": "runs/k-grid", "figures_dir": "analysis/figures"}, paths=("sweep_dir", "figures_dir"))
print({k: str(v) for k, v in P.items()})

# %%
from pipeline.analysis import groups
from pipeline.analysis.figures import save_figure
from pipeline.io import read_table

runs = read_table(P["sweep_dir"] / "runs.parquet")
swept = groups.swept_parameters(runs)
print(f"{len(runs)} runs; swept: {', '.join(swept) or 'nothing'}")

# %% [markdown]
# ## One parameter at a time

# %%
for p in swept:
    print(groups.by_group(runs, p).sort_values(p)[[p, "runs", "success_rate", "switches_mean", "rpl_mean",
                                                      "npl_mean", "pi_budget_mean"]].to_string(index=False))
fig = groups.sensitivity_figure(runs, swept)
show(fig)

# %% [markdown]
# ## The whole grid

# %%
grid = groups.by_group(runs, swept) if swept else groups.by_group(runs, "point")
grid[[*swept, "runs", "success_rate", "switches_mean", "rpl_mean", "npl_mean", "pi_budget_mean"]]

# %%
path = save_figure(fig, P["figures_dir"] / "sensitivity.png")
print("wrote", path)
