"""The planning baseline (issue 6): its plans are safe, complete and read like reactive runs."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.baseline import plan, work
from pipeline.baseline.geometry import segments_clear
from pipeline.baseline.planner import ROW_SPACING
from pipeline.engine import kernels as K
from pipeline.errors import InputError
from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.model.study import RunSpec, load_study
from pipeline.sinks import tables
from pipeline.trajectory import RunResult, event_columns, trace_columns

from .conftest import random_problem
from .safety import assert_safe, safety_margins


def check_plan(p: Problem, res: RunResult, params: Params | None = None) -> None:
    """Everything a plan must satisfy, assembled or not."""
    params = params or Params()
    n, tr, ev = p.n_parts, res.trace, res.events
    assert tr.shape[1] == len(trace_columns(n)) and ev.shape[1] == 7
    # rows: a row counter; next-part first, done last
    assert np.array_equal(tr[:, 0], np.arange(len(tr)))
    assert res.steps == len(tr) - 1
    assert tr[0, 2] == K.MODE_NEXT and tr[0, 3] == -1 and tr[-1, 2] == K.MODE_DONE and tr[-1, 3] == -1
    assert np.array_equal(tr[0, 4:6], p.robot_start) and np.array_equal(tr[0, 6:-2].reshape(n, 2), p.starts)
    # safety on every row, and the clearance column agrees with the independent check
    assert_safe(p, tr)
    assert tr[:, -1].min() == pytest.approx(min(safety_margins(p, tr).values()), abs=1e-9)
    # rows are dense enough to replay, and the metrics recompute from them
    dr = np.linalg.norm(np.diff(tr[:, 4:6], axis=0), axis=1)
    db = np.linalg.norm(np.diff(tr[:, 6:-2], axis=0), axis=1)
    assert dr.max(initial=0) <= ROW_SPACING + 1e-9 and db.max(initial=0) <= ROW_SPACING + 1e-9
    assert dr.sum() == pytest.approx(res.robot_path, rel=1e-6, abs=1e-9)
    assert db.sum() == pytest.approx(res.part_path, rel=1e-6, abs=1e-9)
    assert np.allclose(tr[:, 1], np.r_[0, np.cumsum(dr)]) and res.t_final == pytest.approx(res.robot_path)
    d0 = np.linalg.norm(p.starts - p.goals)
    assert res.npl == pytest.approx(res.part_path / d0) and res.rpl == pytest.approx(res.robot_path / d0)
    err = np.linalg.norm((tr[:, 6:-2].reshape(len(tr), n, 2) - p.goals).reshape(len(tr), -1), axis=1)
    assert np.allclose(tr[:, -2], err)  # potential = remaining assembly error |b - d|
    assert res.pi == pytest.approx(err[-1]) and res.evaluations >= 0
    # events: start, three per move, the survey of the parts left when stuck, then the end
    assert tuple(ev[0]) == (0, 0, K.MODE_NEXT, K.MODE_NEXT, -1, K.R_START, K.C_NONE)
    survey = ev[1 + 3 * res.switches: -1]
    assert len(ev) == 2 + 3 * res.switches + len(survey)
    if len(survey):
        assert res.termination == "fixed_point" and res.failure.startswith("stuck: ")
        assert np.all(survey[:, 2] == K.MODE_NEXT) and np.all(survey[:, 3] == K.MODE_NEXT)
        assert set(survey[:, 5].astype(int)) <= {K.R_MATE_BLOCKED, K.R_MOVE_BLOCKED}
        left = np.flatnonzero(np.any(res.final_parts != p.goals, axis=1))
        assert sorted(survey[:, 4].astype(int)) == list(left)
    assert np.all(np.diff(ev[:, 0]) >= 0) and np.allclose(ev[:, 1], tr[ev[:, 0].astype(int), 1])
    for k in range(res.switches):
        sel, mated, moved = ev[1 + 3 * k: 4 + 3 * k]
        m = int(sel[4])
        assert tuple(sel[2:]) == (K.MODE_NEXT, K.MODE_MATE, m, K.R_SELECTED, K.C_NONE)
        assert tuple(mated[2:]) == (K.MODE_MATE, K.MODE_MOVE, m, K.R_MATED, K.C_CONTACT)
        assert tuple(moved[2:]) == (K.MODE_MOVE, K.MODE_NEXT, m, K.R_MOVE_BLOCKED, K.C_NONE)
        a, b, c = int(sel[0]), int(mated[0]), int(moved[0])
        assert (tr[a + 1: b + 1, 2] == K.MODE_MATE).all() and (tr[a + 1: b + 1, 3] == m).all()
        assert (tr[b + 1: c + 1, 2] == K.MODE_MOVE).all() and (tr[b + 1: c + 1, 3] == m).all()
        # mated: the robot touches the part within the mating tolerance, then tows it rigidly
        gap = np.linalg.norm(tr[b, 4:6] - tr[b, 6 + 2 * m: 8 + 2 * m]) - p.robot_radius - p.radii[m]
        assert 0 < gap < params.mate_tol
        off = tr[b: c + 1, 4:6] - tr[b: c + 1, 6 + 2 * m: 8 + 2 * m]
        assert np.allclose(off, off[0], atol=1e-9)
        # nothing but part m moves while it is towed, no part moves while the robot travels
        others = np.delete(tr[b: c + 1, 6:-2].reshape(-1, n, 2), m, axis=1)
        assert np.array_equal(others, np.broadcast_to(others[0], others.shape))
        assert np.array_equal(tr[a: b + 1, 6:-2], np.broadcast_to(tr[a, 6:-2], (b - a + 1, 2 * n)))
    last = ev[-1]
    assert last[2] == K.MODE_NEXT and last[3] == K.MODE_DONE and int(last[0]) == len(tr) - 1
    ends = {"assembled": K.R_ASSEMBLED, "fixed_point": K.R_FIXED_POINT, "switch_budget": K.R_SWITCH_BUDGET,
            "step_budget": K.R_STEP_BUDGET}
    assert last[5] == ends[res.termination]
    if res.success:
        assert np.array_equal(res.final_parts, p.goals) and res.pi == 0.0 and res.failure == ""
    else:  # it says why: a proof, a budget, or the parts it could not move
        assert res.failure.split(":")[0] in ("infeasible", "budget", "stuck"), res.failure


def random_problems(seeds, n):
    for seed in seeds:
        try:
            yield random_problem(seed, n)
        except InputError:  # too crowded to draw
            continue


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 8])
def test_plans_on_random_instances_are_safe_and_complete(n):
    solved = 0
    for p in random_problems(range(8), n):
        res = plan(p)
        check_plan(p, res)
        solved += res.success
    assert solved >= 7


def test_random_instances_up_to_12_parts_mostly_assemble():
    """Measured on seeds 0-39 (resolution 0.5): N = 8: 100 %, 10: 97.5 %, 12: 97.5 %; the
    failures are a robot boxed into its start corner and a part wedged against a wall."""
    for n, need in ((10, 0.85), (12, 0.8)):
        res = [(p, plan(p)) for p in random_problems(range(20, 35), n)]
        for p, r in res:
            check_plan(p, r)
        assert np.mean([r.success for _, r in res]) >= need, n


def test_paper_instances_sample():
    runs = load_study("paper").runs
    for spec in runs[::5]:
        res = plan(spec.problem, spec.params)
        check_plan(spec.problem, res, spec.params)
        assert res.success, spec.run_id


@pytest.mark.slow
def test_every_paper_instance_assembles():
    """All 150 (measured: 150/150, about 0.1 s each, 6.0 moves on average)."""
    for spec in load_study("paper").runs:
        res = plan(spec.problem, spec.params)
        assert res.success, spec.run_id
        assert_safe(spec.problem, res.trace)


def test_a_swap_needs_a_buffer():
    p = Problem(np.array([0, 40, 0, 40.0]), 2.0, np.array([4.0, 36.0]), np.array([2.0, 2.0]),
                np.array([[15.0, 20.0], [25.0, 20.0]]), np.array([[25.0, 20.0], [15.0, 20.0]]), "swap")
    res = plan(p)
    check_plan(p, res)
    assert res.success and res.switches == 3  # one part to a buffer, the other home, then the first
    moved = event_columns(res.events)["part"][1::3].astype(int)
    assert moved[0] == moved[2] != moved[1]


def test_a_corridor_too_narrow_to_pass_gives_up_safely():
    p = Problem(np.array([0, 60, 0, 7.0]), 3.0, np.array([4.0, 3.5]), np.array([2.0, 2.0]),
                np.array([[20.0, 3.5], [35.0, 3.5]]), np.array([[35.0, 3.5], [20.0, 3.5]]), "corridor")
    res = plan(p)
    check_plan(p, res)
    assert res.termination == "fixed_point" and res.pi > 0
    # not proved infeasible (the parts can be mated and their goals have room), so it says
    # it is stuck, and which parts it could not move, in the events and the runs table
    assert res.failure.startswith("stuck: no part can move"), res.failure
    spec = RunSpec("corridor", "built", "goal", 0, 0, p, Params())
    row = tables.run_row(spec, res)
    assert row["feasibility"] == "feasible-unknown" and row["failure_reason"] == res.failure
    ev = tables.events_frame(spec, res)
    survey = ev[(ev["from_mode"] == "next-part") & (ev["to_mode"] == "next-part")].iloc[1:]
    assert sorted(survey["part"]) == [0, 1] and set(survey["reason"]) <= {"mate_blocked", "move_blocked"}
    assert ev["reason"].iloc[-1] == "fixed_point" and ev["cause"].iloc[-1] == "critical_point"


def test_time_limit_gives_up_honestly():
    p = random_problem(3, 6)
    res = plan(p, time_limit_s=0.0)
    check_plan(p, res)
    assert res.termination == "step_budget" and res.switches == 0
    assert res.failure.startswith("budget: time")


def test_the_work_limit_ends_a_run_the_same_way_on_any_machine():
    """The work limit counts operations, not seconds: a run it cuts short comes out the same
    bit for bit whatever the CPU time limit above it (and so whatever the machine's speed); a
    limit above the plan's own work changes nothing; ``Params.planner_work_s`` sets it."""
    p = random_problem(2, 6)
    with work.metered() as meter:
        full = plan(p, time_limit_s=1000.0, work_s=1000.0)
    assert full.success and full.failure == ""
    spent = meter.seconds  # the work of the whole call, charged to the outer meter too
    assert spent > 0
    cut = [plan(p, Params(planner_work_s=spent / 3, planner_time_s=t)) for t in (1000.0, 500.0)]
    for res in cut:
        check_plan(p, res)
        assert res.termination == "step_budget" and not res.success, res.failure
        assert res.failure.startswith(f"budget: work ({spent / 3:g} s of work spent, parts "), res.failure
        assert res.switches < full.switches
    for name in ("trace", "events"):
        assert np.array_equal(getattr(cut[0], name), getattr(cut[1], name))
    same = plan(p, time_limit_s=1000.0, work_s=2 * spent)
    assert np.array_equal(same.trace, full.trace) and np.array_equal(same.events, full.events)
    with pytest.raises(InputError, match="planner_work_s"):
        Params(planner_work_s=0.0)
    with pytest.raises(InputError, match="planner_time_s"):
        Params(planner_time_s=-1.0)


def test_work_meters_nest_and_count_only_inside():
    work.charge(1.0)  # no meter: nothing to add to, nothing raised
    with work.metered() as outer:
        work.charge(2.0)
        with work.metered() as inner:
            work.charge(3.0)
        assert inner.us == 3.0 and outer.us == 5.0
    work.charge(4.0)
    assert outer.us == 5.0 and outer.seconds == 5e-6


def test_an_instance_proved_infeasible_is_not_searched():
    """Three goals in a row in a strip too narrow for the robot beside any of them (the
    feasibility tests' strip): the check proves it, and the planner says so without searching."""
    p = Problem(np.array([0.0, 46.0, 0.0, 12.0]), 3.0, np.array([26.0, 6.0]), np.array([5.0, 5.0, 5.0]),
                np.array([[6.0, 6.0], [17.0, 6.0], [36.0, 6.0]]), np.array([[9.0, 6.0], [23.0, 6.0], [37.0, 6.0]]),
                "strip")
    res = plan(p)
    check_plan(p, res)
    assert res.termination == "fixed_point" and res.switches == 0 and res.evaluations == 0
    assert res.failure.startswith("infeasible: goal-pocket"), res.failure
    spec = RunSpec("pocket", "built", "goal", 0, 0, p, Params())
    row = tables.run_row(spec, res)
    assert row["feasibility"] == "infeasible" and row["failure_reason"] == res.failure
    ev = tables.events_frame(spec, res)
    assert ev["reason"].iloc[-1] == "fixed_point" and ev["cause"].iloc[-1] == "clearance"


def test_deterministic():
    p = random_problem(11, 6)
    a, b = plan(p), plan(p)
    assert np.array_equal(a.trace, b.trace) and np.array_equal(a.events, b.events) and a.failure == b.failure


def test_segments_clear_is_exact_between_samples():
    """A segment whose ends are far from a disk but whose middle grazes it is refused."""
    a, b = np.array([[0.0, 0.0]]), np.array([[10.0, 0.0]])
    disk = np.array([[5.0, 1.5]])
    box = np.array([-10, 20, -10, 10.0])
    assert not segments_clear(a, b, 1.0, disk, np.array([0.6]), box, 0.01)[0]
    assert segments_clear(a, b, 1.0, disk, np.array([0.4]), box, 0.01)[0]


def test_results_go_into_the_tables_like_reactive_runs():
    p = random_problem(5, 4)
    res = plan(p)
    spec = RunSpec("baseline-5", "random", "goal", 0, 5, p, Params())
    row = tables.run_row(spec, res)
    assert row["success"] and row["switches"] == res.switches and row["min_clearance"] > 0
    ev = tables.events_frame(spec, res)
    assert list(ev["reason"][:2]) == ["start", "selected"] and ev["reason"].iloc[-1] == "assembled"
    st = tables.states_frame(spec, res)
    assert st["mode"].iloc[0] == "next-part" and st["mode"].iloc[-1] == "done"
    assert set(st["mode"].unique()) == {"next-part", "mate-part", "move-part", "done"}


HARD_SLICE = ("n08-d0.35-f0.100-compact-00", "n08-f0.100-scattered-01", "n12-d0.35-f0.044-compact-02",
              "n08-f0.200-scattered-03")


def test_plans_on_hard_instances_are_collision_free():
    """A slice of the hard benchmark (issue 10): every logged step safe, every move a rigid
    tow or a clear travel (check_plan); the fill <= 0.10 ones assemble."""
    runs = {r.run_id: r for r in load_study("hard").runs}
    for rid in HARD_SLICE:
        spec = runs[rid]
        res = plan(spec.problem, spec.params)
        check_plan(spec.problem, res, spec.params)
        if "f0.200" not in rid:
            assert res.success, (rid, res.failure)


def test_same_tables_twice_on_a_hard_instance():
    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.100-scattered-01"]
    a, b = plan(spec.problem, spec.params), plan(spec.problem, spec.params)
    ra, rb = tables.run_row(spec, a), tables.run_row(spec, b)
    assert ra.keys() == rb.keys() and all(ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]) for k in ra)
    assert tables.events_frame(spec, a).equals(tables.events_frame(spec, b))
    assert tables.states_frame(spec, a).equals(tables.states_frame(spec, b))


