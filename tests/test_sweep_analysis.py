"""Sweeps end to end: the combined tables, the grouping statistics and the two notebooks
(sensitivity, policies) on tiny sweeps."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.analysis import groups
from pipeline.cli import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory, warm):
    d = tmp_path_factory.mktemp("sweeps")
    r = runner.invoke(app, ["sweep", "--study", "smoke", "--grid", "k3=20,24", "--grid", "k1=16,32", "--seeds", "1",
                            "--out", str(d / "grid"), "-q", "--jobs", "1"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["sweep", "--study", "smoke", "--grid", "policy=corrected,annealed,round-robin",
                            "--seeds", "2", "--out", str(d / "policies"), "-q", "--jobs", "1"])
    assert r.exit_code == 0, r.output
    return d


def test_sweep_tables_carry_their_parameters(sweeps):
    runs = pd.read_parquet(sweeps / "grid" / "runs.parquet")
    assert len(runs) == 2 * 2 * 2 and runs["run_id"].is_unique
    assert set(zip(runs["k1"], runs["k3"])) == {(16.0, 20.0), (16.0, 24.0), (32.0, 20.0), (32.0, 24.0)}
    assert groups.swept_parameters(runs) == ["k1", "k3"]
    pol = pd.read_parquet(sweeps / "policies" / "runs.parquet")
    assert set(pol["policy"]) == {"corrected", "annealed", "round-robin"}
    assert (pol.loc[pol["policy"] == "annealed", "k3_anneal"] == 2.0).all()
    assert (pol.loc[pol["policy"] == "round-robin", "next_part"] == "round-robin").all()


def test_a_sweep_resumes(sweeps):
    before = (sweeps / "grid" / "runs.parquet").read_bytes()
    r = runner.invoke(app, ["sweep", "--study", "smoke", "--grid", "k3=20,24", "--grid", "k1=16,32", "--seeds", "1",
                            "--out", str(sweeps / "grid"), "--jobs", "1"])
    assert r.exit_code == 0, r.output
    assert "0 simulated, 8 reused" in r.stdout
    assert (sweeps / "grid" / "runs.parquet").read_bytes() == before


def test_grouping_recomputes_from_the_table(sweeps):
    runs = pd.read_parquet(sweeps / "grid" / "runs.parquet")
    t = groups.by_group(runs, "k3").set_index("k3")
    for k3, g in runs.groupby("k3"):
        assert t.loc[k3, "runs"] == len(g)
        assert t.loc[k3, "success_rate"] == pytest.approx(g["success"].mean())
        assert t.loc[k3, "rpl_mean"] == pytest.approx(g["rpl"].mean())
        assert t.loc[k3, "success_lo"] <= t.loc[k3, "success_rate"] <= t.loc[k3, "success_hi"]


def test_winners_are_computed():
    table = pd.DataFrame({"policy": ["ref", "a", "b"], "runs": [10, 10, 10], "success_rate": [0.9, 0.9, 0.8],
                          "switches_mean": [40.0, 30.0, 10.0], "rpl_mean": [20.0, 19.0, 5.0]})
    vs = groups.versus(table, "policy", "ref")
    lines = groups.winners(vs, "policy", "ref")
    assert any(line.startswith("a beats ref on switches by 25%") for line in lines)
    assert not any(line.startswith("b beats") for line in lines)  # b's success rate is lower
    vs2 = groups.versus(table[table["policy"] != "a"], "policy", "ref")
    assert groups.winners(vs2, "policy", "ref")[0].startswith("No group beats ref on switches")


def run_notebook(name, monkeypatch, tmp_path, **env):
    for k, v in env.items():
        monkeypatch.setenv(f"DISK_ASSEMBLY_{k.upper()}", str(v))
    monkeypatch.setenv("DISK_ASSEMBLY_FIGURES_DIR", str(tmp_path / "figs"))
    monkeypatch.setenv("DISK_ASSEMBLY_RESULTS_DIR", str(tmp_path / "results"))
    return runpy.run_path(str(ROOT / "analysis" / name), run_name="__main__")


def nonblank(png: Path) -> bool:
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    return png.stat().st_size > 5000 and np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 20


def test_sensitivity_notebook(sweeps, monkeypatch, tmp_path):
    ns = run_notebook("sensitivity.py", monkeypatch, tmp_path, sweep_dir=sweeps / "grid")
    assert ns["swept"] == ["k1", "k3"]
    assert len(ns["grid"]) == 4
    assert nonblank(tmp_path / "figs" / "sensitivity.png")


def test_policies_notebook(sweeps, monkeypatch, tmp_path):
    ns = run_notebook("policies.py", monkeypatch, tmp_path, paper_dir=sweeps / "policies",
                      generated_dir=tmp_path / "absent")
    paper = ns["paper"].set_index("policy")
    runs = pd.read_parquet(sweeps / "policies" / "runs.parquet")
    for pol, g in runs.groupby("policy"):
        assert paper.loc[pol, "switches_mean"] == pytest.approx(g["switches"].mean())
    assert nonblank(tmp_path / "figs" / "policies_paper.png")
    report = (tmp_path / "results" / "policies.md").read_text()
    assert "| annealed" in report and ns["statements"]
    assert all(s in report for s in ns["statements"])


def test_most_different_instances_for_compare():
    import pandas as pd

    from pipeline.analysis.instances import instance_of, most_different

    runs = pd.DataFrame({"run_id": ["p0-a-00", "p1-a-00", "p0-a-01", "p1-a-01"],
                         "policy": ["corrected", "annealed"] * 2, "switches": [30, 20, 40, 10]})
    assert instance_of("p12-f-07") == "f-07" and instance_of("f-07") == "f-07"
    top = most_different(runs)
    assert top["instance"].tolist()[:2] == ["a-01", "a-00"] and top["spread"].tolist()[:2] == [30, 10]
    assert most_different(runs.assign(policy="corrected")).empty


def test_analyse_points_a_sweep_without_states_at_a_new_simulation(sweeps, tmp_path):
    """The sweep kept no states, so `compare` (which needs recordings) needs the sweep again."""
    r = runner.invoke(app, ["analyse", str(sweeps / "policies"), "--print-only"], terminal_width=400)
    assert r.exit_code == 0, r.output
    assert "by grid point (3; the goals' rows above pool them" in r.stdout
    hints = [line for line in r.stdout.splitlines() if line.startswith("policies differ most on")]
    assert hints and all("--states --record" in h and "disk-assembly log" not in h for h in hints)


def test_analyse_breaks_a_sweep_down_by_grid_point(sweeps, tmp_path, monkeypatch):
    """Its goals' rows pool the grid points, which alone hid what the sweep varied."""
    import pipeline.cli.analyse as cli_analyse
    from pipeline.analysis.report import grid_keys

    out = tmp_path / "analysis"
    monkeypatch.setattr(cli_analyse, "FAILURES_SHOWN", 1)
    r = runner.invoke(app, ["analyse", str(sweeps / "grid"), "--out", str(out)], terminal_width=200)
    assert r.exit_code == 0, r.output
    runs = pd.read_parquet(sweeps / "grid" / "runs.parquet")
    points = pd.read_csv(out / "points.csv")
    assert points["point"].tolist() == list(dict.fromkeys(runs["point"]))  # in the sweep's order
    for _, p in points.iterrows():
        g = runs[runs["point"] == p["point"]]
        assert p["runs"] == len(g) and p["assembled"] == g["success"].sum()
        assert p["switches_mean"] == pytest.approx(g["switches"].mean())
        assert (p["k1"], p["k3"]) == (g["k1"].iloc[0], g["k3"].iloc[0])  # the grid keys as columns
    assert set(grid_keys(runs["point"])) == {"k1", "k3"}
    assert (out / "figures" / "sensitivity.png").stat().st_size > 10_000
    assert "by grid point (4;" in r.stdout and all(f"{label} " in r.stdout for label in points["point"])
    failures = pd.read_csv(out / "failures.csv")
    assert len(failures) >= 2  # smoke's goal f at these gains: a test of the cap below needs two
    assert r.stdout.count("not assembled: p") == 1
    assert f"... and {len(failures) - 1} more not assembled: all {len(failures)} in {out / 'failures.csv'}" in r.stdout
    plain = tmp_path / "plain"
    r = runner.invoke(app, ["analyse", str(sweeps / "grid"), "--out", str(plain), "--no-figures", "-q"])
    assert r.exit_code == 0 and (plain / "points.csv").exists()  # -q writes it too
    r = runner.invoke(app, ["analyse", str(sweeps / "grid"), "--print-only", "-q"])
    assert r.exit_code == 2 and "nothing would be written or printed" in r.stderr


