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
# # Frame strips: one run at sampled moments (the paper's Figs. 3 and 5)
#
# The paper shows two runs as strips of frames: parts as shaded discs over their goal
# positions (diamonds), the robot as a black disc. Fig. 3 is a start in which most parts
# are already near their goals, so the robot has to move some away before it can place the
# rest; Fig. 5 is a run on the hardest goal (β = 8.8e48). We draw the same from the tables
# (`states/<run_id>.parquet`, `bodies.parquet`, `events.parquet`): the start, evenly chosen
# ends of moves (the part just put down is outlined) and the end; the grey line is the
# robot's path since the previous frame.
#
# Which runs: unless set, the run of the easiest goal whose start is closest to its goal
# (as in Fig. 3), and the typical (median npl) run of the hardest goal (as in Fig. 5). A third
# strip shows the worst run, to see how the scheme fails: the first run that was not
# assembled or, if every run was, the one that needed the most switches.

# %% tags=["parameters"]
from pipeline.analysis.notebook import parameters, show

P = parameters({"study_dir": "runs/paper", "figures_dir": "analysis/figures", "easy_run": "", "hard_run": "",
                "n_frames": 9})
print({k: str(v) for k, v in P.items()})

# %%
from pipeline.analysis.figures import save_figure
from pipeline.analysis.frames import frame_strip, typical_run
from pipeline.analysis.load import read_study
from pipeline.analysis.summary import difficulty_order

tables = read_study(P["study_dir"])
runs = tables.runs
order = difficulty_order(runs)
easiest, hardest = order[0], order[-1]
easy = runs[runs["goal"] == easiest]
easy_run = P["easy_run"] or str(easy.sort_values(["initial_error", "run_id"])["run_id"].iloc[0])
hard_run = P["hard_run"] or typical_run(runs, hardest, "npl")
failed = runs.loc[~runs["success"].astype(bool), "run_id"].astype(str).tolist()
most_switches = str(runs.sort_values(["switches", "run_id"], ascending=[False, True])["run_id"].iloc[0])
worst_run = failed[0] if failed else most_switches
chosen = {"frames_easiest": easy_run, "frames_hardest": hard_run, "frames_worst": worst_run}
print(f"{len(failed)} of {len(runs)} runs not assembled; worst run: {worst_run}")
cols = ["run_id", "goal", "log10_beta", "termination", "switches", "npl", "rpl", "pi", "initial_error"]
runs.set_index("run_id").loc[list(chosen.values()), cols[1:]]

# %% [markdown]
# ## Like Fig. 3: a start near the goal, on the easiest goal

# %%
no_states = [rid for rid in chosen.values() if not tables.has_states(rid)]
if no_states:  # a sweep keeps no states by default: say so, rather than a traceback from the reader
    raise SystemExit(f"error: {P['study_dir']}: no states table for {', '.join(no_states)}, so no frame strip; "
                     "run the study again with --states (e.g. `disk-assembly sweep ... --states`)")
strips = {name: frame_strip(tables, rid, n_frames=P["n_frames"]) for name, rid in chosen.items()}
show(strips["frames_easiest"])

# %% [markdown]
# ## Like Fig. 5: a typical run on the hardest goal

# %%
show(strips["frames_hardest"])

# %% [markdown]
# ## The worst run: the first not assembled, else the one with the most switches

# %%
show(strips["frames_worst"])

# %%
for name, fig in strips.items():
    print("wrote", save_figure(fig, P["figures_dir"] / f"{name}.png", dpi=100), f"(run {chosen[name]})")