def test_the_survey_names_the_part_a_placement_would_wall_off():
    """Issue 10: when no part can move, the failure says which parts could be placed but would
    wall another part left off its goal among the placed parts (a dead end of the placement
    order), and which, not just "no tow fits". Here part 0's goal lies in a corridor too narrow
    for part 1 to pass it on the way to its own goal."""
    from pipeline.baseline.planner import _Planner

    p = Problem(np.array([0, 40, 0, 7.0]), 1.0, np.array([15.0, 3.5]), np.array([2.0, 2.0]),
                np.array([[30.0, 3.5], [5.0, 3.5]]), np.array([[20.0, 3.5], [35.0, 3.5]]), "wall")
    pl = _Planner(p, Params(), None, 36, 10.0)
    P = np.array(p.starts, dtype=float)
    end = pl.diagnose(P, pl.robot_field(P, np.array(p.robot_start, dtype=float)))
    assert end.failure == "stuck: no part can move (placing it walls a part off: 0 (walls 1 off); no tow fits: 1)"
    assert [b[0] for b in end.blocked] == [0, 1]


def test_search_assembles_where_the_greedy_plan_gets_stuck():
    """Issue 10: on this fill-0.20 instance the greedy plan gets stuck (no tow of part 0 fits
    where it has left it); the search that runs on the remaining CPU time (backtracking over parkings)
    assembles it, with a safe plan, within the move budget, and the same plan twice."""
    from pipeline.baseline.planner import SEARCH_MOVES_PER_PART, _Planner
    from pipeline.trajectory import Reason

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-d0.35-f0.200-compact-03"]
    p = spec.problem
    greedy = _Planner(p, spec.params, None, 36, 10.0)
    _, end, _ = greedy._attempt(np.array(p.starts, dtype=float), np.array(p.robot_start, dtype=float), [])
    assert end.reason == Reason.FIXED_POINT and end.failure.startswith("stuck: ")
    res = plan(p, spec.params)
    assert res.success, res.failure
    assert res.switches <= SEARCH_MOVES_PER_PART * p.n_parts
    check_plan(p, res, spec.params)
    again = plan(p, spec.params)
    assert np.array_equal(res.trace, again.trace) and np.array_equal(res.events, again.events)