def test_the_breakdown_groups_by_the_grid_values_not_the_derived_labels(sweeps, tmp_path):
    """``--grid policy=printed,planner --set next_part=farthest`` labels a run by the policy its
    parameters are (``custom`` for printed+farthest); the figure grouped by that column and
    pooled grid points. The point's own values are what a sweep varied."""
    from pipeline.analysis.report import with_grid_values

    runs = pd.DataFrame({"point": ["policy=printed,k3=16", "policy=planner,k3=16", "policy=printed,k3=32"],
                         "policy": ["custom", "custom", "custom"], "k3": [16.0, 16.0, 32.0]})
    g = with_grid_values(runs)
    assert g["policy"].tolist() == ["printed", "planner", "printed"] and g["k3"].tolist() == [16.0, 16.0, 32.0]
    assert runs["policy"].tolist() == ["custom"] * 3  # the table itself is left as it is
    # an analysis of a study that is no sweep removes a sweep's breakdown left in its --out
    out = tmp_path / "a"
    assert runner.invoke(app, ["analyse", str(sweeps / "grid"), "--out", str(out), "-q"]).exit_code == 0
    assert (out / "points.csv").exists() and (out / "figures" / "sensitivity.png").exists()
    one = tmp_path / "one"
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--starts", "1", "--no-record", "--no-states", "-q",
                            "-j", "1", "--out", str(one)])
    assert r.exit_code == 0, r.output
    assert runner.invoke(app, ["analyse", str(one), "--out", str(out), "-q"]).exit_code == 0
    assert not (out / "points.csv").exists() and not (out / "figures" / "sensitivity.png").exists()


