"""The analysis notebooks (analysis/*.py, jupytext percent format) run headless on a small
study, their numbers match the tables, and they are valid notebooks for Jupyter."""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.analysis.notebook import ENV_PREFIX, parameters

from .test_analyse import PNG, by_goal, mixed_study  # noqa: F401 (a fixture)

ROOT = Path(__file__).resolve().parents[1]
# the notebooks of the study pipeline (the `notebooks` stage of dvc.yaml); analysis/ may hold others
NOTEBOOKS = [ROOT / "analysis" / f"{n}.py" for n in ("difficulty", "frame_strips", "paper_comparison")]


@pytest.fixture
def nb_env(mixed_study, tmp_path, monkeypatch):  # noqa: F811
    """Point the notebooks at the small study and at scratch output directories."""
    monkeypatch.setenv(f"{ENV_PREFIX}STUDY_DIR", str(mixed_study))
    monkeypatch.setenv(f"{ENV_PREFIX}FIGURES_DIR", str(tmp_path / "figures"))
    monkeypatch.setenv(f"{ENV_PREFIX}RESULTS_DIR", str(tmp_path / "results"))
    return mixed_study, tmp_path


def run(name: str) -> dict:
    return runpy.run_path(str(ROOT / "analysis" / f"{name}.py"), run_name="__main__")


def test_the_dvc_stage_runs_these_notebooks():
    stage = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["notebooks"]
    assert all(str(p.relative_to(ROOT)) in stage["cmd"] and str(p.relative_to(ROOT)) in stage["deps"]
               for p in NOTEBOOKS)


def test_difficulty_notebook(nb_env):
    study, out = nb_env
    ns = run("difficulty")
    ref = by_goal(pd.read_parquet(study / "runs.parquet"))
    table = ns["table"].set_index("goal")
    for col in ("npl_mean", "npl_std", "rpl_mean", "switches_mean", "switches_std", "pi_mean", "pi_budget_mean"):
        np.testing.assert_allclose(table[col], ref[col], rtol=1e-12, err_msg=col)
    names = {p.name for p in (out / "figures").iterdir()}
    assert {"fig6_npl.png", "fig7_rpl.png", "fig8_switches.png", "fig9_pi.png", "success_rate.png"} <= names
    assert all((out / "figures" / n).read_bytes().startswith(PNG) for n in names)


def test_frame_strips_notebook(nb_env):
    study, out = nb_env
    ns = run("frame_strips")
    runs = pd.read_parquet(study / "runs.parquet")
    chosen = ns["chosen"]
    easiest = runs.loc[runs["log10_beta"].idxmax(), "goal"]
    hardest = runs.loc[runs["log10_beta"].idxmin(), "goal"]
    easy = runs[runs["goal"] == easiest]
    assert chosen["frames_easiest"] == easy.loc[easy["initial_error"].idxmin(), "run_id"]
    hard = runs[runs["goal"] == hardest].sort_values("npl")
    assert chosen["frames_hardest"] == hard["run_id"].iloc[(len(hard) - 1) // 2]  # the median npl
    assert chosen["frames_worst"] == runs.loc[~runs["success"], "run_id"].iloc[0]  # the fixture has failures
    for name in chosen:
        assert (out / "figures" / f"{name}.png").read_bytes().startswith(PNG)


def test_frame_strips_run_choice_from_env(nb_env, monkeypatch):
    _, out = nb_env
    monkeypatch.setenv(f"{ENV_PREFIX}HARD_RUN", "c-01")
    monkeypatch.setenv(f"{ENV_PREFIX}N_FRAMES", "4")
    ns = run("frame_strips")
    assert ns["chosen"]["frames_hardest"] == "c-01" and ns["P"]["n_frames"] == 4


def test_paper_comparison_notebook(nb_env):
    study, out = nb_env
    ns = run("paper_comparison")
    runs = pd.read_parquet(study / "runs.parquet")
    c = ns["comparison"].set_index("claim")
    # the verdicts follow from the tables, recomputed here
    npl = runs["npl"].mean()
    assert c.loc["npl ≈ 5", "verdict"] == ("agree" if abs(npl / 5 - 1) <= 0.25 else "differ")
    assert f"{npl:.3g}" in c.loc["npl ≈ 5", "statement"]
    easiest = runs[runs["log10_beta"] == runs["log10_beta"].max()]
    spp = (easiest["switches"] / easiest["n_parts"]).mean()
    claim = "≈ 3 switches per part on the easiest goal"
    assert c.loc[claim, "verdict"] == ("agree" if abs(spp / 3 - 1) <= 0.25 else "differ")
    n_fail = int((~runs["success"]).sum())
    assert f"{n_fail}/{len(runs)} not assembled" in c.loc["failure rate", "ours"]
    for why, k in runs.loc[~runs["success"], "termination"].value_counts().items():
        assert f"{k} by {why}" in c.loc["failure rate", "ours"]
    md = (out / "results" / "paper_comparison.md").read_text()
    assert all(claim in md for claim in c.index)
    assert len(pd.read_csv(out / "results" / "paper_comparison.csv")) == len(c)


def test_notebook_runner_plain_and_bad_input(nb_env, tmp_path):
    """The DVC stage's command: all notebooks in one process; a bad study is one line, exit 2."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "pipeline.analysis.notebook", *map(str, NOTEBOOKS)]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("ran ") == len(NOTEBOOKS)
    env[f"{ENV_PREFIX}STUDY_DIR"] = str(tmp_path / "nowhere")
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.startswith("error:") and len(r.stderr.splitlines()) == 1, r.stderr


def test_a_notebook_run_as_a_script_ends_bad_input_in_one_line(tmp_path):
    """`python analysis/sensitivity.py` on a sweep that is not there ended in a Python traceback."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), f"{ENV_PREFIX}SWEEP_DIR": str(tmp_path / "nowhere")}
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "sensitivity.py")], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"error: {tmp_path / 'nowhere'}"), r.stderr