def test_the_search_fills_a_dense_cluster_taking_placed_parts_off_again(monkeypatch):
    """Issue 10: this fill-0.20 compact instance assembles only with a plan longer than the greedy
    plan's move budget (4 N; the search's is 6 N) that takes parts off their goals and comes back
    to sets of placed parts it had left: the search used to cut such a plan at the first repeat
    (``_circles``), and failed here. The plan is safe. (The forward search alone: the reversed
    plan, which runs first now, assembles it in 32 moves.)"""
    from pipeline.baseline import planner
    from pipeline.baseline.planner import MOVES_PER_PART, SEARCH_MOVES_PER_PART
    from pipeline.trajectory import event_columns

    monkeypatch.setattr(planner, "REVERSED", False)
    spec = {r.run_id: r for r in load_study("hard").runs}["n12-d0.35-f0.200-compact-08"]
    p, n = spec.problem, spec.problem.n_parts
    res = plan(p, spec.params)
    assert res.success, res.failure
    assert MOVES_PER_PART * n < res.switches <= SEARCH_MOVES_PER_PART * n
    check_plan(p, res, spec.params)
    # the placed parts after each move (placements are exact)
    ends = event_columns(res.events)["step"][3::3][: res.switches].astype(int)
    trace, goals = np.asarray(res.trace), np.asarray(p.goals)
    sets = [tuple(np.all(trace[row, 6:6 + 2 * n].reshape(n, 2) == goals, axis=1)) for row in [0, *ends]]
    taken_off = [k for k in range(1, len(sets)) if any(a and not b for a, b in zip(sets[k - 1], sets[k]))]
    returns = [(i, j) for i in range(len(sets)) for j in range(i + 2, len(sets))
               if any(sets[i]) and sets[j] == sets[i] and any(sets[k] != sets[i] for k in range(i, j))]
    assert taken_off and returns


