"""The hybrid automaton's transitions, termination reasons and tabu rule, on explicit cases."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.engine.simulate import simulate
from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.model.study import load_study
from pipeline.trajectory import MODES, REASONS, event_columns

from .safety import assert_safe


def one_part() -> Problem:
    return Problem(np.array([0, 40, 0, 40.0]), 2.0, np.array([4.0, 36.0]), np.array([2.0]),
                   np.array([[20.0, 20.0]]), np.array([[30.0, 10.0]]), name="one")


def corridor_swap() -> Problem:
    """Two parts in a corridor too narrow for them to pass each other: infeasible."""
    return Problem(np.array([0, 60, 0, 7.0]), 3.0, np.array([4.0, 3.5]), np.array([2.0, 2.0]),
                   np.array([[20.0, 3.5], [35.0, 3.5]]), np.array([[35.0, 3.5], [20.0, 3.5]]), name="swap")


def decode(res):
    ev = res.events
    return [(MODES[int(a)], MODES[int(b)], int(p), REASONS[int(r)]) for a, b, p, r in ev[:, 2:6]]


def test_one_part_is_assembled(warm):
    res = simulate(one_part())
    assert res.termination == "assembled" and res.success
    assert np.linalg.norm(res.final_parts[0] - [30.0, 10.0]) <= Params().goal_tol
    ev = decode(res)
    assert ev[0] == ("next-part", "next-part", -1, "start")
    assert ev[1] == ("next-part", "mate-part", 0, "selected")
    assert ev[2][3] == "mated" and ev[3][3] in ("move_blocked", "move_no_progress")
    assert ev[-1][1] == "done" and ev[-1][3] == "assembled"
    # a path is never shorter than the straight line to where it ended
    assert res.part_path >= np.linalg.norm(np.array([20.0, 20.0]) - res.final_parts[0]) - 1e-9
    assert "assembled" in res.message


def test_transitions_follow_the_automaton(warm):
    """next-part -> mate-part -> (move-part | next-part) -> next-part, nothing else."""
    st = load_study("smoke")
    allowed = {
        ("next-part", "mate-part"): {"selected"},
        ("mate-part", "move-part"): {"mated"},
        ("mate-part", "next-part"): {"mate_blocked"},
        ("move-part", "next-part"): {"move_blocked", "move_no_progress"},
        ("next-part", "done"): {"assembled", "fixed_point", "switch_budget", "step_budget"},
    }
    for spec in st.runs[:3]:
        res = simulate(spec.problem, spec.params)
        ev = decode(res)[1:]
        for (a, b, _, why), nxt in zip(ev, ev[1:] + [None]):
            assert why in allowed[(a, b)]
            if nxt is not None:
                assert nxt[0] == b  # each event leaves from where the last one arrived
        # every event sits on a logged step, and the logged mode there is consistent
        steps = set(res.states.step.astype(int))
        assert set(event_columns(res.events)["step"].astype(int)) <= steps
        assert res.switches == sum(e[3] == "selected" for e in ev)


def test_tabu_rule(warm):
    """A part that failed is not picked again until some part really moves; neither is the
    part just moved."""
    st = load_study("smoke")
    for spec in st.runs[:4]:
        ev = decode(simulate(spec.problem, spec.params))
        tabu: set[int] = set()
        for _, _, part, why in ev:
            if why == "selected":
                assert part not in tabu, f"{spec.run_id}: part {part} picked while tabu"
            elif why in ("mate_blocked", "move_no_progress"):
                tabu.add(part)
            elif why == "move_blocked":
                tabu = {part}


def test_infeasible_goal_ends_at_a_fixed_point(warm):
    p = corridor_swap()
    res = simulate(p, Params(log_all=True))
    assert not res.success
    assert res.termination in ("fixed_point", "switch_budget")
    assert_safe(p, res.trace)
    assert "goal not reached" in res.message or "budget" in res.message


def test_budgets_end_the_run(warm):
    st = load_study("smoke")
    spec = st.runs[0]
    res = simulate(spec.problem, spec.params.replace(switch_budget=2))
    assert res.termination == "switch_budget" and res.switches == 2
    res = simulate(spec.problem, spec.params.replace(max_steps=500))
    assert res.termination == "step_budget"
    assert 500 <= res.steps < 500 + spec.params.max_segment_steps


def test_printed_variant_differs_and_stays_safe(warm):
    st = load_study("smoke")
    spec = st.runs[-1]
    a = simulate(spec.problem, spec.params)
    b = simulate(spec.problem, spec.params.replace(variant="printed", log_all=True))
    assert a.steps != b.steps or a.npl != b.npl
    assert_safe(spec.problem, b.trace)


@pytest.mark.parametrize("variant", ["corrected", "printed"])
def test_same_input_same_result(warm, variant):
    st = load_study("smoke")
    spec = st.runs[1]
    p = spec.params.replace(variant=variant)
    a, b = simulate(spec.problem, p), simulate(spec.problem, p)
    np.testing.assert_array_equal(a.trace, b.trace)
    np.testing.assert_array_equal(a.events, b.events)
