"""A slice of the hard benchmark end to end (the whole benchmark runs outside `make test`):
the sweep file's policies on a few instances, then the notebook's statements and figures."""

from __future__ import annotations

import runpy
from pathlib import Path

import pandas as pd
import pytest
import yaml

from pipeline.model.sweep import sweep_study
from pipeline.run.executors import InlineExecutor
from pipeline.run.runner import Outputs, run_study

ROOT = Path(__file__).resolve().parents[1]
SLICE = ["n08-d0.35-f0.044-compact-00", "n08-f0.044-scattered-00", "n12-f0.100-scattered-01"]


@pytest.fixture(scope="module")
def hard_slice(tmp_path_factory, warm):
    policies = yaml.safe_load((ROOT / "sweeps" / "policies-hard.yaml").read_text())["grid"]["policy"]
    st = sweep_study("hard", {"policy": policies})
    ids = [r.run_id for r in st.runs if r.run_id.split("-", 1)[1] in SLICE]
    assert len(ids) == len(SLICE) * len(policies)
    d = tmp_path_factory.mktemp("hard") / "policies-hard"
    out = run_study(st.select(run_ids=ids), Outputs(d, states=True), InlineExecutor())
    assert not out.failed
    return d, policies


def test_every_policy_ran_every_instance_safely(hard_slice):
    d, policies = hard_slice
    runs = pd.read_parquet(d / "runs.parquet")
    assert set(runs["policy"]) == set(policies)
    assert (runs["min_clearance"] > 0).all()
    assert set(runs["layout"]) == {"compact", "scattered"} and {"fill", "feasibility"} <= set(runs.columns)


def test_hard_notebook_computes_its_statements(hard_slice, monkeypatch, tmp_path):
    d, _ = hard_slice
    monkeypatch.setenv("DISK_ASSEMBLY_STUDY_DIRS", str(d))
    monkeypatch.setenv("DISK_ASSEMBLY_FIGURES_DIR", str(tmp_path / "figs"))
    monkeypatch.setenv("DISK_ASSEMBLY_RESULTS_DIR", str(tmp_path / "results"))
    ns = runpy.run_path(str(ROOT / "analysis" / "hard.py"))
    report = (tmp_path / "results" / "hard.md").read_text()
    assert "Best reactive policy over the whole benchmark" in report
    assert (tmp_path / "figs" / "hard_success.png").stat().st_size > 10_000
    cells = ns["cells"]
    # the intervals are Wilson intervals of the counts in the table
    row = cells.iloc[0]
    assert row["success_lo"] <= row["success_rate"] <= row["success_hi"]
    assert len(cells) == len(pd.read_parquet(d / "runs.parquet").groupby(["policy", "fill", "layout", "n_parts"]))
