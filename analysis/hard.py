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
# # The hard benchmark: many parts, cluttered workspaces (issue 10)
#
# N = 8 to 20 parts, workspace fill 0.044 (the paper's), 0.10 and 0.20, goals a compact cluster
# (density 0.35) or scattered over the workspace; 10 instances a cell (`--study hard`). Every policy
# in `sweeps/policies-hard.yaml` and the planner run on the same instances, either as one sweep
#
#     disk-assembly sweep --file sweeps/policies-hard.yaml --states      # -> runs/policies-hard/
#
# or one study directory per policy (what `analysis/results/hard.md` was made from; a policy can
# then be added without running the others again):
#
#     for p in corrected annealed sequenced routed planner; do
#         disk-assembly simulate --study hard --policy $p --out runs/hard-$p --no-record; done
#     DISK_ASSEMBLY_STUDY_DIRS=runs/hard-corrected,runs/hard-annealed,... python analysis/hard.py
#
# Every statement below is computed from the tables, never written by hand.

# %% tags=["parameters"]
from pipeline.analysis.notebook import parameters, show, shown_path

P = parameters({"study_dirs": "runs/policies-hard", "figures_dir": "analysis/figures",
                "results_dir": "analysis/results", "planner": "planner", "frame_dir": ""},
               paths=("figures_dir", "results_dir"))
print({k: str(v) for k, v in P.items()})

# %%
from pathlib import Path

import pandas as pd

from pipeline.analysis import groups
from pipeline.analysis.figures import save_figure
from pipeline.analysis.summary import wilson_interval
from pipeline.io import read_table

dirs = [Path(d) for d in str(P["study_dirs"]).split(",") if d.strip()]
frames = []
for d in dirs:
    r = read_table(d / "runs.parquet").merge(read_table(d / "timings.parquet"), on="run_id", how="left")
    r["study_dir"] = str(d)
    frames.append(r)
runs = pd.concat(frames, ignore_index=True)
runs["fill"] = runs["fill"].round(3)  # the nominal fill of the cell (the generator hits it to rounding)
# the same instance under every policy: a sweep prefixes run ids with its point (p<k>-)
runs["instance"] = runs["run_id"].str.replace(r"^p\d+-", "", regex=True)
planner = P["planner"]
policies = list(dict.fromkeys(runs["policy"]))
reactive = [p for p in policies if p != planner]
print(f"{len(runs)} runs, {runs['instance'].nunique()} instances, policies: {', '.join(policies)}")

# %% [markdown]
# ## Success by cell, with 95 % Wilson intervals

# %%
cells = groups.by_group(runs, ["policy", "fill", "layout", "n_parts"])


def rate(row: pd.Series) -> str:
    return f"{row['assembled']}/{row['runs']} ({100 * row['success_lo']:.0f}-{100 * row['success_hi']:.0f} %)"


cells["assembled (95 % CI)"] = cells.apply(rate, axis=1)
table = cells.pivot_table(index=["policy", "fill", "layout"], columns="n_parts", values="assembled (95 % CI)",
                          aggfunc="first")
table

# %%
fig = groups.success_vs_n_figure(runs)
show(fig)
save_figure(fig, P["figures_dir"] / "hard_success.png")

# %% [markdown]
# ## The targets, checked

# %%
overall = groups.by_group(runs, "policy").set_index("policy")
best = max(reactive, key=lambda p: (overall.loc[p, "success_rate"], -overall.loc[p, "switches_mean"]))
statements = [f"Best reactive policy over the whole benchmark: {best} "
              f"({overall.loc[best, 'assembled']}/{overall.loc[best, 'runs']} assembled)."]
bc = cells[cells["policy"] == best]
for fill, need in ((0.044, 0.95), (0.10, 0.80), (0.20, None)):
    sub = bc[(bc["fill"] - fill).abs() < 1e-9]
    if sub.empty:
        continue
    worst = sub.loc[sub["success_rate"].idxmin()]
    what = (f"every cell at least {need:.0%}: {'met' if worst['success_rate'] >= need else 'NOT met'}"
            if need is not None else "reported")
    statements.append(f"{best} at fill {fill:g}: lowest cell {worst['layout']} N = {worst['n_parts']} at "
                      f"{worst['success_rate']:.0%}; {what}.")

