"""The README's experiment round trip leaves every recording consistent with its tables.

In a scratch repository (as tests/test_dvc.py): `dvc repro log`, commit, `dvc exp run log -S
simulate.k3=48`, then back with `git checkout -- . && dvc repro log`. DVC restores the
simulate stage's tables from its run cache; the log stage's manifest (recordings.txt) carries
the digests of the tables each recording was built from, so it no longer matches dvc.lock, and
the stage (persistent output: never restored from the run cache) rebuilds the recordings.
Every recording must then match its states table, by digest and by content.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader

from pipeline.sinks import logstage
from tests.test_dvc import DVC, STUDY, repo, sh  # noqa: F401 - repo is a fixture

pytestmark = [pytest.mark.slow]


def robot_xy(path):
    t = RrdReader(path).stream().collect().reader(index="step", contents="/world/robot").to_arrow_table()
    t = t.sort_by("step")
    arr = t.column("/world/robot:Points2D:positions").combine_chunks()
    return t.column("step").to_numpy(), arr.flatten().flatten().to_numpy().reshape(len(t), 2)


def test_experiment_round_trip_leaves_recordings_matching_tables(repo):  # noqa: F811
    d = repo / "runs" / STUDY
    sh(DVC, "repro", "log", cwd=repo)
    sh("git", "add", "-A", cwd=repo)
    sh("git", "commit", "-qm", "repro", cwd=repo)
    committed = (d / "recordings.txt").read_text()
    assert len(committed.splitlines()) == 6 and "states=None" not in committed

    sh(DVC, "exp", "run", "log", "-S", "simulate.k3=48", cwd=repo)
    experiment = (d / "recordings.txt").read_text()
    assert experiment != committed  # other tables, other digests: the manifest tells them apart
    assert [ln.split()[0] for ln in experiment.splitlines()] == [ln.split()[0] for ln in committed.splitlines()]

    sh("git", "checkout", "--", ".", cwd=repo)
    r = sh(DVC, "repro", "log", cwd=repo)
    assert "Running stage 'log'" in r.stdout, r.stdout  # rebuilt, not restored or skipped
    assert (d / "recordings.txt").read_text() == committed
    for task in logstage.plan_log(d):
        assert logstage.staleness(task.path, task) is None, task.run_id
        logstage.check_fresh(task.path)
        states = pd.read_parquet(task.states_path)
        steps, xy = robot_xy(task.path)
        assert steps.tolist() == states["step"].tolist(), task.run_id
        np.testing.assert_allclose(xy, states[["robot_x", "robot_y"]].to_numpy(), atol=1e-4)
    assert sh(DVC, "status", "log", cwd=repo).stdout.strip().endswith("up to date.")
