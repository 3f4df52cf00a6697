"""Sweeps on a real Dask cluster on 127.0.0.1: same tables as the local executor, and a
worker killed mid-sweep costs nothing but a retry."""

from __future__ import annotations

import contextlib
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

from pipeline.run.checkpoints import checkpointed  # noqa: E402

from .test_study import read_all  # noqa: E402

DASK = str(Path(sys.executable).parent / "dask")
SMALL = ["sweep", "--study", "smoke", "--grid", "k3=20,24", "--seeds", "2", "--states", "-q"]
BIG = ["sweep", "--study", "paper", "--grid", "k3=20,24,28,32,36", "--seeds", "5", "-q"]


def cli(args, **kw):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, **kw)


def start_cluster(tmp_path, hide: Path | None = None):
    """A scheduler and two single-threaded worker processes (no nanny: a killed worker stays dead).

    With ``hide``, each worker runs as if on a host of its own: in a mount namespace where
    ``hide`` (the client's side of the file system) is an empty tmpfs, with a scratch directory
    and TMPDIR of its own.
    """
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.time()
        while not sched_file.exists() and time.time() - t0 < 60:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        workers = []
        for k in range(2):
            cmd = [DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny", "--no-dashboard"]
            env = dict(os.environ)
            if hide is not None:
                scratch = Path(f"/tmp/disk-assembly-host{k}-{os.getpid()}")
                scratch.mkdir(exist_ok=True)
                env["TMPDIR"] = str(scratch)
                cmd = ["unshare", "--mount", "sh", "-c", f'mount -t tmpfs tmpfs "{hide}" && exec "$@"', "sh",
                       *cmd, "--local-directory", str(scratch)]
            workers.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        procs += workers
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in procs[::-1]:
            p.kill()
            p.wait()


@pytest.fixture
def cluster(tmp_path):
    yield from start_cluster(tmp_path)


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
        if len(checkpointed(out)) >= 10:
            break
        time.sleep(0.01)
    workers[0].send_signal(signal.SIGKILL)
    workers[0].wait()
    done_at_kill = len(checkpointed(out))
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr.decode()
    assert done_at_kill < 150, "the sweep finished before the worker was killed"
    runs = pd.read_parquet(out / "runs.parquet")
    assert len(runs) == 150 and runs["run_id"].is_unique
    ref = cli([*BIG, "--out", str(tmp_path / "local")])
    assert ref.returncode == 0, ref.stderr
    pd.testing.assert_frame_equal(runs, pd.read_parquet(tmp_path / "local" / "runs.parquet"))


def test_a_batch_whose_worker_dies_reruns_only_its_unfinished_runs(tmp_path, cluster):
    from pipeline.run.executors import DaskExecutor

    address, workers = cluster
    log = tmp_path / "executions.log"

    def slow(i):  # defined here, so Dask ships it by value
        import time as _t

        with open(log, "a") as f:
            f.write(f"{i}\n")
        _t.sleep(0.1)
        return i * i

    got = []
    # every outcome is sent as soon as its run ends (the default groups 0.5 s of them, which a dead
    # worker takes with it): what remains to redo is then the run in progress alone
    executor = DaskExecutor(address, jobs=2, retries=3, batch=8, report_every_s=0.02)
    for item, result, exc in executor.run(slow, range(40)):
        assert exc is None
        got.append((item, result))
        if len(got) == 6:
            workers[0].send_signal(signal.SIGKILL)
            workers[0].wait()
    assert sorted(got) == [(i, i * i) for i in range(40)]  # every run reported once
    runs = [int(x) for x in log.read_text().split()]
    again = sorted(i for i in set(runs) if runs.count(i) > 1)
    # only what the killed worker had not reported may run again: the run in progress, and one
    # whose outcome was on its way (one batch of 8 was in its hands, and had reported some)
    assert len(runs) - 40 <= 2 and len(again) <= 2, again


def test_two_hosts_each_with_its_own_scratch_and_no_view_of_the_output(tmp_path):
    client_side = tmp_path / "client"
    client_side.mkdir()
    (tmp_path / "cluster").mkdir()
    gen = start_cluster(tmp_path / "cluster", hide=client_side)
    address, workers = next(gen)
    try:
        from distributed import Client

        (client_side / "marker").write_text("only the client sees this")
        with Client(address, timeout="30s") as c:
            seen = c.run(lambda: (os.path.exists(str(client_side / "marker")), os.environ.get("TMPDIR")))
        assert len(seen) == 2 and all(not visible for visible, _ in seen.values())
        assert len({scratch for _, scratch in seen.values()}) == 2  # a scratch directory each
        out = client_side / "dask"
        remote = cli([*SMALL, "--out", str(out), "--executor", "dask", "--scheduler", address, "--record"])
        assert remote.returncode == 0, remote.stderr
        local = cli([*SMALL, "--out", str(client_side / "local"), "--record"])
        assert local.returncode == 0, local.stderr
        a, b = read_all(client_side / "local"), read_all(out)
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == b[k], k
        assert len(list((out / "recordings").glob("*.rrd"))) == 8  # written by the client from the workers' bytes
        # no per-run files at all: the workers skip the scratch directory, the tables are the same
        bare = client_side / "bare"
        remote = cli([*SMALL[:-2], "-q", "--out", str(bare), "--executor", "dask", "--scheduler", address])
        assert remote.returncode == 0, remote.stderr
        assert not (bare / "states").exists() and not (bare / "recordings").exists()
        for name in ("runs.parquet", "bodies.parquet", "events.parquet"):
            assert (bare / name).read_bytes() == (client_side / "local" / name).read_bytes(), name
    finally:
        with contextlib.suppress(StopIteration):
            next(gen)


def test_every_worker_warms_up_before_its_first_task(cluster):
    """The executor's initializer (the kernels' warm-up for the study's policies) runs on each
    worker before it takes a task, so no run's compute_s counts a compile."""
    import functools

    from distributed import Client

    from pipeline.model.study import load_study
    from pipeline.run.executors import DaskExecutor
    from pipeline.run.runner import warm_up, warm_up_runs

    address, _ = cluster
    runs = load_study("hard", {"policy": "routed"}).runs[:3]
    key = (runs[0].params.method, runs[0].params.policy, runs[0].params.variant)
    assert len(warm_up_runs(runs)) == 1 and key[1] == "routed"

    def probe(i):  # what this worker had warmed up when the task started
        from pipeline.run import runner

        return sorted(runner.WARMED)

    ex = DaskExecutor(address, jobs=2, batch=1, initializer=functools.partial(warm_up, warm_up_runs(runs)))
    seen = [result for _, result, exc in ex.run(probe, range(6)) if exc is None]
    assert len(seen) == 6 and all(list(key) in [list(k) for k in s] for s in seen)
    with Client(address, timeout="30s") as c:
        warmed = c.run(lambda: sorted(__import__("pipeline.run.runner", fromlist=["WARMED"]).WARMED))
    assert len(warmed) == 2 and all(list(key) in [list(k) for k in w] for w in warmed.values())


def test_the_short_run_settings_name_keys_dask_has():
    """A misspelt key in pipeline/run/dask.yaml would be kept by Dask and change nothing."""
    import dask
    import distributed  # noqa: F401 - loads the distributed section's defaults

    from pipeline.run.executors import dask_settings

    settings = dask_settings()
    assert settings["distributed.worker.profile.enabled"] is False
    defaults = dask.config.merge(*dask.config.defaults)  # Dask's own, whatever DASK_CONFIG says here
    for key, value in settings.items():
        default = dask.config.get(key, config=defaults)  # raises KeyError for a key Dask does not have
        assert type(default) is type(value) and default != value, key


def test_the_local_cluster_runs_with_the_short_run_settings():
    """``--executor dask`` without a scheduler starts a cluster whose workers do not profile and
    whose scheduler probes its event loop once a second, and leaves this process's settings alone."""
    import dask

    from pipeline.run.executors import DaskExecutor

    before = dask.config.get("distributed.worker.profile.enabled")
    client, cluster = DaskExecutor(jobs=2)._client()
    try:
        callbacks = client.run(lambda dask_worker: sorted(dask_worker.periodic_callbacks))
        assert len(callbacks) == 2 and all("profile" not in cb and "tick" in cb for cb in callbacks.values())
        assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler._tick_interval) == 1.0
    finally:
        client.close()
        cluster.close()
    assert dask.config.get("distributed.worker.profile.enabled") is before


