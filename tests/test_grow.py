"""A study directory grows: a larger selection of the same study, or a sweep with more points,
takes over a smaller one's directory and its finished runs, and ends with the tables a fresh
run of the larger study gives."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.run.checkpoints import checkpointed

from .test_study import read_all

runner = CliRunner()
SIM = ["simulate", "--study", "smoke", "--no-record", "-q", "-j", "1"]


def invoke(*args: str):
    r = runner.invoke(app, list(args))
    return r


def test_a_larger_selection_takes_the_smaller_ones_runs_over(tmp_path, warm):
    d, fresh = tmp_path / "grown", tmp_path / "fresh"
    assert invoke(*SIM, "--goal", "a", "--starts", "2", "--out", str(d)).exit_code == 0
    assert len(checkpointed(d)) == 2
    r = invoke(*SIM, "--goal", "a", "--out", str(d))  # 3 starts: one more run
    assert r.exit_code == 0, r.output
    assert len(checkpointed(d)) == 3  # the two finished runs were not simulated again
    r = invoke(*SIM, "--out", str(d))  # both goals, in a chain of three studies
    assert r.exit_code == 0, r.output
    assert len(checkpointed(d)) == 6
    meta = json.loads((d / "study.json").read_text())
    assert len(meta["includes"]) == 2 and len(meta["runs"]) == 6
    r = invoke(*SIM, "--out", str(d))  # the same study again: everything reused, the older runs too
    assert r.exit_code == 0, r.output
    assert len(checkpointed(d)) == 6
    assert invoke(*SIM, "--out", str(fresh)).exit_code == 0
    got, want = read_all(d), read_all(fresh)
    assert got.keys() == want.keys() and len(got) == 3 + 6
    for k in got:
        assert got[k] == want[k], k


def test_a_sweep_with_more_points_reuses_the_points_it_had(tmp_path, warm):
    d, fresh = tmp_path / "grown", tmp_path / "fresh"
    base = ["sweep", "--study", "smoke", "-q", "-j", "1"]
    assert invoke(*base, "--grid", "k3=16,24", "--out", str(d)).exit_code == 0
    r = invoke(*base, "--grid", "k3=16,24,32", "--out", str(d))
    assert r.exit_code == 0, r.output
    assert len(checkpointed(d)) == 18  # 12 runs reused, 6 simulated
    assert invoke(*base, "--grid", "k3=16,24,32", "--out", str(fresh)).exit_code == 0
    got, want = read_all(d), read_all(fresh)
    assert got.keys() == want.keys()
    for k in got:
        assert got[k] == want[k], k


def test_a_smaller_or_changed_study_is_still_refused(tmp_path, warm):
    d = tmp_path / "study"
    assert invoke(*SIM, "--goal", "a", "--out", str(d)).exit_code == 0
    before = (d / "study.json").read_bytes(), (d / "runs.parquet").read_bytes()
    for args, why in ((["--goal", "a", "--starts", "2"], "its run a-02 is not in this study"),  # fewer runs
                      (["--set", "k3=32"], "its run a-00 differs in this study: k3=32.0 (was "),  # other parameters
                      (["--goal", "f"], "its run a-00 is not in this study")):  # no run in common
        r = invoke(*SIM, *args, "--out", str(d))
        assert r.exit_code == 2 and "does not hold all of its runs unchanged" in r.output, r.output
        assert why in " ".join(r.output.split()), r.output
    assert ((d / "study.json").read_bytes(), (d / "runs.parquet").read_bytes()) == before
    assert len(checkpointed(d)) == 3


def test_a_sweep_whose_points_move_is_refused_with_the_reason(tmp_path, warm):
    d = tmp_path / "sweep"
    base = ["sweep", "--study", "smoke", "-q", "-j", "1", "--starts", "1", "--out", str(d)]
    assert invoke(*base, "--grid", "k3=16,24").exit_code == 0
    r = invoke(*base, "--grid", "k3=8,16,24")  # a value before the old ones: every point's index moves
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "its run p0-a-00 differs in this study: point k3=8 (was k3=16)" in said, said
    assert "run ids number its grid points" in said
    assert len(checkpointed(d)) == 4  # 2 goals x 1 start x 2 points, none lost


def test_a_sweep_whose_ids_gain_a_digit_is_refused_with_the_reason(tmp_path, warm):
    d = tmp_path / "sweep"
    base = ["sweep", "--study", "smoke", "-q", "-j", "1", "--starts", "1", "--out", str(d)]
    assert invoke(*base, "--grid", "k3=" + ",".join(str(v) for v in range(16, 26))).exit_code == 0  # p0..p9
    r = invoke(*base, "--grid", "k3=" + ",".join(str(v) for v in range(16, 27)))  # p00..p10
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "its run p0-a-00 is not in this study; a sweep's run ids" in said, said
    assert "with as many digits in k" in said and "never shrinks" not in said


def test_an_unfinished_study_directory_says_so(tmp_path):
    d = tmp_path / "cut"
    (d / ".checkpoints").mkdir(parents=True)
    for args in (["analyse", str(d)], ["log", str(d)]):
        r = invoke(*args)
        said = " ".join(r.output.split())
        assert r.exit_code == 2 and "its study has not finished" in said, said


def test_more_starts_than_the_study_has_take_them_all_and_say_so(tmp_path, warm):
    """`simulate --starts N` selects (the DVC pipeline's --starts 25 runs any study); beyond the
    study's starts it said nothing, as if it had run N."""
    d = tmp_path / "s"
    r = invoke(*SIM, "--goal", "a", "--starts", "5", "--out", str(d))
    said = " ".join(r.output.split())
    assert r.exit_code == 0 and "study smoke has 3 starting configurations a goal; --starts 5 takes all" in said, said
    assert "sweep --starts 5" in said
    assert len(checkpointed(d)) == 3


def test_sweep_starts_on_a_study_of_random_instances_takes_its_first_ones(tmp_path, warm):
    """`sweep --starts N` refused every N on the generated and hard studies (they have no random
    starts to draw); it now takes the first N instances a cell, as `simulate --starts` does."""
    gen = tmp_path / "gen.yaml"
    gen.write_text("name: gen\ngenerate: {n_parts: [3], density: [0.25, 0.35], instances: 3, seed: 5}\n")
    d = tmp_path / "s"
    base = ["sweep", "--study", str(gen), "--grid", "k3=16,24", "-q", "-j", "1", "--out", str(d)]
    r = invoke(*base, "--starts", "2")
    assert r.exit_code == 0, r.output
    assert sorted(checkpointed(d)) == sorted(f"p{p}-n03-d0.{d_}-0{i}" for p in (0, 1) for d_ in (25, 35)
                                             for i in (0, 1))
    r = invoke(*base, "--starts", "4")
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "has 3 instances a cell and no random starts to draw more of" in said, said


def test_tables_that_change_take_the_stale_analysis_with_them(tmp_path, warm):
    """`--fresh` (or a study that grows) rewrote the tables but kept analysis/: its metrics said
    6/6 assembled over a runs table of 0/6. The analysis goes, with a note; a resume that
    simulates nothing keeps it."""
    d = tmp_path / "s"
    assert invoke(*SIM, "--goal", "a", "--out", str(d)).exit_code == 0
    assert invoke("analyse", str(d), "-q").exit_code == 0
    assert (d / "analysis" / "metrics.json").exists()
    assert invoke(*SIM, "--goal", "a", "--out", str(d)).exit_code == 0  # nothing new: kept
    assert (d / "analysis" / "metrics.json").exists()
    r = invoke(*SIM, "--out", str(d))  # every goal: the tables grow
    said = " ".join(r.output.split())
    assert r.exit_code == 0 and f"note: removed {d / 'analysis'}" in said, said
    assert not (d / "analysis").exists()
    assert invoke("analyse", str(d), "-q").exit_code == 0
    r = invoke(*SIM, "--fresh", "--set", "switch_budget=40", "--out", str(d))
    assert r.exit_code == 0 and not (d / "analysis").exists()