def test_a_plan_made_backwards_assembles_what_the_forward_search_does_not(monkeypatch):
    """Issue 10: planned from the goals to the starts (the parts taken out of their goals one by
    one) and played backwards, this fill-0.20 instance assembles in 3 s of work; the forward
    greedy plan and search do not in the same work. The reversed plan must end where the robot
    can walk to its start (that walk opens the forward plan): the plan is safe on every row,
    starts at the robot's start, moves the robot no further than a row spacing between rows,
    and is the same when planned again. (The reversed plan's own search assembles it: the join
    is off, which tries first here, fails and takes 4 s: by default it assembles in 5.4 s.)"""
    from pipeline.baseline import planner

    monkeypatch.setattr(planner, "JOINED", False)
    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.200-scattered-05"]
    p = spec.problem
    res = plan(p, spec.params, work_s=3.0)
    assert res.success, res.failure
    check_plan(p, res, spec.params)
    again = plan(p, spec.params, work_s=3.0)
    assert np.array_equal(res.trace, again.trace) and np.array_equal(res.events, again.events)
    monkeypatch.setattr(planner, "REVERSED", False)
    forward = plan(p, spec.params, work_s=3.0)
    assert not forward.success and "search: no plan" in forward.failure


def test_a_reversed_plan_finished_forwards_assembles_what_neither_direction_does(monkeypatch):
    """Issue 10: on this fill-0.20 instance the forward greedy plan and the reversed one both
    stop short (the reversed one packing the last parts among their starts). A forward plan from
    the starts to where the reversed plan stopped, played backwards, finishes it (``_joined``):
    the joined plan assembles in 3 s of work, is safe on every row and the same when planned
    again; without the join, the same work assembles nothing."""
    from pipeline.baseline import planner
    from pipeline.baseline.planner import _Planner

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.200-scattered-04"]
    p = spec.problem
    joined = _Planner._joined
    found: list[bool] = []

    def recorded(self, back, state):
        got = joined(self, back, state)
        found.append(got[0] is not None)
        return got

    monkeypatch.setattr(_Planner, "_joined", recorded)
    res = plan(p, spec.params, work_s=3.0)
    assert res.success, res.failure
    assert found == [True]  # the join ran once, and made the plan
    check_plan(p, res, spec.params)
    again = plan(p, spec.params, work_s=3.0)
    assert np.array_equal(res.trace, again.trace) and np.array_equal(res.events, again.events)
    monkeypatch.setattr(planner, "JOINED", False)
    alone = plan(p, spec.params, work_s=3.0)
    assert not alone.success and "reversed:" in alone.failure


def test_the_search_takes_back_a_placement_that_walls_a_part_off(monkeypatch):
    """Issue 10: this fill-0.20 compact instance ends, again and again, where every part left
    would wall another off among the placed parts. Taking back the placement that made it so
    (``_walling_step``: the latest placed part p without which the wall is gone, deferred until
    the walled part is placed) assembles it; backtracking over parkings alone did not in the
    same work. Each deferral names a wall that p really closes, and the plan is safe. (The
    forward search alone: the reversed plan assembles it too.)"""
    from pipeline.baseline import planner
    from pipeline.baseline.planner import _Planner

    monkeypatch.setattr(planner, "REVERSED", False)
    spec = {r.run_id: r for r in load_study("hard").runs}["n08-d0.35-f0.200-compact-06"]
    p = spec.problem
    seen: list[tuple[bool, bool]] = []
    walling = _Planner._walling_step

    def checked(self, P):
        got = walling(self, P)
        if got is not None:
            _, k, i = got
            keep, self.grid = self.grid, self.grids[-1]
            placed = self._placed(P)
            walls = [q for q in self.remaining(P) if q != i and self._open_among(placed, i, P[i])
                     and not self._open_among(placed | (np.arange(self.n) == q), i, P[i])]
            opened = [q for q in walls
                      if self._open_among((placed | (np.arange(self.n) == q)) & (np.arange(self.n) != k), i, P[i])]
            self.grid = keep
            seen.append((bool(walls), bool(opened)))
        return got

    monkeypatch.setattr(_Planner, "_walling_step", checked)
    res = plan(p, spec.params)
    assert res.success, res.failure
    assert seen and all(w and o for w, o in seen)
    check_plan(p, res, spec.params)
    monkeypatch.setattr(_Planner, "_walling_step", lambda self, P: None)
    assert not plan(p, spec.params).success


