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
# # Policies compared on the same instances (issue 6)
#
# The paper asks whether the scheme can be made more "intelligent". Every named policy
# (`pipeline.model.policies`) and the sequential planning baseline run on the same
# instances: the paper's 150 (`sweeps/policies-paper.yaml`) and a graded set of generated
# ones, N = 4 to 12 parts at three goal densities (`sweeps/policies-generated.yaml`). The
# statements below are computed from the tables.

# %% tags=["parameters"]
from pipeline.analysis.notebook import parameters, show

P = parameters({"paper_dir": "runs/policies-paper", "generated_dir": "runs/policies-generated",
                "figures_dir": "analysis/figures", "reference": "corrected"},
               paths=("paper_dir", "generated_dir", "figures_dir"))
print({k: str(v) for k, v in P.items()})

# %%
import pandas as pd

from pipeline.analysis import groups
from pipeline.analysis.figures import save_figure
from pipeline.model.policies import POLICIES
from pipeline.sinks.tables import read_table


def load(d):
    runs = read_table(d / "runs.parquet")
    timings = read_table(d / "timings.parquet") if (d / "timings.parquet").exists() else None
    return runs, timings


pd.DataFrame([(p.name, p.summary) for p in POLICIES.values()], columns=["policy", "what it changes"])

# %% [markdown]
# ## The paper's instances

# %%
runs, timings = load(P["paper_dir"])
paper = groups.by_group(runs, "policy", timings)
paper[["policy", "runs", "success_rate", "switches_mean", "rpl_mean", "npl_mean", "pi_mean", "pi_budget_mean",
       "compute_s_mean"]]

# %%
vs = groups.versus(paper, "policy", P["reference"])
for line in groups.winners(vs, "policy", P["reference"]):
    print(line)
vs

# %%
fig = groups.policy_figure(paper)
show(fig)
save_figure(fig, P["figures_dir"] / "policies_paper.png")

# %% [markdown]
# ## Generated instances: by number of parts and goal density

# %%
if (P["generated_dir"] / "runs.parquet").exists():
    gruns, gtimings = load(P["generated_dir"])
    gen = groups.by_group(gruns, ["policy", "n_parts"], gtimings)
    success = gen.pivot(index="policy", columns="n_parts", values="success_rate")
    print("success rate by policy (rows) and N (columns)")
    print(success.round(2).to_string())
    dens = groups.by_group(gruns, ["policy", "goal"], gtimings).pivot(index="policy", columns="goal",
                                                                       values="success_rate")
    print("success rate by policy and instance cell (n<N>-d<density>)")
    print(dens.round(2).to_string())
    # where does the baseline fail while some reactive policy succeeds?
    ok = gruns.pivot_table(index=["goal", "config"], columns="policy", values="success", aggfunc="first")
    if "planner" in ok:
        reactive = ok.drop(columns=["planner"]).any(axis=1)
        missed = ok.index[reactive & ~ok["planner"].astype(bool)]
        print(f"instances a reactive policy solves and the planner does not: {len(missed)}"
              + (f" ({', '.join(f'{g}/{c:02d}' for g, c in missed)})" if len(missed) else ""))
    best = gen.loc[gen.groupby("n_parts")["success_rate"].idxmax(), ["n_parts", "policy", "success_rate"]]
    for _, r in best.iterrows():
        print(f"N = {r['n_parts']}: highest success rate {r['success_rate']:.0%} ({r['policy']})")
    fig2 = groups.policy_figure(groups.by_group(gruns, "policy", gtimings))
    show(fig2)
    save_figure(fig2, P["figures_dir"] / "policies_generated.png")
else:
    print(f"{P['generated_dir']}: not simulated yet (disk-assembly sweep --file sweeps/policies-generated.yaml)")
