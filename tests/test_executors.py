"""The local pool's batches: every run reported once, its own error kept, sizes learned."""

from __future__ import annotations

import dataclasses
import time

import pytest

from pipeline.run.executors import BatchSizer, LocalExecutor


def slow_square(x: int) -> int:
    time.sleep(0.002)
    if x == 13:
        raise ValueError("thirteen")
    return x * x


def test_every_run_reported_once_with_its_own_error():
    got = list(LocalExecutor(2, target_s=0.02).run(slow_square, range(40)))
    assert sorted(item for item, _, _ in got) == list(range(40))
    by_item = {item: (result, error) for item, result, error in got}
    assert isinstance(by_item[13][1], ValueError) and str(by_item[13][1]) == "thirteen"
    assert all(by_item[i] == (i * i, None) for i in range(40) if i != 13)


def test_a_worker_that_dies_fails_only_the_runs_in_the_air():
    from concurrent.futures.process import BrokenProcessPool

    got = list(LocalExecutor(2).run(_die_on_five, range(8)))
    assert sorted(item for item, _, _ in got) == list(range(8))
    assert isinstance(dict((i, e) for i, _, e in got)[5], BrokenProcessPool)


def test_an_interrupted_caller_shuts_the_pool_down_at_once(monkeypatch, tmp_path):
    """Ctrl-C in the runner while the executor's generator was paused at a yield left the pool
    open until the generator was collected; the exception's traceback kept it alive, and the
    command could hang at exit, joining workers that waited for work. Now the runner closes
    it, and a closed executor does not wait for the batches in flight."""
    from concurrent.futures import ProcessPoolExecutor

    from pipeline.model.study import load_study
    from pipeline.run.runner import Outputs, run_study

    calls: list[float] = []
    shutdown = ProcessPoolExecutor.shutdown

    def recorded(self, *args, **kwargs):
        calls.append(time.perf_counter())
        return shutdown(self, *args, **kwargs)

    monkeypatch.setattr(ProcessPoolExecutor, "shutdown", recorded)

    def interrupt(run_id, row, reused):
        raise KeyboardInterrupt

    study = load_study("smoke")
    with pytest.raises(KeyboardInterrupt) as caught:  # its traceback holds the runner's frames, as the CLI's does
        run_study(study, Outputs(tmp_path / "s", states=False, record=False), LocalExecutor(2), on_progress=interrupt)
    assert caught.value is not None
    assert len(calls) == 1  # shut down before the frames were let go


def _die_on_five(x: int) -> int:
    if x == 5:
        import os

        os._exit(1)
    time.sleep(0.05)
    return x


@pytest.mark.parametrize(("runs", "remaining", "expected"), [([], 100, 1), ([0.01] * 5, 100, 10), ([0.01] * 5, 12, 3),
                                                           ([2.0], 100, 1)])
def test_batch_size_aims_at_the_target_and_keeps_every_worker_busy(runs, remaining, expected):
    s = BatchSizer(target_s=0.1)
    for r in runs:
        s.observe(r)
    assert s.size(remaining, workers=2) == expected


def test_a_script_without_a_main_guard_runs_its_study_once(tmp_path):
    """Workers fork from a server, not from the script: multiprocessing would make each run the
    script's ``__main__`` again, and a script with no ``if __name__ == "__main__"`` guard would
    start its study again in every worker (pipeline.run.fork_server)."""
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text("from pipeline.run.executors import LocalExecutor\n"
                      "print('started')\n"
                      "print(sorted(r for _, r, _ in LocalExecutor(2).run(abs, [-1, -2, -3, -4])))\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["started", "[1, 2, 3, 4]"]


def test_a_run_of_a_policy_not_yet_warmed_is_warmed_before_its_clock_starts(tmp_path, monkeypatch):
    """A local worker forks from a server that warmed only the reactive kernels: its first run of
    another policy warms that policy's kernels first, outside the run's compute_s."""
    from pipeline.model.study import load_study
    from pipeline.run import runner

    spec = load_study("hard", {"policy": "routed"}).runs[0]
    spec = dataclasses.replace(spec, params=dataclasses.replace(spec.params, switch_budget=4))
    key = (spec.params.method, spec.params.policy, spec.params.variant)
    calls: list[str] = []
    real_warm_up, real_solve = runner.warm_up, runner.solve
    monkeypatch.setattr(runner, "WARMED", runner.WARMED - {key})
    monkeypatch.setattr(runner, "warm_up", lambda runs=(): (calls.append("warm"), real_warm_up(runs))[1])
    monkeypatch.setattr(runner, "solve", lambda *a, **k: (calls.append("solve"), real_solve(*a, **k))[1])
    runner.execute_run((spec, runner.Outputs(tmp_path, states=False)))
    assert calls[0] == "warm" and key in runner.WARMED
    calls.clear()
    runner.execute_run((spec, runner.Outputs(tmp_path, states=False)))
    assert "warm" not in calls


@pytest.mark.parametrize(("argv", "started"), [
    (["sweep", "--study", "paper"], [False]),
    (["simulate"], [True]),
    (["simulate", "--no-record"], [False]),
    (["simulate", "--no-record", "--connect", "rerun+http://127.0.0.1:9876/proxy"], [True]),
    (["sweep", "--record", "-j", "2"], [True]),
    (["simulate", "-e", "dask"], []),
    (["sweep", "--executor=dask"], []),
    (["sweep", "-edask"], []),
    (["sweep", "-j1"], []),
    (["simulate", "--jobs", "1"], []),
    (["sweep", "--help"], []),
    (["analyse", "runs/paper"], []),
    ([], []),
])
def test_the_fork_server_is_started_from_the_raw_arguments_only_for_a_local_pool(monkeypatch, argv, started):
    """The early start is a guess from the raw command line (before typer parses it); it must not
    start a pool for Dask, for one job, for --help or for a command that runs no study."""
    from pipeline.cli import common

    calls: list[bool] = []
    monkeypatch.setattr(common, "start_local_pool", lambda kind, jobs, record=False: calls.append(record))
    common.start_local_pool_early(argv)
    assert calls == started


@pytest.mark.parametrize("jobs, kind", [(1, "InlineExecutor"), (2, "LocalExecutor")])
def test_a_local_executor_does_the_clients_own_work_at_once(jobs, kind):
    """Beside the fork server's start (the Dask executor waits for its workers to have work)."""
    from pipeline.run.executors import make_executor

    calls = []
    ex = make_executor("local", jobs=jobs, n_runs=4, while_waiting=lambda: calls.append(1))
    assert type(ex).__name__ == kind and calls == [1]
    assert sorted(r for _, r, _ in ex.run(abs, [-1, -2])) == [1, 2]
