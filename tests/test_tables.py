"""The tables read in one line by pandas, pyarrow, polars and DuckDB, with the same rows."""

from __future__ import annotations

import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.model.study import load_study
from pipeline.run.runner import Outputs, run_study


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory, warm):
    d = tmp_path_factory.mktemp("tables") / "smoke"
    run_study(load_study("smoke").select(max_starts=2), Outputs(d))
    return d


@pytest.mark.parametrize("name", ["runs.parquet", "bodies.parquet", "events.parquet", "states"])
def test_one_line_readers_agree(study_dir, name):
    polars = pytest.importorskip("polars")
    duckdb = pytest.importorskip("duckdb")
    path = study_dir / name
    glob = f"{path}/*.parquet" if path.is_dir() else str(path)
    a = pd.read_parquet(path)
    b = pq.read_table(path)
    c = polars.read_parquet(glob)
    d = duckdb.sql(f"SELECT * FROM read_parquet('{glob}')").df()
    assert len(a) == b.num_rows == c.height == len(d) > 0
    assert list(a.columns) == b.column_names == c.columns == list(d.columns)
    key = "run_id"
    assert sorted(a[key].astype(str).unique()) == sorted(d[key].astype(str).unique())


def test_schema(study_dir):
    runs = pd.read_parquet(study_dir / "runs.parquet")
    for col in ("run_id", "goal", "log10_beta", "seed", "success", "termination", "steps", "switches", "npl", "rpl",
                "pi", "k1", "k2", "k3", "goal_tol", "switch_budget", "policy"):
        assert col in runs
    states = pd.read_parquet(study_dir / "states")
    expected = ["run_id", "step", "t", "mode", "active_part", "robot_x", "robot_y"]
    expected += [f"part{i}_{a}" for i in range(6) for a in "xy"] + ["potential", "clearance"]
    assert list(states.columns) == expected
    events = pd.read_parquet(study_dir / "events.parquet")
    assert list(events.columns) == ["run_id", "step", "t", "from_mode", "to_mode", "part", "reason", "cause"]
    # every mode change in the states is at a step that also has an event
    for run_id, s in states.groupby("run_id"):
        ev_steps = set(events.loc[events["run_id"] == run_id, "step"])
        assert ev_steps <= set(s["step"])  # every switch event sits on a logged state
        mode = s["mode"].astype(str).to_numpy()
        changes = s["step"].to_numpy()[1:][mode[1:] != mode[:-1]]
        prev = s["step"].to_numpy()[:-1][mode[1:] != mode[:-1]]
        # a change shows at the first row after the switch: the switch is at that row's predecessor
        assert all(p in ev_steps or c in ev_steps for p, c in zip(prev, changes))