def test_the_clients_own_work_waits_for_the_workers_to_have_theirs(cluster):
    """``while_waiting`` (the command's import of the table libraries) runs once, after the
    one-run batches that measure the run time are back and while sized batches are running:
    not before the first task, and not after the last."""
    from pipeline.run.executors import DaskExecutor

    address, _ = cluster
    yielded: list[int] = []
    calls: list[int] = []

    def nap(i):
        time.sleep(0.02)
        return i

    ex = DaskExecutor(address, jobs=2, while_waiting=lambda: calls.append(len(yielded)))
    for _, result, exc in ex.run(nap, range(80)):
        assert exc is None
        yielded.append(result)
    assert sorted(yielded) == list(range(80))
    assert len(calls) == 1 and 2 * 2 <= calls[0] < 80, calls


def test_an_address_without_a_dask_scheduler_is_one_line_not_a_hang(tmp_path):
    """A server that accepts the connection and never answers Dask's handshake held the client
    forever (Client's timeout covers the TCP connect only)."""
    import socket

    from distributed import Client

    from pipeline.errors import InputError
    from pipeline.run.executors import _connect

    # each in a process of its own, as a command would: after one failed Client, distributed's
    # state can turn the next one's error into a bare AssertionError
    for bad, why in (("garbage", "missing port"), ("http://127.0.0.1:1", "unknown address scheme")):
        r = cli(["simulate", "--study", "smoke", "--run", "a-00", "-e", "dask", "--scheduler", bad, "-q",
                 "--out", str(tmp_path / "never-made")], timeout=120)
        assert r.returncode == 2 and r.stderr.startswith(f"error: --scheduler {bad}: cannot connect ("), r.stderr
        assert why in r.stderr and len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "never-made").exists()  # refused before the study directory is made
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        t0 = time.monotonic()
        with pytest.raises(InputError, match=r"no Dask scheduler answered within 6 s"):
            _connect(Client, address, timeout_s=1)
        assert time.monotonic() - t0 < 30


