"""The feasibility check: proves infeasible what is built to be, never a solvable instance."""

from __future__ import annotations

import types

import numpy as np
import pytest

from pipeline.model.feasibility import (
    INFEASIBLE,
    UNKNOWN,
    feasibility,
    free_directions,
    frozen_parts,
    goal_peel_order,
)
from pipeline.model.problem import Problem
from pipeline.model.study import load_study


def strip_problem() -> Problem:
    """A 46 x 12 strip: three goals of radius 5 in a row, 4 apart and 4 from the walls. The
    robot (radius 3, diameter 6) fits beside none of them, so no part can be the last placed."""
    box = np.array([0.0, 46.0, 0.0, 12.0])
    radii = np.array([5.0, 5.0, 5.0])
    goals = np.array([[9.0, 6.0], [23.0, 6.0], [37.0, 6.0]])
    starts = np.array([[6.0, 6.0], [17.0, 6.0], [36.0, 6.0]])
    return Problem(box, 3.0, np.array([26.0, 6.0]), radii, starts, goals, name="strip")


def test_goal_pocket_is_proved():
    v = feasibility(strip_problem())
    assert v.verdict == INFEASIBLE and v.check == "goal-pocket"
    assert v.parts == (0, 1, 2)


def test_a_wider_gap_is_not_proved():
    p = strip_problem()
    # the right wall 7 away from the last goal: the robot fits there, so part 2 can be placed
    # last, then part 1, then part 0 (the peel comes off)
    wide = Problem(np.array([0.0, 49.0, 0.0, 12.0]), 3.0, p.robot_start, p.radii, p.starts, p.goals)
    assert feasibility(wide).verdict == UNKNOWN
    order, left = goal_peel_order(wide)
    assert order == [2, 1, 0] and not left.any()


def test_parts_at_their_goals_need_no_tow():
    p = strip_problem()
    # all three already at their goals (the robot in the 4-wide gap would not fit: a box
    # taller by nothing is not needed, since no part must be towed the peel proves nothing)
    q = types.SimpleNamespace(starts=p.goals, goals=p.goals, radii=p.radii, box=p.box, robot_radius=3.0,
                              n_parts=3)
    assert feasibility(q).verdict == UNKNOWN


def test_frozen_starts():
    """The same strip with the parts at the goal slots as starts (no robot: it could not
    fit; ``frozen_parts`` only reads the geometry): each part's contact circle is covered by
    its neighbours and the walls, so none can ever be mated."""
    p = strip_problem()
    q = types.SimpleNamespace(starts=p.goals, goals=p.goals + [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
                              radii=p.radii, box=p.box, robot_radius=3.0, n_parts=3)
    assert frozen_parts(q).all()
    q.goals = p.goals + [[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]]  # part 0 must move: it cannot
    v = feasibility(q)
    assert v.verdict == INFEASIBLE and v.check == "start-contact" and v.parts == (0,)
    q.starts = p.starts  # the real starts: the robot can reach part 1 from its right
    assert not frozen_parts(q).any()


def test_arc_cover():
    assert free_directions([]) == pytest.approx(2 * np.pi)
    assert free_directions([(0.0, 1.0)]) > 0
    # three arcs of half-width 1.1 around the circle (2 pi / 3 apart) overlap: covered
    assert free_directions([(0.0, 1.1), (2.0944, 1.1), (4.1888, 1.1)]) == 0.0
    # half-width 1.0 leaves three small gaps
    assert free_directions([(0.0, 1.0), (2.0944, 1.0), (4.1888, 1.0)]) > 0
    # two arcs that only touch leave a direction free (the arcs are open)
    assert free_directions([(0.0, np.pi / 2), (np.pi, np.pi / 2)]) > 0


@pytest.mark.parametrize("study", ["paper", "generated", "hard"])
def test_solvable_instances_are_never_called_infeasible(study):
    """The paper's 150 instances are all assembled (README); the generated and hard ones have
    free starts (gap >= 1 to everything) and goals packed or scattered in open space."""
    for r in load_study(study).runs:
        assert feasibility(r.problem).verdict == UNKNOWN, r.run_id


def test_fast_peel_leaves_what_the_widest_first_peel_leaves():
    from pipeline.model.feasibility import goal_peel_left, goal_peel_order
    from pipeline.model.study import load_study

    for name in ("paper", "generated", "hard"):
        for spec in load_study(name).runs[::7]:
            _, left = goal_peel_order(spec.problem)
            assert np.array_equal(goal_peel_left(spec.problem), left), spec.run_id


def test_has_contact_is_a_positive_contact_freedom():
    """The planner's peel asks ``has_contact`` where it asked ``contact_freedom(...) > 0``: the same answer."""
    from pipeline.model.feasibility import contact_freedom, has_contact

    rng = np.random.default_rng(3)
    box = np.array([0.0, 25.0, 0.0, 25.0])
    seen = set()
    for _ in range(300):  # crowded: about half the parts have no contact direction left
        n = int(rng.integers(6, 25))
        pos, radii = rng.uniform(1, 24, (n, 2)), rng.uniform(1, 3, n)
        present = rng.random(n) < 0.8
        args = (int(rng.integers(n)), pos, radii, present, box, float(rng.uniform(1, 4)), 0.0, 0.0, 0.01)
        seen.add(has_contact(*args))
        assert has_contact(*args) == (contact_freedom(*args) > 0.0)
    assert seen == {True, False}
