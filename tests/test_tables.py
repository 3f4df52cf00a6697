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


def _legacy_events_record(spec, res) -> dict:
    """A run's events as checkpoints held them before 2026-12-21: a list a column, names for
    the categories (the code of that day's ``tables.events_record``)."""
    import numpy as np

    from pipeline.trajectory import CAUSES, MODES, REASONS, event_columns

    ev = event_columns(res.events)

    def names(col, vocabulary):
        return [vocabulary[c] for c in ev[col].astype(np.int64).tolist()]

    return {"run_id": [spec.run_id] * len(res.events), "step": ev["step"].astype(np.int64).tolist(),
            "t": ev["t"].tolist(), "from_mode": names("from_mode", MODES), "to_mode": names("to_mode", MODES),
            "part": ev["part"].astype(np.int64).tolist(), "reason": names("reason", REASONS),
            "cause": names("cause", CAUSES)}


def test_events_table_is_every_runs_events_frame_and_reads_the_old_checkpoints(warm):
    import msgpack

    from pipeline.sinks import tables
    from pipeline.solve import solve

    specs = load_study("smoke").select(max_starts=2).runs[:4]
    results = [solve(s.problem, s.params) for s in specs]
    ids = [s.run_id for s in specs]
    expected = pd.concat([tables.events_frame(s, r) for s, r in zip(specs, results)], ignore_index=True)
    assert len(expected) > 4 * 2

    def through_checkpoint(record):  # what a checkpoint gives back
        return msgpack.unpackb(msgpack.packb(record), raw=False, strict_map_key=False)

    new = [through_checkpoint(tables.events_record(s, r)) for s, r in zip(specs, results)]
    old = [through_checkpoint(_legacy_events_record(s, r)) for s, r in zip(specs, results)]
    for records in (new, old, [new[0], old[1], new[2], old[3]]):  # a study resumed across the change
        got = tables.events_table(ids, records)
        pd.testing.assert_frame_equal(got, expected, check_exact=True)
        assert [tables.event_rows(r) for r in records] == [len(r.events) for r in results]
    assert tables.events_table([], []).empty
