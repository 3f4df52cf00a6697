"""The safety property on every integration step of many random problems (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.engine.simulate import simulate
from pipeline.model.params import NEXT_PART_RULES, VARIANTS, Params

from .conftest import random_problem
from .safety import assert_safe, safety_margins


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6), variant=st.sampled_from(VARIANTS),
       rule=st.sampled_from(NEXT_PART_RULES), k1=st.sampled_from([2.0, 32.0]), k3=st.sampled_from([6.0, 24.0]),
       k3_clear=st.sampled_from([1.0, 2.0]), k3_anneal=st.sampled_from([1.0, 2.0]))
def test_no_step_violates_safety(warm, seed, n, variant, rule, k1, k3, k3_clear, k3_anneal):
    p = random_problem(seed, n)
    params = Params(k1=k1, k3=k3, variant=variant, next_part=rule, k3_clear=k3_clear, k3_anneal=k3_anneal,
                    log_all=True, switch_budget=12, max_steps=60_000)
    res = simulate(p, params)
    assert res.trace.shape[0] == res.steps + 1  # log_all: one row per step (plus the start)
    assert_safe(p, res.trace)
    # the kernel's own clearance column agrees with the independent geometry
    assert res.states.clearance.min() > 0


def test_the_check_catches_an_overlap(warm):
    p = random_problem(1, 3)
    res = simulate(p, Params(log_all=True, switch_budget=2))
    tr = res.trace.copy()
    tr[-1, 6:8] = tr[-1, 8:10]  # put part 0 onto part 1
    assert safety_margins(p, tr)["part_part"] < 0


def test_decimated_trace_keeps_path_length(warm):
    """Path lengths recomputed from the logged rows agree with the reported ones within 1 %."""
    for seed in range(6):
        p = random_problem(seed, 5)
        res = simulate(p, Params(switch_budget=40))
        tr, n = res.trace, p.n_parts
        robot = np.linalg.norm(np.diff(tr[:, 4:6], axis=0), axis=1).sum()
        parts = np.linalg.norm(np.diff(tr[:, 6 : 6 + 2 * n], axis=0), axis=1).sum()
        assert abs(robot / res.robot_path - 1) < 0.01
        if res.part_path > 0:
            assert abs(parts / res.part_path - 1) < 0.01