if planner in policies:
    pl = runs[runs["policy"] == planner]
    open_ = pl[pl["feasibility"] != "infeasible"] if "feasibility" in pl else pl
    for fills, need in (((0.044, 0.10), 0.98), ((0.20,), 0.90)):
        sub = open_[open_["fill"].round(3).isin([round(f, 3) for f in fills])]
        if len(sub):
            k, n = int(sub["success"].sum()), len(sub)
            lo, hi = wilson_interval(k, n)
            verdict = "met" if k / n >= need else "NOT met"
            statements.append(
                f"planner at fill {'/'.join(f'{f:g}' for f in fills)} (instances not proved infeasible): {k}/{n} "
                f"= {k / n:.0%} (95 % CI {lo:.0%}-{hi:.0%}); target {need:.0%}: {verdict}.")
    n20 = pl[pl["n_parts"] == pl["n_parts"].max()]
    cpu = ""
    if "cpu_s" in n20 and n20["cpu_s"].notna().all():  # tables from before cpu_s was recorded have none
        cpu = f"; CPU time mean {n20['cpu_s'].mean():.2f} s, max {n20['cpu_s'].max():.2f} s"
    statements.append(f"planner compute at N = {n20['n_parts'].max()}: wall mean {n20['compute_s'].mean():.2f} s, "
                      f"max {n20['compute_s'].max():.2f} s a run{cpu} (target: 10 s a run on one core).")
    proved = int((runs["feasibility"] == "infeasible").sum() / max(1, len(policies))) if "feasibility" in runs else 0
    statements.append(f"instances the feasibility check proves infeasible: {proved}.")
    # where the best reactive policy loses to the planner, and how those runs end
    wide = runs.pivot_table(index="instance", columns="policy", values="success", aggfunc="first")
    lost = wide.index[wide[planner].astype(bool) & ~wide[best].astype(bool)]
    won = wide.index[~wide[planner].astype(bool) & wide[best].astype(bool)]
    ends = runs[(runs["policy"] == best) & runs["instance"].isin(lost)]["termination"].value_counts()
    statements.append(f"instances the planner assembles and {best} does not: {len(lost)} (they end: "
                      + ", ".join(f"{k} {v}" for k, v in ends.items()) + f"); the reverse: {len(won)}.")
for line in statements:
    print("-", line)

# %% [markdown]
# ## Cost: switches (moves), path lengths, accuracy and compute time, and how they grow with N

# %%
by_n = groups.by_group(runs, ["policy", "n_parts"])
by_n["compute_s_mean"] = runs.groupby(["policy", "n_parts"], sort=False)["compute_s"].mean().to_numpy()
cost = by_n[["policy", "n_parts", "runs", "success_rate", "switches_ok_mean", "npl_ok_mean", "rpl_ok_mean",
             "pi_ok_mean", "compute_s_mean"]].round(3)
cost

# %%
growth = []
for p in policies:
    g = by_n[by_n["policy"] == p].sort_values("n_parts")
    if len(g) >= 2 and g["compute_s_mean"].iloc[0] > 0:
        ratio = g["compute_s_mean"].iloc[-1] / g["compute_s_mean"].iloc[0]
        trend = f"grows {ratio:.1f}x" if ratio >= 1 else f"falls to {ratio:.1f}x"
        growth.append(f"{p}: compute per run {trend} "
                      f"from N = {g['n_parts'].iloc[0]} to {g['n_parts'].iloc[-1]} "
                      f"({g['compute_s_mean'].iloc[0]:.3f} s to {g['compute_s_mean'].iloc[-1]:.3f} s).")
for line in growth:
    print("-", line)

# %% [markdown]
# ## One hard instance solved by the best reactive policy

# %%
from pipeline.analysis.frames import frame_strip
from pipeline.analysis.load import read_study

solved = runs[(runs["policy"] == best) & runs["success"].astype(bool)].sort_values(
    ["n_parts", "fill", "switches"], ascending=[False, False, True])
strip_run, strip_dir = None, None
if P["frame_dir"]:  # a study directory holding that run with its states (when the benchmark ran without)
    strip_dir = Path(P["frame_dir"])
    strip_run = str(read_table(strip_dir / "runs.parquet")["run_id"].iloc[0])
elif len(solved) and (Path(solved["study_dir"].iloc[0]) / "states" / f"{solved['run_id'].iloc[0]}.parquet").exists():
    strip_dir, strip_run = Path(solved["study_dir"].iloc[0]), str(solved["run_id"].iloc[0])
if strip_run is not None and strip_dir is not None:
    fig2 = frame_strip(read_study(strip_dir), strip_run)
    show(fig2)
    save_figure(fig2, P["figures_dir"] / "frames_hard.png")
    print("frame strip of", strip_run)
else:
    print("no states tables: run the sweep with --states to draw a frame strip")

# %%
report = ["# The hard benchmark (generated by analysis/hard.py)", "",
          f"From {', '.join(f'`{d}`' for d in dirs)}: {len(runs)} runs, "
          f"{runs['instance'].nunique()} instances, policies {', '.join(policies)}.", "",
          "## Statements", "", *[f"- {s}" for s in statements], *[f"- {s}" for s in growth], "",
          "## Assembled by cell (95 % Wilson interval)", "", table.to_markdown(), "",
          "## Cost by N (means over assembled runs; compute over all runs)", "", cost.to_markdown(index=False), ""]
if strip_run:
    report += [f"Frame strip: `{shown_path(P['figures_dir'] / 'frames_hard.png')}` ({strip_run}).", ""]
P["results_dir"].mkdir(parents=True, exist_ok=True)
(P["results_dir"] / "hard.md").write_text("\n".join(report) + "\n")
print("wrote", P["results_dir"] / "hard.md")
