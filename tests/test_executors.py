"""The local pool's batches: every run reported once, its own error kept, sizes learned."""

from __future__ import annotations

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