def test_a_sweeps_starts_are_the_studys_first_ones():
    """--starts (as on simulate) and --seeds are one option: the first N configurations of the study's."""
    import numpy as np

    from pipeline.model.study import load_study
    from pipeline.model.sweep import sweep_study

    study = {r.run_id: r.problem.starts for r in load_study("smoke").runs}
    for n in (2, 5):
        runs = sweep_study("smoke", {"k3": [24.0]}, seeds=n).runs
        assert len(runs) == 2 * n
        assert all(np.array_equal(study[r.run_id.split("-", 1)[1]], r.problem.starts)
                   for r in runs if r.run_id.split("-", 1)[1] in study)
    r = runner.invoke(app, ["sweep", "--help"], terminal_width=200)
    assert "--starts" in r.output and "--seeds" in r.output


# ----------------------------------------------------------------- sweep files and options as a user writes them


def _one_line(r) -> str:
    assert r.exit_code == 2, r.output
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.output, r.stderr
    return r.stderr


def test_a_grid_too_large_to_hold_is_refused_at_once(tmp_path):
    """A 1000 x 1000 grid on smoke (6 M runs) was accepted and grew to gigabytes before any run."""
    big = ",".join(str(v) for v in range(1, 1001))
    r = runner.invoke(app, ["sweep", "--study", "smoke", "--grid", f"k3={big}", "--grid", f"k1={big}",
                            "--out", str(tmp_path / "o")])
    msg = _one_line(r)
    assert "1,000,000 points x 6 runs = 6,000,000 runs" in msg and "split the grid" in msg
    assert not (tmp_path / "o").exists()


def test_a_sweep_files_study_is_found_beside_it_from_any_directory(tmp_path, monkeypatch):
    import shutil

    from pipeline.model.study import load_study
    from pipeline.model.sweep import load_sweep

    d = tmp_path / "mine"
    d.mkdir()
    shutil.copy(Path(__file__).resolve().parents[1] / "pipeline" / "studies" / "smoke.yaml", d / "mystudy.yaml")
    (d / "own.yaml").write_text("study: mystudy.yaml\ngrid: {k3: [20, 24]}\n")
    monkeypatch.chdir(tmp_path)  # not the sweep file's directory
    st = load_sweep(d / "own.yaml")
    assert len(st.runs) == 2 * len(load_study("smoke").runs) == 12
    (d / "lost.yaml").write_text("study: nowhere.yaml\ngrid: {k3: [20, 24]}\n")
    msg = _one_line(runner.invoke(app, ["sweep", "--file", str(d / "lost.yaml"), "--out", str(tmp_path / "o")]))
    assert "nowhere.yaml" in msg and str(d / "nowhere.yaml") in msg


@pytest.mark.parametrize("body", ['grid: {k3: ["16", "24"]}', 'grid: {k3: [16, 24]}\nset: {k1: "32"}'])
def test_a_quoted_number_in_a_sweep_file_is_refused_as_in_a_study_file(tmp_path, body):
    path = tmp_path / "q.yaml"
    path.write_text(f"study: smoke\n{body}\n")
    msg = _one_line(runner.invoke(app, ["sweep", "--file", str(path), "--out", str(tmp_path / "o")]))
    assert "expected a number, got the string" in msg


def test_set_twice_is_refused_and_a_whole_float_is_an_int():
    from pipeline.cli.common import overrides
    from pipeline.errors import InputError
    from pipeline.model.params import parse_override

    with pytest.raises(InputError, match=r"--set k3: given twice \(24.0 and 32.0\)"):
        overrides(["k3=24", "k3=32"])
    assert overrides(["k3=24", "k3=24.0"]) == {"k3": 24.0}  # the same value twice: no conflict
    assert parse_override("max_steps=1e6") == ("max_steps", 1_000_000)
    for bad in ("max_steps=1.5", "max_steps=1e400", "max_steps=x"):
        with pytest.raises(InputError, match="expected an int"):
            parse_override(bad)
