"""The problem generator: density as asked, nothing overlapping, any N, reproducible."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import InputError
from pipeline.model.generator import generate_problem, goal_density
from pipeline.model.params import Params
from pipeline.model.study import load_study
from pipeline.solve import solve as simulate

from .safety import assert_safe


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 20), density=st.sampled_from([0.2, 0.3, 0.4, 0.5]),
       lo=st.floats(1.0, 3.0), width=st.floats(0.0, 3.0))
def test_generated_problems_are_valid_and_as_dense_as_asked(seed, n, density, lo, width):
    try:
        p = generate_problem(np.random.default_rng(seed), n, (lo, lo + width), density)
    except InputError as exc:  # a density out of reach is said, never silently missed
        assert "could not pack" in str(exc)
        assert n <= 3 or density >= 0.5
        return
    # Problem() itself rejects overlaps and bodies outside the box; check again independently
    assert p.n_parts == n
    assert goal_density(p.goals, p.radii) == pytest.approx(density if n > 1 else 1.0, rel=1e-6)
    for pos in (p.starts, p.goals):
        gaps = np.linalg.norm(pos[:, None] - pos[None], axis=2) - (p.radii[:, None] + p.radii[None])
        assert (gaps[~np.eye(n, dtype=bool)] > 0).all()
        assert (pos - p.radii[:, None] > p.box[[0, 2]]).all() and (pos + p.radii[:, None] < p.box[[1, 3]]).all()
    assert ((p.radii >= lo) & (p.radii <= lo + width)).all()


def test_same_seed_same_problem_and_errors():
    a = generate_problem(np.random.default_rng(5), 8, (2.5, 5.0), 0.4)
    b = generate_problem(np.random.default_rng(5), 8, (2.5, 5.0), 0.4)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    with pytest.raises(InputError, match="density"):
        generate_problem(np.random.default_rng(5), 8, (2.5, 5.0), 0.9)
    with pytest.raises(InputError, match="n_parts"):
        generate_problem(np.random.default_rng(5), 0)


def test_generated_study():
    st_ = load_study("generated")
    cells = {r.goal for r in st_.runs}
    assert {r.problem.n_parts for r in st_.runs} == {4, 6, 8, 10, 12}
    assert len(cells) == 15 and len(st_.runs) == 45
    for r in st_.runs:
        d = float(r.goal.split("-d")[1])
        assert goal_density(r.problem.goals, r.problem.radii) == pytest.approx(d, rel=1e-6)
    assert len({r.run_id for r in st_.runs}) == len(st_.runs)


@pytest.mark.parametrize("method", ["reactive", "planner"])
def test_twenty_parts_run_safely(warm, method):
    p = generate_problem(np.random.default_rng(20), 20, (2.0, 3.5), 0.3)
    res = simulate(p, Params(method=method, switch_budget=30, log_all=True))
    assert_safe(p, res.trace)
    assert res.termination in ("assembled", "fixed_point", "switch_budget", "step_budget")


# ---------------------------------------------------------------------------- issue 10: fill and layout


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([8, 12, 16, 20]),
       fill=st.sampled_from([0.044, 0.10, 0.20]), layout=st.sampled_from(["compact", "scattered"]))
def test_fill_and_layout_are_reached(seed, n, fill, layout):
    from pipeline.model.generator import workspace_fill

    p = generate_problem(np.random.default_rng(seed), n, (2.5, 5.0), 0.35, fill=fill, layout=layout)
    assert workspace_fill(p) == pytest.approx(fill, rel=1e-9)
    if layout == "compact":
        assert goal_density(p.goals, p.radii) == pytest.approx(0.35, rel=1e-6)
        # a cluster about the middle of the box
        np.testing.assert_allclose(p.goals.mean(axis=0), (p.box[[0, 2]] + p.box[[1, 3]]) / 2, atol=1e-9)
    else:
        # scattered over the box: far looser than the compact cluster
        assert goal_density(p.goals, p.radii) < 0.35
    for pos in (p.starts, p.goals):
        gaps = np.linalg.norm(pos[:, None] - pos[None], axis=2) - (p.radii[:, None] + p.radii[None])
        assert (gaps[~np.eye(n, dtype=bool)] >= 1.0 - 1e-9).all() or pos is p.goals
        assert (gaps[~np.eye(n, dtype=bool)] > 0).all()
        assert (pos - p.radii[:, None] > p.box[[0, 2]]).all() and (pos + p.radii[:, None] < p.box[[1, 3]]).all()


def test_unplaceable_cell_is_said():
    with pytest.raises(InputError, match="cannot place 8 parts at fill 0.3 with compact goals"):
        generate_problem(np.random.default_rng(1), 8, (2.5, 5.0), 0.2, fill=0.3, layout="compact")
    with pytest.raises(InputError, match="cannot (scatter the goals|place)"):
        generate_problem(np.random.default_rng(1), 20, (2.5, 5.0), 0.35, fill=0.45, layout="scattered")
    with pytest.raises(InputError, match="layout"):
        generate_problem(np.random.default_rng(1), 8, layout="ring")


def test_unplaceable_cell_exits_2_and_writes_nothing(tmp_path):
    from typer.testing import CliRunner

    from pipeline.cli import app

    study = tmp_path / "full.yaml"
    study.write_text("name: full\ngenerate: {n_parts: [8], density: 0.2, fill: [0.1, 0.3], layout: compact, "
                     "instances: 2, seed: 1}\n")
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["simulate", "--study", str(study), "--out", str(out), "--no-record"])
    assert r.exit_code == 2
    assert "cell n08-d0.20-f0.300-compact" in r.output and "cannot place" in r.output
    assert not out.exists()


def test_hard_study():
    from pipeline.model.generator import workspace_fill

    s = load_study("hard")
    assert len(s.runs) == 240 and len({r.run_id for r in s.runs}) == 240
    cells = {}
    for r in s.runs:
        cells.setdefault((r.problem.n_parts, round(workspace_fill(r.problem), 3), r.layout), []).append(r)
    assert len(cells) == 24 and all(len(v) == 10 for v in cells.values())
    assert {k[1] for k in cells} == {0.044, 0.1, 0.2} and {k[2] for k in cells} == {"compact", "scattered"}
    assert s.runs[0].run_id == "n08-d0.35-f0.044-compact-00"
    assert any(r.run_id == "n20-f0.200-scattered-09" for r in s.runs)
    # the legacy generated study keeps its ids and its layout column says compact
    g = load_study("generated")
    assert g.runs[0].run_id == "n04-d0.25-00" and {r.layout for r in g.runs} == {"compact"}
