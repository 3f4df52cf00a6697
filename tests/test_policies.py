"""Policy variants: what each next-part rule picks, and what the bounded form changes."""

from __future__ import annotations

import numpy as np

from pipeline.engine import kernels as K
from pipeline.engine.simulate import simulate
from pipeline.model.study import load_study
from pipeline.trajectory import event_columns


def setup():
    P = np.array([[10.0, 10.0], [30.0, 10.0], [20.0, 30.0]])
    G = np.array([[10.0, 10.02], [30.0, 25.0], [20.0, 12.0]])  # part 0 placed; 1 and 2 cross
    R = np.array([2.0, 2.0, 2.0])
    return P, G, R


def test_rules_pick_what_they_say():
    P, G, R = setup()
    scores = np.array([5.0, 1.0, 2.0])
    tabu = np.zeros(3, dtype=np.bool_)
    r = np.array([29.0, 5.0])
    assert K.select_part(K.RULE_STEEPEST, P, G, R, r, scores, tabu, 0.05, -1) == 0
    assert K.select_part(K.RULE_FARTHEST, P, G, R, r, scores, tabu, 0.05, -1) == 2  # 18 > 15
    assert K.select_part(K.RULE_NEAREST, P, G, R, r, scores, tabu, 0.05, -1) == 1
    assert K.select_part(K.RULE_ROUND_ROBIN, P, G, R, r, scores, tabu, 0.05, 1) == 2
    assert K.select_part(K.RULE_ROUND_ROBIN, P, G, R, r, scores, tabu, 0.05, 2) == 1  # 0 is placed
    # part 2's straight tow (20,30)->(20,12) is clear; part 1's (30,10)->(30,25) too; steepest of them: 2
    assert K.tow_path_clear(2, P, G, R) and K.tow_path_clear(1, P, G, R)
    assert K.select_part(K.RULE_CLEAR_PATH, P, G, R, r, scores, tabu, 0.05, -1) == 2
    P2 = P.copy()
    P2[0] = [20.0, 20.0]  # now part 0 stands in part 2's way
    assert not K.tow_path_clear(2, P2, G, R)
    tabu[:] = True
    assert K.select_part(K.RULE_FARTHEST, P, G, R, r, scores, tabu, 0.05, -1) == -1


def test_bounded_form_changes_no_decision(warm):
    """gamma/(gamma^k+beta)^(1/k) is a monotone function of gamma^k/beta: under the
    normalised flow and the argmax of next-part, the runs are the same up to rounding."""
    for spec in load_study("smoke").runs[:3]:
        a = simulate(spec.problem, spec.params)
        b = simulate(spec.problem, spec.params.replace(variant="bounded"))
        assert a.switches == b.switches and a.termination == b.termination
        ea, eb = event_columns(a.events), event_columns(b.events)
        for c in ("from_mode", "to_mode", "part", "reason"):
            np.testing.assert_array_equal(ea[c], eb[c])
        # rounding differs (the bounded gradient is the corrected one times a scalar), and it
        # grows along a run, but stays far below the goal tolerance
        np.testing.assert_allclose(a.final_parts, b.final_parts, atol=1e-3)
        assert abs(a.npl - b.npl) < 1e-3 * a.npl
        # the logged potential is the bounded one: below log(1) = 0 ... and finite
        assert np.all(b.states.potential[1:-1] <= 1e-12)


def test_bounded_scale_underflows_far_from_the_goal():
    assert K._bounded_scale(800.0, 4.0) == 0.0
    assert K._bounded_scale(0.0, 4.0) == 1.0 / 8.0
    assert abs(K._bounded_log(0.0, 2.0) - np.log(0.5) / 2.0) < 1e-15


def test_the_policy_label_follows_the_defining_keys():
    """``--set method=planner`` under ``corrected`` is the planner: a row labelled ``corrected``
    would put a planner run in the reactive scheme's group of every table by policy."""
    from pipeline.model.params import Params
    from pipeline.model.policies import CUSTOM, POLICIES

    for name in POLICIES:  # every preset is its own label, also after a tuning change
        assert Params().replace(policy=name).policy == name
        assert Params().replace(policy=name, k3=40.0, switch_budget=90).policy == name
    assert Params(method="planner").policy == "planner"
    assert Params(method="planner", variant="printed", next_part="farthest").policy == "planner"  # it uses neither
    assert Params.from_mapping({"policy": "corrected", "k3_anneal": 1.5}).policy == "annealed"
    assert Params().replace(policy="sequenced", own_error=False).policy == "sequenced-sum"
    mixed = Params.from_mapping({"variant": "printed", "next_part": "farthest"})
    assert mixed.policy == CUSTOM
    assert Params.from_mapping(mixed.as_dict()) == mixed  # a stored custom row reads back as it was