def test_the_cut_test_refuses_only_grasps_the_escape_test_refuses(monkeypatch):
    """Issue 10: ``_shut_in`` refuses a grasp before any tow is searched when the robot, left
    there, would be cut off from a part it reaches now even with the parked part taken away. It
    is a relaxation of ``_escape`` (which searches the robot's whole field), so it may refuse only
    what ``_escape`` refuses; on this cluttered instance it refuses hundreds of grasps."""
    from pipeline.baseline.planner import _Planner

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.200-scattered-05"]
    shut_in = _Planner._shut_in
    refused, wrong = [0], []

    def checked(self, P, m, dest, offs, f, loose):
        out = shut_in(self, P, m, dest, offs, f, loose)
        for a in np.flatnonzero(out):
            refused[0] += 1
            if self._escape(P, m, dest, offs[a], f, walls=False) is not None:
                wrong.append((m, loose, offs[a]))
        return out

    monkeypatch.setattr(_Planner, "_shut_in", checked)
    plan(spec.problem, spec.params, time_limit_s=1000.0, work_s=1.5)
    assert refused[0] > 100 and not wrong


def test_towing_graph_changes_grasp_where_no_single_grasp_fits():
    """Issue 10: at the start of this fill-0.20 instance no single grasp tows part 0 to its goal;
    the towing graph does, in several tows with a change of grasp between them, and the plan
    is safe (check_plan on it laid out as a run) and ends exactly at the goal."""
    from pipeline.baseline.planner import _End, _Planner, assemble_result
    from pipeline.trajectory import Reason

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.200-scattered-02"]
    p = spec.problem
    pl = _Planner(p, spec.params, None, 36, 100.0)
    P, r = np.array(p.starts, dtype=float), np.array(p.robot_start, dtype=float)
    f = pl.robot_field(P, r)
    assert pl.plan_move(P, 0, f) is None
    moves = pl._towing_graph_move(P, 0, f)
    assert moves is not None and len(moves) >= 2
    assert all(mv.part == 0 for mv in moves)
    assert any(not np.array_equal(a.offset, b.offset) for a, b in zip(moves, moves[1:]))
    assert np.array_equal(moves[-1].tow[-1], p.goals[0])
    for a, b in zip(moves, moves[1:]):  # each walk starts where the robot ended its last tow
        assert np.allclose(b.travel[0], a.tow[-1] + a.offset)
    res = assemble_result(p, spec.params, moves, _End(Reason.FIXED_POINT, failure="stuck: the others not planned"), 0)
    check_plan(p, res, spec.params)


@pytest.mark.parametrize("seed", range(20))
def test_compiled_grid_loops_match_their_numpy_definitions(seed):
    """The planner's compiled loops (free nodes, the search graph, exact segment tests) give
    the very bits of the NumPy definitions they replace, so plans do not change."""
    from pipeline.baseline import kernels
    from pipeline.baseline.geometry import Body, segments_clear_numpy
    from pipeline.baseline.grid import Grid

    rng = np.random.default_rng(seed)
    side = rng.uniform(20, 90)
    g = Grid(np.array([0, side, 0, side * rng.uniform(0.7, 1.3)]), float(rng.choice([0.5, 0.37, 0.8, 1.3])))
    k = int(rng.integers(0, 25))
    C, RC = rng.uniform(-2, side + 2, (k, 2)), rng.uniform(0.5, 6, k)
    o = rng.normal(size=2)
    body = Body(np.vstack([(0, 0), o / np.linalg.norm(o) * rng.uniform(3, 9)]), rng.uniform(1, 5, 2))
    for b in (body, Body([[0.0, 0.0]], [rng.uniform(1, 5)])):
        eps = float(rng.choice([0.0, 0.05, 0.1]))
        free = g.free(b, C, RC, eps)
        assert np.array_equal(free, g.free_numpy(b, C, RC, eps))
        src = np.flatnonzero(free)[:5]
        w = rng.uniform(0.1, 2, src.size)
        data, indices, indptr = kernels.graph(free, g.nx, g.ny, g._dy, g._dx, g._w8, src.astype(np.int64), w)
        ref = g.graph_numpy(free, (src, w))
        assert np.array_equal(data, ref.data) and np.array_equal(indices, ref.indices)
        assert np.array_equal(indptr, ref.indptr)
        # the compiled Dijkstra on the implicit grid: SciPy's on that graph, predecessors and all,
        # also where paths tie (weights in halves) and under a distance limit
        for w_, limit in ((w, np.inf), (np.round(w * 2) / 2 + 1e-12, np.inf), (w, float(rng.uniform(2, 30)))):
            before = g.evaluations
            got, ref = g.search(free, (src, w_), limit), g.search_scipy(free, (src, w_), limit)
            assert np.array_equal(got.dist, ref.dist) and np.array_equal(got.pred, ref.pred)
            assert g.evaluations - before == int(np.isfinite(ref.dist).sum())  # counted inside the kernel
            assert got.pred.dtype == ref.pred.dtype
    a = rng.uniform(0, side, (50, 2))
    bb = a + rng.normal(scale=5, size=(50, 2))
    rad = float(rng.uniform(0.5, 4))
    for a_ in (a, a[:1]):
        assert np.array_equal(segments_clear(a_, bb, rad, C, RC, g.box, 0.05),
                              segments_clear_numpy(a_, bb, rad, C, RC, g.box, 0.05))
        assert np.array_equal(body.clear(a_, bb, C, RC, g.box, 0.05), body.clear_numpy(a_, bb, C, RC, g.box, 0.05))
    for a_, b_ in ((a[0], bb), (a, bb[0]), (a[0], bb[:0])):  # one point against many, and against none
        got = body.clear(a_, b_, C, RC, g.box, 0.05)
        assert np.array_equal(got, body.clear_numpy(a_, b_, C, RC, g.box, 0.05))
        assert np.array_equal(got, body.clear(np.broadcast_to(a_, np.broadcast_shapes(np.shape(a_), np.shape(b_))),
                                              np.broadcast_to(b_, np.broadcast_shapes(np.shape(a_), np.shape(b_))),
                                              C, RC, g.box, 0.05))
    for b_ in (body, Body([[0.0, 0.0]], [rad])):
        for pts in (a, a[0], g.nodes):
            for C_, RC_ in ((C, RC), (C[:0], RC[:0])):
                assert np.array_equal(b_.gaps(pts, C_, RC_, g.box), b_.gaps_numpy(pts, C_, RC_, g.box))
    for p_ in (*a[:10], g.nodes[int(rng.integers(g.n))], np.array([-3.0, side + 1])):
        r_ = float(rng.choice([g.res, 1.5 * g.res, 3 * g.res, rng.uniform(0, 12)]))
        assert np.array_equal(g.near(p_, r_), g.near_numpy(p_, r_))
    pts = np.vstack([a[:10], [[-3.0, side + 1]]])  # the batched query (Grid.reach's): one point's after another
    idx, owner = kernels.near_nodes_many(g.xs, g.ys, g.box, g.res, pts, 3 * g.res)
    each = [g.near_numpy(p_, 3 * g.res) for p_ in pts]
    assert np.array_equal(idx, np.concatenate(each))
    assert np.array_equal(owner, np.repeat(np.arange(len(pts)), [len(e) for e in each]))
    from pipeline.baseline.planner import _meet
    for _ in range(20):  # a shared label above 0, as np.intersect1d finds it
        la, lb = rng.integers(0, 6, int(rng.integers(0, 8))), rng.integers(0, 6, int(rng.integers(0, 8)))
        assert _meet(la, lb) == bool(np.intersect1d(la[la > 0], lb[lb > 0]).size)
    # the buffer search's masked argmin (ties: the first index; none finite: 0) and disk gaps
    d = np.where(rng.random(g.n + 1) < 0.3, np.inf, np.round(rng.uniform(0, 5, g.n + 1), 1))
    for m in (rng.random(g.n) < 0.5, np.zeros(g.n, dtype=bool), np.isinf(d[: g.n])):
        assert kernels.masked_argmin(d, np.flatnonzero(m)) == int(np.argmin(np.where(m, d[: g.n], np.inf)))
    from pipeline.baseline.planner import _Planner
    pl = _Planner.__new__(_Planner)
    pl.box, pl.R = g.box, rng.uniform(0.5, 6, 3)
    for part in range(3):
        for C_, RC_ in ((C, RC), (C[:0], RC[:0])):  # among the disks, and among the walls only
            assert np.array_equal(pl._disk_gaps(g.nodes, part, C_, RC_), pl._disk_gaps_numpy(g.nodes, part, C_, RC_))


