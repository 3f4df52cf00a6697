"""The built-in studies: the paper's design, selection, and the determinism of its tables."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from pipeline.model.paper import PAPER_LOG10_BETA
from pipeline.model.study import builtin_studies, load_study
from pipeline.run.executors import InlineExecutor, LocalExecutor
from pipeline.run.runner import Outputs, run_study, warm_up


def test_paper_study_design():
    st = load_study("paper")
    assert len(st.runs) == 150
    goals = sorted({r.goal for r in st.runs})
    assert goals == list("abcdef")
    for g, target in PAPER_LOG10_BETA.items():
        specs = [r for r in st.runs if r.goal == g]
        assert len(specs) == 25
        for r in specs:
            assert abs(r.log10_beta - target) <= 0.02
    # the same 25 starts for every goal (common random numbers), all different from each other
    by_goal = {g: [r.problem.starts for r in st.runs if r.goal == g] for g in goals}
    for g in goals:
        for a, b in zip(by_goal["a"], by_goal[g]):
            np.testing.assert_array_equal(a, b)
    assert len({r.problem.starts.tobytes() for r in st.runs}) == 25
    p = st.runs[0].problem
    np.testing.assert_array_equal(sorted(p.radii), [2.5, 3.0, 3.5, 4.0, 4.5, 5.0])
    assert p.robot_radius == 3.0 and tuple(p.box) == (0, 80, 0, 80)
    assert p.robot_start[0] < 10 and p.robot_start[1] > 70  # upper-left corner
    # difficulty: the goals get tighter from a to f
    betas = [np.mean([r.log10_beta for r in st.runs if r.goal == g]) for g in goals]
    assert betas == sorted(betas, reverse=True)


def test_overrides_and_selection():
    st = load_study("paper", {"k3": 32.0})
    assert st.params.k3 == 32.0 and all(r.params.k3 == 32.0 for r in st.runs)
    sub = st.select(goals=["f"], max_starts=2)
    assert [r.run_id for r in sub.runs] == ["f-00", "f-01"]
    assert st.fingerprint() != load_study("paper").fingerprint()
    assert "paper" in builtin_studies() and "smoke" in builtin_studies()


def read_all(d):
    files = sorted(p.relative_to(d) for p in d.rglob("*.parquet") if p.name != "timings.parquet")
    return {str(f): (d / f).read_bytes() for f in files}


@pytest.mark.parametrize("jobs", [1, 2])
def test_same_study_same_tables_bit_for_bit(tmp_path, warm, jobs):
    st = load_study("smoke")
    ex = InlineExecutor() if jobs == 1 else LocalExecutor(jobs, warm_up)
    a = run_study(st, Outputs(tmp_path / "a"), ex)
    b = run_study(st, Outputs(tmp_path / "b"), InlineExecutor())
    assert a.computed == b.computed == len(st.runs)
    fa, fb = read_all(tmp_path / "a"), read_all(tmp_path / "b")
    assert fa.keys() == fb.keys() and len(fa) == 3 + len(st.runs)
    for k in fa:
        assert fa[k] == fb[k], k
    runs = pd.read_parquet(tmp_path / "a" / "runs.parquet")
    assert list(runs["run_id"]) == [r.run_id for r in st.runs]
    # run again into the same directory: everything reused, same bytes
    c = run_study(st, Outputs(tmp_path / "a"), InlineExecutor())
    assert c.reused == len(st.runs) and c.computed == 0
    assert read_all(tmp_path / "a") == fa


def test_a_different_study_is_not_mixed_in(tmp_path, warm):
    from pipeline.errors import InputError

    st = load_study("smoke").select(max_starts=1)
    run_study(st, Outputs(tmp_path / "a"))
    with pytest.raises(InputError, match="another study, or of another selection of its runs"):
        run_study(load_study("smoke", {"k3": 30.0}).select(max_starts=1), Outputs(tmp_path / "a"))
    out = run_study(load_study("smoke", {"k3": 30.0}).select(max_starts=1), Outputs(tmp_path / "a"), fresh=True)
    assert out.computed == 2


@pytest.mark.parametrize("limit", [("TABLE_CHUNK", 2), ("EVENT_CHUNK", 1)])
def test_tables_written_in_several_chunks_hold_the_same_rows(tmp_path, warm, monkeypatch, limit):
    import pyarrow.parquet as pq

    from pipeline.run import runner

    st = load_study("smoke")
    one = run_study(st, Outputs(tmp_path / "one", states=False), InlineExecutor())
    monkeypatch.setattr(runner, *limit)  # 6 runs -> 3 row groups (2 runs each) or 6 (a run each)
    run_study(st, Outputs(tmp_path / "many", states=False), InlineExecutor())
    assert one.computed == len(st.runs)
    groups = pq.ParquetFile(tmp_path / "many" / "events.parquet").num_row_groups
    assert groups == (3 if limit[0] == "TABLE_CHUNK" else len(st.runs))
    for name in ("runs", "bodies", "events"):
        a = pd.read_parquet(tmp_path / "one" / f"{name}.parquet")
        b = pd.read_parquet(tmp_path / "many" / f"{name}.parquet")
        pd.testing.assert_frame_equal(a, b)


def test_the_paper_goal_scales_known_in_advance_are_brentqs_own(monkeypatch):
    """paper.KNOWN_SCALES spares every paper command the import of scipy.optimize: each entry must
    be exactly the root brentq finds, and every goal of the paper study must find its entry."""
    import pipeline.model.paper as paper

    known = load_study("paper")
    monkeypatch.setattr(paper, "KNOWN_SCALES", {})
    solved = load_study("paper")
    for a, b in zip(known.runs, solved.runs):
        assert np.array_equal(a.problem.goals, b.problem.goals)
        assert np.array_equal(a.problem.starts, b.problem.starts)
    monkeypatch.undo()
    hits = []
    orig = paper._scale_key
    monkeypatch.setattr(paper, "_scale_key", lambda *a: hits.append(orig(*a) in paper.KNOWN_SCALES) or orig(*a))
    load_study("paper")
    assert hits and all(hits), "a paper goal misses KNOWN_SCALES: refresh it (see its comment)"


def test_a_bad_grid_value_is_named_by_the_option_or_file_it_came_from(tmp_path):
    from pipeline.errors import InputError
    from pipeline.model.sweep import load_sweep, parse_grid_option

    with pytest.raises(InputError, match=r"^--grid k3: expected a float, got 'a'$"):
        parse_grid_option("k3=16,a")
    with pytest.raises(InputError, match=r"^--grid kk: unknown parameter"):
        parse_grid_option("kk=1")
    f = tmp_path / "bad.yaml"
    f.write_text("study: paper\ngrid:\n  k3: [16, x]\n")
    with pytest.raises(InputError, match=r"^bad.yaml: grid k3: expected a float, got 'x'$"):
        load_sweep(f)
    f.write_text("study: paper\ngrid:\n  k3: [16]\nset:\n  k1: y\n")
    with pytest.raises(InputError, match=r"^bad.yaml: set k1: expected a float"):
        load_sweep(f)


def test_the_warm_up_compiles_what_the_studys_policies_call():
    """The kernels numba compiles for a study's methods and policies are compiled by the
    warm-up, before any run is timed: a run afterwards adds no signature to any engine kernel
    (a new one is a compile, up to a minute on a fresh checkout, inside the run's compute_s)."""
    from pipeline.engine import kernels
    from pipeline.solve import solve

    def signatures() -> dict[str, int]:
        return {n: len(getattr(kernels, n).signatures) for n in dir(kernels)
                if hasattr(getattr(kernels, n), "signatures")}

    runs = [r for policy in ("routed", "sequenced", "annealed")
            for r in load_study("hard", {"policy": policy}).runs[:1]]
    warm_up(runs)
    before = signatures()
    for spec in runs:
        solve(spec.problem, dataclasses.replace(spec.params, switch_budget=6))
    assert signatures() == before


def test_a_sweeps_fixed_overrides_hold_at_every_point_and_its_labels_are_unique():
    """--set is "a fixed override for every point": a grid policy's preset must not undo it."""
    from pipeline.errors import InputError
    from pipeline.model.sweep import sweep_study

    st = sweep_study("smoke", {"policy": ["corrected", "sequenced"]}, 1, {"switch_budget": 50})
    assert {r.params.policy for r in st.runs} == {"corrected", "sequenced"}
    assert {r.params.switch_budget for r in st.runs} == {50}
    seq = next(r.params for r in st.runs if r.params.policy == "sequenced")
    assert seq.k3 == load_study("smoke").params.replace(policy="sequenced").k3  # the rest of its preset holds
    with pytest.raises(InputError, match=r"^--set k3 and --grid k3: give it in one of them$"):
        sweep_study("smoke", {"k3": [16.0, 24.0]}, 1, {"k3": 32.0})
    with pytest.raises(InputError, match=r"^--grid k3: 24.0000001 and 24.0000002 would share the point label k3=24"):
        sweep_study("smoke", {"k3": [24.0000001, 24.0000002]}, 1)


def test_a_two_part_packing_is_placed_and_an_unreachable_beta_is_an_error():
    """With two radii the rows packing divided by zero, and the scale search then looped forever."""
    from pipeline.errors import InputError
    from pipeline.model.paper import base_packing, scaled_goal
    from pipeline.model.problem import log10_beta

    radii = np.array([2.5, 3.0])
    base = base_packing(radii)
    assert np.isfinite(base).all() and np.linalg.norm(base[0] - base[1]) == pytest.approx(5.5)
    goal = scaled_goal(base, radii, 3.0, np.array([40.0, 40.0]))
    assert log10_beta(goal, radii) == pytest.approx(3.0)
    with pytest.raises(InputError, match="out of reach"):
        scaled_goal(base, radii, 999.0, np.array([40.0, 40.0]))


def test_two_grid_points_that_set_makes_the_same_are_refused():
    """``--grid policy=corrected,annealed --set k3_anneal=1`` ran the same scheme twice under two labels."""
    from pipeline.errors import InputError
    from pipeline.model.sweep import sweep_study

    with pytest.raises(InputError, match="the points policy=corrected and policy=annealed run with the same"):
        sweep_study("smoke", {"policy": ["corrected", "annealed"]}, overrides={"k3_anneal": 1.0})
    assert len(sweep_study("smoke", {"policy": ["corrected", "annealed"]}).runs) == 2 * 6


@pytest.mark.parametrize("generate", ["n_parts: [4, 4], density: [0.35]", "n_parts: [4], density: [0.351, 0.35]"])
def test_a_study_naming_two_runs_alike_is_refused_before_anything_is_written(tmp_path, generate):
    """``n_parts: [4, 4]`` (or two densities one label rounds alike) made two runs of one id:
    the command exited 0 with two rows under it and one states table written over the other."""
    from pipeline.errors import InputError

    f = tmp_path / "twice.yaml"
    f.write_text(f"name: twice\ngenerate: {{{generate}, instances: 1, seed: 1}}\n")
    with pytest.raises(InputError, match="two runs are named n04-d0.35-00"):
        run_study(load_study(str(f)), Outputs(tmp_path / "out", states=False, record=False))
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------- what the code fingerprint covers


def _pipeline_imports(path) -> set[str]:
    """The pipeline modules a source file imports anywhere (module level or inside functions)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        for name in names:
            if name.split(".")[0] == "pipeline":
                rel = Path(*name.split("."))
                if (root / rel).with_suffix(".py").is_file():
                    out.add(str(rel.with_suffix(".py")))
    return out


def test_code_fingerprint_covers_every_module_that_computes_a_run_or_its_rows():
    """Finished runs are reused under the same code fingerprint: a module that computes results but
    is left out of it would let a study mix runs of old and new code. What the hashed modules import
    must be hashed too, but for the modules that build studies (their output, every run's problem,
    parameters, seed and layout, is in the study's resolved form) and the error and file helpers."""
    from pathlib import Path

    from pipeline.model.study import RESULT_CODE, result_code_files

    root = Path(__file__).resolve().parents[1]
    hashed = {str(f.relative_to(root)) for f in result_code_files()}
    assert {"pipeline/engine/kernels.py", "pipeline/baseline/planner.py", "pipeline/solve.py",
            "pipeline/sinks/tables.py", "pipeline/trajectory.py"} <= hashed
    assert len(hashed) >= len(RESULT_CODE) and "pipeline/model/study.py" not in hashed
    builds_studies = {"pipeline/model/study.py", "pipeline/model/sweep.py", "pipeline/model/paper.py",
                      "pipeline/errors.py", "pipeline/io.py"}
    missing = {f"{name} (imported by {f})" for f in sorted(hashed) for name in _pipeline_imports(root / f)
               if name not in hashed | builds_studies}
    assert not missing, f"not in RESULT_CODE: {sorted(missing)}"


def test_the_resolved_study_holds_every_field_of_a_run():
    """The fingerprint leaves the study-building code out because the resolved study holds all it
    decides: a RunSpec field missing from it could change unseen."""
    from pipeline.model.study import RunSpec

    st = load_study("smoke")
    run = st.resolved()["runs"][0]
    fields = {f.name for f in dataclasses.fields(RunSpec)} - {"study"}  # the study's name: resolved["name"]
    assert fields <= set(run), fields - set(run)
    assert st.resolved()["name"] == st.name