def test_ctrl_c_at_the_terminal_of_a_local_cluster_prints_one_message(tmp_path):
    """The local cluster's workers are in the command's process group; a Ctrl-C reached each of
    them, and each printed its tracebacks (about 65 lines) before the command's one line."""
    out = tmp_path / "dask"
    args = ["sweep", "--study", "paper", "--grid", "k3=16,20,24,28,32,36,40,44", "-q", "--executor", "dask"]
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # a terminal's job
    t0 = time.time()
    while len(checkpointed(out)) < 3 and proc.poll() is None and time.time() - t0 < 180:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C does: the whole group
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert len(checkpointed(out)) < 1200, "the sweep finished before the Ctrl-C"
    assert "Traceback" not in stderr and "WARNING" not in stderr, stderr
    assert stderr.strip().startswith("interrupted: finished runs are kept in"), stderr


def test_a_worker_that_cannot_import_the_project_is_one_line(tmp_path):
    """A worker started from another Python environment: a 283-line traceback ending in
    ModuleNotFoundError, where the user needs to hear that every worker needs the project."""
    blocker = tmp_path / "no_project.py"
    blocker.write_text("import sys\nsys.modules['pipeline'] = None  # this worker's environment lacks it\n")
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.time()
        while not sched_file.exists() and time.time() - t0 < 60:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                                       "--no-dashboard", "--preload", str(blocker)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
        r = cli(["simulate", "--study", "smoke", "--starts", "1", "-q", "--out", str(tmp_path / "o"),
                 "-e", "dask", "--scheduler", address], timeout=120)
    finally:
        for p in procs[::-1]:
            p.kill()
            p.wait()
    assert r.returncode == 2, r.stderr
    assert "a worker cannot import this project" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_scheduler_lost_mid_sweep_is_one_line_and_the_sweep_resumes(tmp_path):
    """The scheduler killed under a running sweep: a FuturesCancelledError traceback after some 200
    lines of the Dask client's own reconnecting tracebacks. The finished runs were kept all along."""
    out = tmp_path / "dask"
    gen = start_cluster(tmp_path)
    address, _ = next(gen)
    try:
        proc = subprocess.Popen([sys.executable, "-m", "pipeline", *BIG, "--out", str(out), "--executor", "dask",
                                 "--scheduler", address], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.time()
        while time.time() - t0 < 120 and len(checkpointed(out)) < 10:
            time.sleep(0.01)
        subprocess.run(["pkill", "-9", "-f", f"scheduler-file {tmp_path / 'scheduler.json'}"], check=True)
        _, stderr = proc.communicate(timeout=300)
        kept = len(checkpointed(out))
    finally:
        gen.close()
    assert proc.returncode == 1, stderr
    assert "lost the Dask scheduler" in stderr and "run the same command again" in stderr, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) <= 3, stderr
    assert 10 <= kept < 150
    (tmp_path / "scheduler.json").unlink()
    gen = start_cluster(tmp_path)
    address, _ = next(gen)
    try:
        again = cli([*BIG, "--out", str(out), "--executor", "dask", "--scheduler", address], timeout=300)
    finally:
        gen.close()
    assert again.returncode == 0, again.stderr
    runs = pd.read_parquet(out / "runs.parquet")
    assert len(runs) == 150 and runs["run_id"].is_unique


