"""`disk-assembly compare`: several runs in one recording, each under its own entity root,
read back against each run's states table."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.sinks import compare

runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "smoke"
    r = cli("simulate", "--study", "smoke", "--starts", 1, "--out", out, "-q")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "sweep"
    r = cli("sweep", "--study", "smoke", "--seeds", 1, "--grid", "policy=corrected,annealed", "--states", "--record",
            "--out", out, "-q")
    assert r.exit_code == 0, r.output
    return out


def read(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RrdReader(path).stream().collect()


def robot(store, root, index="step"):
    t = store.reader(index=index, contents=f"/{root}/world/robot").to_arrow_table().sort_by(index)
    arr = t.column(f"/{root}/world/robot:Points2D:positions").combine_chunks()
    return t, arr.flatten().flatten().to_numpy().reshape(len(t), 2)


def test_each_run_under_its_root_equals_its_states(study, tmp_path):
    out = tmp_path / "cmp.rrd"
    r = cli("compare", study / "a-00", study / "f-00", "--out", out)
    assert r.exit_code == 0, r.output
    st = read(out)
    roots = {ch.entity_path.split("/")[1] for ch in st.stream()} - {"__properties"}
    assert roots == {"a-00", "f-00"}
    for rid in ("a-00", "f-00"):
        states = pd.read_parquet(study / "states" / f"{rid}.parquet")
        t, xy = robot(st, rid)
        assert t.column("step").to_pylist() == states["step"].tolist()
        np.testing.assert_allclose(xy, states[["robot_x", "robot_y"]].to_numpy(), atol=1e-4)
        series = np.array(t.column(f"/{rid}/world/robot:Scalars:scalars").to_pylist())
        np.testing.assert_array_equal(series, states[["potential", "clearance"]].to_numpy())
        names = st.reader(index=None, contents=f"/{rid}/world/robot").to_arrow_table()
        assert names.column(f"/{rid}/world/robot:SeriesLines:names")[0].as_py() == [
            f"{rid}: active potential", f"{rid}: smallest clearance"]
    # a blueprint with a workspace per run
    r = RrdReader(out)
    bp = r.stream(store=r.blueprints()[0]).collect()
    origins = set()
    for ch in bp.stream():
        rb = ch.to_record_batch()
        for name in rb.schema.names:
            if name.endswith("space_origin"):
                origins.update(v[0] for v in rb.column(name).to_pylist() if v)
    assert {"/a-00/world", "/f-00/world"} <= origins


def test_align_progress_adds_the_fraction_done(study, tmp_path):
    out = tmp_path / "p.rrd"
    assert cli("compare", study / "a-00", study / "f-00", "--out", out, "--align", "progress").exit_code == 0
    st = read(out)
    for rid in ("a-00", "f-00"):
        states = pd.read_parquet(study / "states" / f"{rid}.parquet")
        t, xy = robot(st, rid, index="step")
        prog = t.column("progress").to_numpy()
        assert prog[0] == 0 and prog[-1] == compare.PROGRESS_SCALE and (np.diff(prog) >= 0).all()
        np.testing.assert_allclose(xy, states[["robot_x", "robot_y"]].to_numpy(), atol=1e-4)


def test_by_policy_in_a_sweep(sweep, tmp_path):
    out = tmp_path / "pol.rrd"
    r = cli("compare", sweep, "--run", "a-00", "--by", "policy", "--out", out)
    assert r.exit_code == 0, r.output
    st = read(out)
    runs = pd.read_parquet(sweep / "runs.parquet")
    for policy in ("corrected", "annealed"):
        (rid,) = runs[(runs["policy"] == policy) & runs["run_id"].str.endswith("-a-00")]["run_id"]
        states = pd.read_parquet(sweep / "states" / f"{rid}.parquet")
        _, xy = robot(st, policy)
        np.testing.assert_allclose(xy, states[["robot_x", "robot_y"]].to_numpy(), atol=1e-4)


def test_bad_input_and_stale(study, tmp_path):
    def one_line(r):
        assert r.exit_code == 2, r.output
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        return r.stderr

    assert "at least two" in one_line(cli("compare", study / "a-00", "--out", tmp_path / "x.rrd"))
    assert "--align" in one_line(cli("compare", study / "a-00", study / "f-00", "--out", tmp_path / "x.rrd",
                                     "--align", "wall"))
    assert "--by" in one_line(cli("compare", study, "--run", "a-00", "--by", "nope", "--out", tmp_path / "x.rrd"))
    d = tmp_path / "s"
    import shutil

    shutil.copytree(study, d)
    before = (d / "recordings" / "a-00.rrd").read_bytes()
    for out in (d / "recordings" / "a-00.rrd", d / "recordings" / "both.rrd"):
        assert "recordings/" in one_line(cli("compare", d / "a-00", d / "f-00", "--out", out))
    assert (d / "recordings" / "a-00.rrd").read_bytes() == before and not (d / "recordings" / "both.rrd").exists()
    shutil.copy(d / "recordings" / "f-00.rrd", d / "recordings" / "a-00.rrd")
    msg = one_line(cli("compare", d / "a-00", d / "f-00", "--out", tmp_path / "x.rrd"))
    assert "stale" in msg and "--run a-00" in msg
    assert not (tmp_path / "x.rrd").exists()


def test_a_run_given_twice_is_told_apart(study, tmp_path):
    """Both views and both sets of series were labelled "a-00" (the roots were /a-00 and /a-00_2)."""
    out = tmp_path / "twice.rrd"
    r = cli("compare", study / "a-00", study / "a-00", "--out", out)
    assert r.exit_code == 0, r.output
    st = read(out)
    for root, label in (("a-00", "a-00"), ("a-00_2", "a-00 (2)")):
        names = st.reader(index=None, contents=f"/{root}/world/robot").to_arrow_table()
        assert names.column(f"/{root}/world/robot:SeriesLines:names")[0].as_py()[0] == f"{label}: active potential"
