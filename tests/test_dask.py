"""Sweeps on a real Dask cluster on 127.0.0.1: same tables as the local executor, and a
worker killed mid-sweep costs nothing but a retry."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("distributed")

from .test_study import read_all  # noqa: E402

DASK = str(Path(sys.executable).parent / "dask")
SMALL = ["sweep", "--study", "smoke", "--grid", "k3=20,24", "--seeds", "2", "--states", "-q"]
BIG = ["sweep", "--study", "paper", "--grid", "k3=20,24,28,32,36", "--seeds", "5", "-q"]


def cli(args, **kw):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, **kw)


@pytest.fixture
def cluster(tmp_path):
    """A scheduler and two single-threaded worker processes (no nanny: a killed worker stays dead)."""
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.time()
        while not sched_file.exists() and time.time() - t0 < 60:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        workers = [subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                     "--no-nanny", "--no-dashboard"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(2)]
        procs += workers
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in procs[::-1]:
            p.kill()
            p.wait()


def test_dask_sweep_equals_local(tmp_path, cluster):
    address, _ = cluster
    local = cli([*SMALL, "--out", str(tmp_path / "local")])
    assert local.returncode == 0, local.stderr
    remote = cli([*SMALL, "--out", str(tmp_path / "dask"), "--executor", "dask", "--scheduler", address])
    assert remote.returncode == 0, remote.stderr
    a, b = read_all(tmp_path / "local"), read_all(tmp_path / "dask")
    assert a.keys() == b.keys() and len(a) == 3 + 8  # runs, bodies, events + 8 states files
    for k in a:
        assert a[k] == b[k], k
    runs = pd.read_parquet(tmp_path / "dask" / "runs.parquet")
    assert sorted(runs["point"].unique()) == ["k3=20", "k3=24"]
    assert set(runs["k3"]) == {20.0, 24.0}


def test_a_killed_worker_loses_only_its_run(tmp_path, cluster):
    address, workers = cluster
    out = tmp_path / "dask"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *BIG, "--out", str(out), "--executor", "dask",
                             "--scheduler", address], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    t0 = time.time()
    while time.time() - t0 < 120:
        d = out / ".checkpoints"
        if d.exists() and len(list(d.glob("*.json"))) >= 10:
            break
        time.sleep(0.01)
    workers[0].send_signal(signal.SIGKILL)
    workers[0].wait()
    done_at_kill = len(list((out / ".checkpoints").glob("*.json")))
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr.decode()
    assert done_at_kill < 150, "the sweep finished before the worker was killed"
    runs = pd.read_parquet(out / "runs.parquet")
    assert len(runs) == 150 and runs["run_id"].is_unique
    ref = cli([*BIG, "--out", str(tmp_path / "local")])
    assert ref.returncode == 0, ref.stderr
    pd.testing.assert_frame_equal(runs, pd.read_parquet(tmp_path / "local" / "runs.parquet"))