@pytest.mark.parametrize("seed", range(6))
def test_compiled_labelling_matches_scipy(seed):
    """``kernels.label8`` gives ``scipy.ndimage.label``'s labels and count bit for bit, for one
    grid (8-neighbours) and for a stack of layers (8-neighbours within a layer, numbered across
    layers), on masks from nearly empty to nearly full, one-node rows and columns included: the
    planner's connectivity tests, and with them its plans, do not depend on which one runs."""
    from scipy.ndimage import label

    from pipeline.baseline import kernels

    rng = np.random.default_rng(seed)
    in_layer = np.zeros((3, 3, 3), dtype=int)
    in_layer[1] = 1
    for _ in range(300):
        ny, nx = (int(v) for v in rng.integers(1, 45, 2))
        k = int(rng.integers(1, 4))
        f = rng.random((k, ny, nx)) < rng.uniform(0.05, 0.97)
        got, count = kernels.label8(f.reshape(k, ny * nx), ny, nx)
        ref, ref_count = label(f, structure=in_layer) if k > 1 else label(f[0], structure=np.ones((3, 3), dtype=int))
        assert count == ref_count and got.dtype == ref.dtype
        assert np.array_equal(got.reshape(ref.shape), ref)


@pytest.mark.parametrize("seed", range(12))
def test_compiled_layered_search_matches_scipy(seed):
    """The towing graph's Dijkstra over a stack of grids, compiled without building the graph,
    gives SciPy's distances and predecessors on the built graph, also where paths tie."""
    from pipeline.baseline.geometry import Body
    from pipeline.baseline.grid import Grid

    rng = np.random.default_rng(seed)
    side = rng.uniform(10, 40)
    g = Grid(np.array([0, side, 0, side * rng.uniform(0.7, 1.3)]), float(rng.choice([0.5, 1.0, 1.3])))
    k = int(rng.integers(0, 12))
    C, RC = rng.uniform(0, side, (k, 2)), rng.uniform(0.5, 4, k)
    K = int(rng.integers(1, 6))
    layers = np.array([g.free(Body([[0.0, 0.0]], [rng.uniform(0.5, 3)]), C, RC, 0.05) for _ in range(K)])
    ring = range(K) if K > 2 else range(K - 1)  # links join distinct pairs of layers, as the planner's do
    links = [(a, (a + 1) % K, layers[a] & layers[(a + 1) % K] & (rng.random(g.n) < 0.7),
              float(rng.choice([1.0, 0.5, rng.uniform(0.1, 3)]))) for a in ring]
    src = np.unique(rng.integers(0, K * g.n, 6))
    w = np.round(rng.uniform(0.1, 2, src.size) * 2) / 2
    got, ref = g.search_layers(layers, links, (src, w)), g.search_layers_scipy(layers, links, (src, w))
    assert np.isfinite(got.dist).sum() > 1
    assert np.array_equal(got.dist, ref.dist) and np.array_equal(got.pred, ref.pred)
    assert got.pred.dtype == ref.pred.dtype and got.source == ref.source


