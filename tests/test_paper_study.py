"""The paper's study end to end: it assembles, it is safe on every logged step, and the
path-length metrics can be recomputed from the logged states."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.model.study import load_study
from pipeline.run.executors import LocalExecutor
from pipeline.run.runner import Outputs, run_study, warm_up

from .safety import assert_safe


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    st = load_study("paper")
    out = tmp_path_factory.mktemp("paper") / "paper"
    res = run_study(st, Outputs(out), LocalExecutor(None, warm_up))
    return st, out, res


def test_at_least_95_percent_assemble(paper):
    st, out, res = paper
    runs = pd.read_parquet(out / "runs.parquet")
    assert len(runs) == 150 and not res.failed
    assert runs["success"].mean() >= 0.95, runs["termination"].value_counts().to_dict()
    ok = runs[runs["success"]]
    assert (ok["pi"] <= np.sqrt(6) * st.params.goal_tol).all()  # every part within goal_tol


def test_every_logged_step_is_safe_and_metrics_recompute(paper):
    st, out, _ = paper
    runs = pd.read_parquet(out / "runs.parquet").set_index("run_id")
    for spec in st.runs:
        states = pd.read_parquet(out / "states" / f"{spec.run_id}.parquet")
        tr = states.drop(columns=["run_id"]).assign(mode=states["mode"].cat.codes).to_numpy(float)
        assert_safe(spec.problem, tr)
        n = spec.problem.n_parts
        d0 = np.linalg.norm(spec.problem.starts - spec.problem.goals)
        rpl = np.linalg.norm(np.diff(tr[:, 4:6], axis=0), axis=1).sum() / d0
        npl = np.linalg.norm(np.diff(tr[:, 6 : 6 + 2 * n], axis=0), axis=1).sum() / d0
        row = runs.loc[spec.run_id]
        assert rpl == pytest.approx(row["rpl"], rel=0.01)
        assert npl == pytest.approx(row["npl"], rel=0.01)
        pi = np.linalg.norm(tr[-1, 6 : 6 + 2 * n].reshape(n, 2) - spec.problem.goals)
        assert pi == pytest.approx(row["pi"], abs=1e-12)
