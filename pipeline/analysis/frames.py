"""Frame strips like the paper's Figs. 3 and 5: one run drawn at sampled moments, from the tables.

Parts are shaded discs, their goals diamonds inside dashed outlines, the robot a black disc,
as in the paper. The moments are the start, the end of sampled moves (a move-part segment
ending: the moment a part has just been put down) and the end of the run, so the strip reads
as the paper's "sequentially and non-uniformly sampled moves of the robot".
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from pipeline.analysis.load import StudyTables
from pipeline.errors import InputError

PART_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
                "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def moments(events: pd.DataFrame, n_frames: int = 9) -> pd.DataFrame:
    """The steps to draw: the start, evenly chosen ends of moves, and the end of the run.

    Returns rows (step, label, part) with ``part`` the part just moved (-1 if none). When the
    run ends with a move (the usual case), the end frame is that move's frame.
    """
    ev = events.sort_values("step", kind="stable")
    moves = ev[ev["from_mode"].astype(str) == "move-part"].reset_index(drop=True)
    end_step = int(ev["step"].max()) if len(ev) else 0
    end = ev[ev["to_mode"].astype(str) == "done"]
    why = str(end["reason"].iloc[-1]) if len(end) else "end"
    rows = [(0, "start", -1)]
    before = moves[moves["step"] < end_step]
    inner = min(max(n_frames - 2, 0), len(before))
    if inner:
        for i in np.unique(np.round(np.linspace(0, len(before) - 1, inner)).astype(int)):
            rows.append((int(before["step"].iloc[i]), f"move {i + 1}/{len(moves)}", int(before["part"].iloc[i])))
    last = moves[moves["step"] == end_step]
    if end_step > 0:
        part = int(last["part"].iloc[-1]) if len(last) else -1
        rows.append((end_step, f"end: {why}" + (f" (move {len(moves)}/{len(moves)})" if len(last) else ""), part))
    return pd.DataFrame(rows, columns=["step", "label", "part"])


def state_at(states: pd.DataFrame, step: int) -> pd.Series:
    """The last logged state at or before ``step`` (switch moments are always logged)."""
    i = int(np.searchsorted(states["step"].to_numpy(), step, side="right")) - 1
    return states.iloc[max(i, 0)]


def draw_frame(ax, bodies: pd.DataFrame, box: tuple[float, float, float, float], state: pd.Series,
               trail: pd.DataFrame | None = None, moved: int = -1, title: str = "") -> None:
    """One frame: workspace, goals, parts and robot at ``state``; the robot's recent path as a trail."""
    xmin, xmax, ymin, ymax = box
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=0.8, color="0.4"))
    parts = bodies[bodies["body"] != "robot"]
    for k, (_, b) in enumerate(parts.iterrows()):
        c = PART_COLOURS[k % len(PART_COLOURS)]
        ax.add_patch(Circle((b["goal_x"], b["goal_y"]), b["radius"], fill=False, ls="--", lw=0.6, color=c))
        ax.plot(b["goal_x"], b["goal_y"], marker="D", ms=2.5, color=c)
        name = str(b["body"])
        x, y = state[f"{name}_x"], state[f"{name}_y"]
        ax.add_patch(Circle((x, y), b["radius"], color=c, alpha=0.55, lw=1.6 if k == moved else 0.5,
                            ec="black" if k == moved else c))
        ax.text(x, y, name.removeprefix("part"), ha="center", va="center", fontsize=6)
    if trail is not None and len(trail) > 1:
        ax.plot(trail["robot_x"], trail["robot_y"], lw=0.5, color="0.3", alpha=0.7)
    robot = bodies[bodies["body"] == "robot"].iloc[0]
    ax.add_patch(Circle((state["robot_x"], state["robot_y"]), robot["radius"], color="black"))
    ax.set_xlim(xmin - 1, xmax + 1)
    ax.set_ylim(ymin - 1, ymax + 1)
    ax.set_aspect("equal")
    ax.set_axis_off()  # the workspace rectangle is the frame
    ax.set_title(title, fontsize=7)


def frame_strip(tables: StudyTables, run_id: str, n_frames: int = 9, ncols: int = 3) -> Figure:
    """Draw run ``run_id`` at ``n_frames`` moments, left to right and top to bottom."""
    run = tables.run(run_id)
    states = tables.states(run_id)
    bodies = tables.run_bodies(run_id)
    box = (float(run["ws_xmin"]), float(run["ws_xmax"]), float(run["ws_ymin"]), float(run["ws_ymax"]))
    at = moments(tables.run_events(run_id), n_frames)
    nrows = int(np.ceil(len(at) / ncols))
    fig = Figure(figsize=(2.3 * ncols, 2.45 * nrows + 0.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    prev = 0
    for ax, (_, m) in zip(axes, at.iterrows(), strict=False):
        st = state_at(states, int(m["step"]))
        trail = states[(states["step"] >= prev) & (states["step"] <= m["step"])]
        moved = "" if m["part"] < 0 else f", part {m['part']} moved"
        draw_frame(ax, bodies, box, st, trail, int(m["part"]),
                   f"{m['label']}{moved}\nt = {st['t']:.0f}, step {int(st['step'])}")
        prev = int(m["step"])
    for ax in axes[len(at):]:
        ax.set_axis_off()
    fig.suptitle(f"run {run_id}: goal {run['goal']} (log$_{{10}}$ β = {run['log10_beta']:.2f}), "
                 f"{run['termination']} after {run['switches']} switches; npl {run['npl']:.2f}, "
                 f"rpl {run['rpl']:.1f}, pi {run['pi']:.3f}", fontsize=8)
    return fig


def typical_run(runs: pd.DataFrame, goal: str, metric: str = "npl") -> str:
    """The run of ``goal`` whose ``metric`` is the median one (the lower middle for even counts)."""
    g = runs[runs["goal"].astype(str) == str(goal)].sort_values([metric, "run_id"], kind="stable")
    if g.empty:
        raise InputError(f"goal {goal}: no runs of that goal")
    return str(g["run_id"].iloc[(len(g) - 1) // 2])
