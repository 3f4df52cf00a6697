"""The console script leaves without the interpreter's teardown: nothing it prints or writes may be
lost on the way, and exit statuses stay what each command decided."""

from __future__ import annotations

import subprocess
import sys


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True)


def test_piped_output_arrives_whole_and_status_is_kept(tmp_path):
    from pipeline.model.policies import POLICIES

    r = cli("policies")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())  # rich wraps long lines
    assert all(f"{name}:" in text for name in POLICIES)
    last = list(POLICIES.values())[-1]
    assert text.endswith(" ".join(last.summary.split())[-30:])  # the very end arrived
    bad = cli("simulate", "--study", "nope", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and bad.stderr.startswith("error: --study nope")
    assert cli("--help").returncode == 0


def test_a_study_written_by_the_console_script_is_whole(tmp_path):
    out = tmp_path / "s"
    r = cli("simulate", "--study", "smoke", "--out", str(out), "--no-record", "-q")
    assert r.returncode == 0, r.stderr
    import pandas as pd

    runs = pd.read_parquet(out / "runs.parquet")
    assert len(runs) == len(list((out / "states").glob("*.parquet"))) > 0
    assert not [p for p in out.rglob("*.tmp")]


def test_a_path_the_file_system_refuses_is_one_line_not_a_traceback(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    for args in (["simulate", "--study", "smoke", "--run", "a-00", "--out", str(afile)],
                 ["simulate", "--study", "smoke", "--run", "a-00", "--out", str(afile / "sub")],
                 ["analyse", str(afile / "nope"), "--out", str(afile)]):
        r = cli(*args)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), (args, r.stderr)
        assert "Traceback" not in r.stderr
    assert "--out names a directory" in cli("simulate", "--study", "smoke", "--run", "a-00", "--out", str(afile)).stderr
    assert afile.read_text() == "mine"


def test_options_that_would_be_ignored_are_refused(tmp_path):
    out = str(tmp_path / "x")
    problem = tmp_path / "two.yaml"
    problem.write_text("name: two\nworkspace: {xmin: 0, xmax: 80, ymin: 0, ymax: 80}\n"
                       "robot: {radius: 3, start: [5, 5]}\nparts:\n  - {radius: 4, start: [20, 20], goal: [40, 40]}\n")
    for args, said in ((["sweep", "--file", "sweeps/k-grid.yaml", "--starts", "1"], "--file and --starts"),
                       (["sweep", "--file", "sweeps/k-grid.yaml", "--set", "k2=8", "--study", "smoke"],
                        "--file and --study, --set"),
                       (["simulate", "--shared-dir"], "--shared-dir: only with --executor dask --scheduler"),
                       (["simulate", "-e", "dask", "--scheduler", "tcp://127.0.0.1:1", "-j", "2"], "--jobs: not with"),
                       (["simulate", "--batch", "3"], "--batch: only with --executor dask"),
                       (["simulate", "--problem", str(problem), "--study", "hard"], "--problem and --study"),
                       (["simulate", "--run", "a-07", "--goal", "f"], "--run a-07: a run of study paper, but not one")):
        r = cli(*args, "--out", out)
        assert r.returncode == 2 and r.stderr.startswith(f"error: {said}"), (args, r.stderr)
    assert not (tmp_path / "x").exists()


def test_with_a_shared_dir_the_workers_get_an_absolute_out(tmp_path):
    from pathlib import Path

    from pipeline.cli.common import output_directory

    rel = Path("runs/x")
    assert output_directory(rel, "dask", "tcp://h:8786", True) == Path.cwd() / "runs/x"
    assert output_directory(rel, "dask", "tcp://h:8786", False) == rel  # the client writes: as given
    assert output_directory(rel, "dask", None, False) == rel
    assert output_directory(rel, "local", None, False) == rel


def test_output_cut_off_by_its_reader_keeps_the_commands_status(tmp_path):
    """`simulate ... | head -1` exited 1 (rich's broken-pipe exit) after every table was written."""
    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--no-record",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.readline()
    proc.stdout.close()  # as `head -1` does after its line
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert (out / "runs.parquet").exists()