def test_the_grid_memo_answers_as_a_fresh_grid_and_counts_every_search():
    """Free masks, searches and labels are memoized (the search revisits states). A repeat gives
    the same bits, read-only, and counts its settled nodes again, so the search's work limits,
    and with them its plans, do not depend on the memo; the memo stays within its byte budget."""
    from scipy.ndimage import label

    from pipeline.baseline import grid as grid_mod
    from pipeline.baseline.geometry import Body
    from pipeline.baseline.grid import Grid

    rng = np.random.default_rng(3)
    box = np.array([0.0, 40.0, 0.0, 30.0])
    g, fresh = Grid(box, 0.5), Grid(box, 0.5)
    C, RC = rng.uniform(0, 40, (8, 2)), rng.uniform(1, 4, 8)
    body = Body([[0.0, 0.0]], [2.0])
    free = g.free(body, C, RC, 0.05)
    assert not free.flags.writeable and g.free(body, C, RC, 0.05) is free
    assert np.array_equal(free, fresh.free(body, C, RC, 0.05))
    src = (np.flatnonzero(free)[:3], np.array([0.5, 0.7, 0.2]))
    first = g.search(free, src)
    once = g.evaluations
    assert once == int(np.isfinite(first.dist).sum()) > 0
    again = g.search(free.copy(), (src[0].copy(), src[1].copy()))
    assert again is first and g.evaluations == 2 * once
    assert not first.dist.flags.writeable and not first.pred.flags.writeable
    ref = fresh.search(free, src)
    assert np.array_equal(first.dist, ref.dist) and np.array_equal(first.pred, ref.pred)
    with pytest.raises(ValueError):
        first.dist[0] = 0.0
    lab = g.components(free)
    assert np.array_equal(lab, label(free.reshape(g.ny, g.nx), structure=np.ones((3, 3), dtype=int))[0].ravel())
    # a budget of about two masks: older entries go, the newest stays, the answers do not change
    small = Grid(box, 0.5)
    small._memo = grid_mod._Memo(2 * free.nbytes + 1)
    for k in range(6):
        m = small.free(body, C[: k + 1], RC[: k + 1], 0.05)
        assert small._memo.used <= small._memo.budget
        assert np.array_equal(m, fresh.free(body, C[: k + 1], RC[: k + 1], 0.05))
    assert len(small._memo.items) == 2


@pytest.mark.parametrize("run_id", ["n08-d0.35-f0.200-compact-01", "n20-d0.35-f0.200-compact-04"])
def test_compiled_pair_peel_matches_its_definition(run_id):
    """The pair peel's one labelling and union-find answer as the per-grasp labels and the
    components of their links do, for random sets of goals present."""
    from pipeline.baseline.planner import _Planner

    spec = {r.run_id: r for r in load_study("hard").runs}[run_id]
    pl = _Planner(spec.problem, spec.params, None, 36, 100.0)
    rng = np.random.default_rng(5)
    answers = set()
    for _ in range(40):
        present = rng.random(pl.n) < rng.uniform(0.2, 1.0)
        i = int(rng.integers(pl.n))
        present[i] = True
        got = pl._pair_classes(i, present)
        assert got == pl._pair_classes_numpy(i, present)
        answers.add(got)
    assert answers == {True, False}  # both answers were exercised


def test_compiled_trace_clearance_matches_trajectory_clearance():
    """The planner lays its plans out with a compiled clearance: the very bits of
    trajectory.clearance, on a real plan with a towed part."""
    from pipeline.baseline import kernels
    from pipeline.trajectory import Trace, clearance

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-f0.100-scattered-01"]
    p = spec.problem
    res = plan(p, spec.params)
    tr = Trace(res.trace)
    mated = np.where(tr.mode.astype(int) == K.MODE_MOVE, tr.active.astype(int), -1)
    ref = clearance(p, tr.robot, tr.parts, mated)
    got = kernels.trace_clearance(np.asarray(p.box, dtype=float), np.asarray(p.radii, dtype=float),
                                  float(p.robot_radius), np.ascontiguousarray(tr.robot),
                                  np.ascontiguousarray(tr.parts), mated.astype(np.int64))
    assert np.array_equal(got, ref) and np.array_equal(tr.clearance, ref)


def _ring_problem() -> Problem:
    """Part 0's goal at the centre of a ring of eight goals whose gaps (2.4) pass neither part
    0 (diameter 6) nor the robot (diameter 4); inside, the robot fits next to part 0."""
    a = 2 * np.pi * np.arange(8) / 8
    goals = np.vstack([[40.0, 40.0], 40.0 + 11.0 * np.column_stack([np.cos(a), np.sin(a)])])
    starts = np.column_stack([6.0 + 8.0 * np.arange(9), np.full(9, 6.0)])
    return Problem(np.array([0, 80, 0, 80.0]), 2.0, np.array([75.0, 75.0]), np.full(9, 3.0), starts, goals, "ring")


def test_the_pair_peel_refuses_to_wall_a_goal_in_that_contact_freedom_allows():
    """Issue 10: with the ring placed first, part 0's goal keeps free contact directions (the
    robot fits inside the ring) but no way in for the robot and the part: the pair peel
    refuses that order and accepts the orders that leave a way in."""
    from pipeline.baseline.planner import _Planner

    p = _ring_problem()
    pl = _Planner(p, Params(), None, 36, 100.0)
    ring = np.r_[False, np.ones(8, dtype=bool)]
    assert not pl._pair_peel_ok(ring)
    assert pl._pair_peel_ok(~ring) and pl._pair_peel_ok(np.zeros(9, dtype=bool))
    # the contact-freedom peel alone would accept the ring first
    P = np.array(p.goals, dtype=float)
    P[0] = p.starts[0]
    pl.peels.clear()
    assert not pl._peel_ok(P, 1)  # the last ring part, with the other seven placed
    assert pl.peels[np.r_[False, np.ones(8, dtype=bool)].tobytes()]