def test_parameters_precedence(tmp_path, monkeypatch):
    (tmp_path / "params.yaml").write_text("study: smoke\nnotebooks:\n  n_frames: 5\n  other: 1\n")
    sub = tmp_path / "analysis"
    sub.mkdir()
    monkeypatch.chdir(sub)  # like a Jupyter kernel started in analysis/
    defaults = {"study_dir": "runs/paper", "figures_dir": "analysis/figures", "n_frames": 9}
    p = parameters(defaults, environ={})
    assert p["study_dir"] == tmp_path / "runs" / "smoke" and p["figures_dir"] == tmp_path / "analysis" / "figures"
    assert p["n_frames"] == 5 and "other" not in p
    p = parameters(defaults, environ={f"{ENV_PREFIX}STUDY_DIR": "here", f"{ENV_PREFIX}N_FRAMES": "3"})
    assert p["study_dir"] == sub / "here" and p["n_frames"] == 3


def test_a_variable_the_notebook_does_not_take_is_named(tmp_path, monkeypatch, capsys):
    """``DISK_ASSEMBLY_STUDY_DIR`` given to a notebook that reads ``SWEEP_DIR`` analysed the
    default sweep without a word; the command line's own variables are not the notebook's."""
    monkeypatch.chdir(tmp_path)
    p = parameters({"sweep_dir": "runs/k-grid"}, paths=("sweep_dir",),
                   environ={f"{ENV_PREFIX}STUDY_DIR": "x", f"{ENV_PREFIX}DAEMON": "off"})
    assert p["sweep_dir"] == tmp_path / "runs" / "k-grid"
    err = capsys.readouterr().err
    assert "DISK_ASSEMBLY_STUDY_DIR: not a parameter" in err and "DISK_ASSEMBLY_SWEEP_DIR" in err
    assert "DAEMON" not in err.split("ignored")[0]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_is_a_jupytext_percent_notebook(path):
    jupytext = pytest.importorskip("jupytext")
    nb = jupytext.read(path)
    assert nb.metadata["jupytext"]["text_representation"]["format_name"] == "percent"
    assert nb.metadata["kernelspec"]["name"] == "python3"
    tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and "parameters(" in tagged[0].source
    assert nb.cells[0].cell_type == "markdown" and sum(c.cell_type == "code" for c in nb.cells) >= 3
    assert jupytext.writes(nb, fmt="py:percent") == path.read_text()  # round-trips unchanged


@pytest.mark.slow
def test_notebooks_execute_in_a_jupyter_kernel(nb_env, tmp_path):
    pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nbformat = pytest.importorskip("nbformat")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "pipeline.analysis.notebook", *map(str, NOTEBOOKS), "--ipynb", str(tmp_path / "nb")]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for path in NOTEBOOKS:
        nb = nbformat.read(tmp_path / "nb" / f"{path.stem}.ipynb", as_version=4)
        outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"]
        if path.stem != "paper_comparison":  # the figures are shown inline
            assert any("image/png" in o.get("data", {}) for o in outputs), path.stem