def test_sigterm_ends_a_command_waiting_on_a_worker_that_failed_to_start(tmp_path):
    """A worker that joins after a study registered the warm-up and cannot import the project
    fails its setup, but the scheduler keeps it for minutes; the next command's registration
    waited on it with SIGTERM and Ctrl-C noted and never raised (ten minutes, then a traceback)."""
    blocker = tmp_path / "no_project.py"
    blocker.write_text("import sys\nsys.modules['pipeline'] = None\n")
    gen = start_cluster(tmp_path)
    address, _ = next(gen)
    late = None
    try:  # the late worker with a nanny, as `dask worker` starts by default: the nanny keeps it registered
        first = cli(["simulate", "--study", "smoke", "--starts", "1", "-q", "--out", str(tmp_path / "a"),
                     "-e", "dask", "--scheduler", address], timeout=300)
        assert first.returncode == 0, first.stderr
        late = subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                 "--no-dashboard", "--preload", str(blocker)], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        for line in late.stdout:  # its setup fails: the warm-up plugin cannot be unpickled
            if "failure-to-start" in line:
                break
        proc = subprocess.Popen([sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--starts", "1",
                                 "-q", "--out", str(tmp_path / "b"), "-e", "dask", "--scheduler", address],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(8)
        waiting = proc.poll() is None
        if waiting:
            proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=30)  # raises TimeoutExpired if the signal is not honoured
    finally:
        if late is not None:
            late.kill()
            late.wait()
        gen.close()
    # if Dask one day drops such a worker at once, this test no longer sets up the wait it is about
    assert waiting, f"the command did not wait on the worker that failed to start: {proc.returncode} {stderr}"
    assert proc.returncode == 143 and "terminated (SIGTERM)" in stderr, stderr


def test_a_scheduler_without_workers_is_noted_and_the_study_starts_when_one_joins(tmp_path):
    """It waited without a word (a cluster whose worker jobs are still queued, or none started)."""
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.time()
        while not sched_file.exists() and time.time() - t0 < 60:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        proc = subprocess.Popen([sys.executable, "-m", "pipeline", "simulate", "--study", "smoke", "--starts", "1", "-q",
                                 "--out", str(tmp_path / "o"), "-e", "dask", "--scheduler", address],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = proc.stderr.readline()
        assert "has no workers yet" in first, first
        procs.append(subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-nanny", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _, rest = proc.communicate(timeout=300)
    finally:
        for p in procs[::-1]:
            p.kill()
            p.wait()
    assert proc.returncode == 0, first + rest
    assert len(pd.read_parquet(tmp_path / "o" / "runs.parquet")) == 2