def test_the_ring_assembles_centre_first_and_safely():
    p = _ring_problem()
    res = plan(p)
    check_plan(p, res)
    assert res.success
    placed = event_columns(res.events)["part"][1::3].astype(int)
    assert 0 in placed


def _corner_problem() -> Problem:
    """Parts 1 and 2 close the box's lower-left corner (their gap, 2.8, and the walls leave
    part 0, diameter 4, a pocket there); part 0's goal is in the open."""
    goals = np.array([[30.0, 30.0], [3.6, 10.5], [10.5, 3.6]])
    starts = np.array([[3.0, 3.0], [20.0, 10.0], [30.0, 10.0]])
    return Problem(np.array([0, 40, 0, 40.0]), 2.0, np.array([35.0, 35.0]), np.array([2.0, 3.5, 3.5]),
                   starts, goals, "corner")


def test_a_placement_that_walls_a_part_in_among_the_placed_is_always_refused():
    """Issue 10: placing part 2 with part 1 placed shuts part 0 in the corner for good; that is
    refused even when placements need not be strict (the greedy plan's fallback)."""
    from pipeline.baseline.planner import _Planner

    p = _corner_problem()
    pl = _Planner(p, Params(), None, 36, 100.0)
    P = np.array(p.starts, dtype=float)
    P[1] = p.goals[1]
    for strict in (True, False):
        pl.strict = strict
        assert pl._walls_in(P, 2, p.goals[2])
    P[0] = p.goals[0]  # once part 0 is out, placing part 2 walls nothing in
    assert not pl._walls_in(P, 2, p.goals[2])


def test_no_buffer_spot_in_a_pocket_of_placed_parts():
    """Issue 10: with parts 1 and 2 placed, a buffer spot for part 0 in the corner they close
    would park it for good: ``_homeward`` leaves it out, and keeps the open workspace."""
    from pipeline.baseline.planner import _Planner

    p = _corner_problem()
    pl = _Planner(p, Params(), None, 36, 100.0)
    P = np.array(p.starts, dtype=float)
    P[0] = [20.0, 20.0]
    P[1:] = p.goals[1:]
    home = pl._homeward(P, 0)
    node = lambda x, y: int(np.argmin(np.linalg.norm(pl.grid.nodes - [x, y], axis=1)))  # noqa: E731
    assert not home[node(3.0, 3.0)] and home[node(20.0, 20.0)] and home[node(35.0, 5.0)]


def test_a_blocker_is_skipped_only_when_none_of_its_buffer_moves_unblocks():
    """Issue 10: ``_could_place`` (part j towed home were part k gone) and ``_walls_off`` (placing
    j walls another part off among the placed ones, whatever k's spot) let ``unblock`` skip a
    blocker's buffer moves. Wherever they say no, no buffer move of k must leave j a plan. Checked over every stuck part and blocker of a fill-0.20 start state (and
    passed on n08-f0.200-scattered-02 too, left out for CI's time); some pairs are skipped and
    some buffer moves do unblock, so the check is not vacuous."""
    from pipeline.baseline.planner import _Planner

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-d0.35-f0.200-compact-01"]
    p = spec.problem
    pl = _Planner(p, spec.params, None, 36, 100.0)
    P, r = np.array(p.starts, dtype=float), np.array(p.robot_start, dtype=float)
    f = pl.robot_field(P, r)
    skipped = unblocked = walled = 0
    for j in pl.remaining(P):
        for k in [*pl.blockers(P, j), j]:
            could = k == j or pl._could_place(P, j, k)
            helps = pl._helps(P, j, k)
            placed = pl._placed(P)
            placed[k] = placed[k] and k == j
            after = placed | (np.arange(pl.n) == j)
            walled += could and pl._walls_off(placed, after, P, j, k)  # skipped for walling a part off
            for bm in pl.buffer_moves(P, k, j, f):
                P2 = P.copy()
                P2[k] = bm.tow[-1]
                mv = pl.plan_move(P2, j, pl.robot_field(P2, bm.tow[-1] + bm.offset))
                assert could or mv is None, (j, k)
                ok = mv is not None and pl._peel_ok(P2, j)  # what unblock takes
                assert helps or not ok, (j, k)
                unblocked += ok
            skipped += not helps
    assert skipped and unblocked and walled


def test_a_placement_that_walls_a_part_in_is_refused_before_any_tow_is_searched():
    """Issue 10: walling a part in does not depend on the grasp, so ``plan_move`` refuses such a
    placement before it searches a single tow or checks the robot's escape (it used to find the
    best tow and check the escape first: 4.2 of a 9.75 s run's work). Every other placement is still planned. Checked
    over the buffer moves of every blocker of a fill-0.20 start state; some placements are
    refused this way, so the check is not vacuous."""
    from pipeline.baseline.planner import _Planner

    spec = {r.run_id: r for r in load_study("hard").runs}["n08-d0.35-f0.200-compact-04"]
    p = spec.problem
    pl = _Planner(p, spec.params, None, 36, 100.0)
    tows = []  # tow searches and escape checks: what a refusal used to cost
    search, escape = pl._tow, pl._escape
    pl._tow = lambda *a, **k: tows.append(a[1]) or search(*a, **k)  # type: ignore[method-assign]
    pl._escape = lambda *a, **k: tows.append(a[1]) or escape(*a, **k)  # type: ignore[method-assign]
    P, r = np.array(p.starts, dtype=float), np.array(p.robot_start, dtype=float)
    f = pl.robot_field(P, r)
    refused = planned = 0
    for j in pl.remaining(P):
        for k in pl.blockers(P, j):
            for bm in pl.buffer_moves(P, k, j, f):
                P2 = P.copy()
                P2[k] = bm.tow[-1]
                walls = pl._walls_in(P2, j, pl.G[j])
                del tows[:]
                mv = pl.plan_move(P2, j, pl.robot_field(P2, bm.tow[-1] + bm.offset))
                if walls:
                    assert mv is None and not tows, (j, k)
                    refused += 1
                planned += mv is not None
    assert refused and planned
