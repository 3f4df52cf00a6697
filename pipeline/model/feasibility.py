"""A cheap feasibility check for a towing robot (pure NumPy; no engine import).

A towing robot moves a part only while in contact with it: the robot's centre at distance
c in (rho_i + rho_r, rho_i + rho_r + mate_tol) from the part's centre, clear of every other
part and of the walls. Two facts follow, and each gives a proof of infeasibility:

``start-contact``
    Let F be the largest set of parts each of whose contact circles, at its start, is
    covered by the walls and by the other parts of F at their starts. No part of F can ever
    be mated (the first one would need a free contact point while all of F still sit at
    their starts), so none ever moves: if one of them starts away from its goal, or covers
    another part's goal, the instance cannot be assembled.

``goal-pocket``
    Peel the goal assembly: repeatedly remove a part whose contact circle at its goal is not
    covered by the walls and the goals of the parts still present. If the peel sticks with
    a set R of parts of which one must be towed (starts away from its goal), the instance
    cannot be assembled: the part of R towed last ends its tow in contact at its goal while
    the rest of R sit at theirs, so it had a free contact point there. This is the "goal
    pocket narrower than the robot's diameter" of the issue, generalised to pockets formed
    by several parts and walls.

Both are conservative: a contact direction counts as covered only if it is covered however
the parts sit within ``goal_tol`` of their goals and wherever the robot sits within
``mate_tol`` of contact, and the coverage of the circle is computed exactly (arcs, no
sampling). So a solvable instance is never called infeasible; when nothing is proved the
verdict is ``feasible-unknown`` (the check does not look at corridors or reachability).
The peel also gives a placement order (:func:`goal_peel_order`): the reverse of the order
in which parts come off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

INFEASIBLE = "infeasible"
UNKNOWN = "feasible-unknown"
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Verdict:
    """``verdict``: ``infeasible`` or ``feasible-unknown``; ``check``: the check that proved it
    (``start-contact``, ``goal-pocket``; empty when nothing is proved); ``parts``: the parts
    involved; ``detail``: a sentence."""

    verdict: str
    check: str = ""
    parts: tuple[int, ...] = ()
    detail: str = ""

    @property
    def infeasible(self) -> bool:
        return self.verdict == INFEASIBLE


def _disk_arc(p: np.ndarray, c: float, o: np.ndarray, rb: float) -> tuple[float, float] | None:
    """Directions theta with |p + c u(theta) - o| < rb: an open arc (centre, half-width),
    half-width >= pi meaning the whole circle, None if empty."""
    if rb <= 0:
        return None
    dx, dy = o[0] - p[0], o[1] - p[1]
    D = math.hypot(dx, dy)
    if D + c < rb:
        return (0.0, math.pi + 1.0)
    if D == 0.0:
        return None if c >= rb else (0.0, math.pi + 1.0)
    kappa = (c * c + D * D - rb * rb) / (2.0 * c * D)
    if kappa >= 1.0:
        return None
    if kappa <= -1.0:
        return (0.0, math.pi + 1.0)
    return (math.atan2(dy, dx), math.acos(kappa))


def _wall_arcs(p: np.ndarray, c: float, box: np.ndarray, rho_r: float, slack: float) -> list[tuple[float, float]]:
    """Directions whose contact point puts the robot into a wall (by more than ``slack``)."""
    arcs = []
    # (outward normal angle, distance from p to the robot's limit along it)
    limits = ((math.pi, p[0] - (box[0] + rho_r - slack)), (0.0, (box[1] - rho_r + slack) - p[0]),
              (-math.pi / 2, p[1] - (box[2] + rho_r - slack)), (math.pi / 2, (box[3] - rho_r + slack) - p[1]))
    for ang, room in limits:
        # blocked where c cos(theta - ang) > room
        kappa = room / c
        if kappa >= 1.0:
            continue
        if kappa <= -1.0:
            arcs.append((0.0, math.pi + 1.0))
        else:
            arcs.append((ang, math.acos(kappa)))
    return arcs


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


_SAMPLES = np.linspace(-math.pi, math.pi, 720, endpoint=False)


def _covers_circle(arcs: list[tuple[float, float]]) -> bool:
    """Whether a union of open arcs provably covers the whole circle (the exact test of
    ``free_directions``, without its sampling)."""
    if not arcs:
        return False
    if any(hw >= math.pi for _, hw in arcs):
        return True
    ctr = np.array([a for a, _ in arcs])
    hw = np.array([w for _, w in arcs])
    ends = np.concatenate([ctr - hw, ctr + hw])
    # strictly inside another arc, by more than rounding (conservative: fewer proofs)
    inside = np.abs(((ends[:, None] - ctr[None, :]) + math.pi) % TWO_PI - math.pi) < hw[None, :] - 1e-9
    m = len(arcs)
    inside[np.arange(2 * m), np.r_[np.arange(m), np.arange(m)]] = False
    return bool(inside.any(axis=1).all())


def free_directions(arcs: list[tuple[float, float]]) -> float:
    """How much of the circle a union of open arcs (centre, half-width) leaves free, in
    radians (sampled on 720 directions); 0 only if the arcs provably cover the whole circle.

    The proof is exact: a union of open arcs misses some direction if and only if some arc's
    endpoint lies in no arc's interior (the uncovered set is closed, so if non-empty it holds
    a boundary point). A free set too narrow for the samples is returned as 1e-300.
    """
    if not arcs:
        return TWO_PI
    if _covers_circle(arcs):
        return 0.0
    ctr = np.array([a for a, _ in arcs])
    hw = np.array([w for _, w in arcs])
    covered = (np.abs(((_SAMPLES[:, None] - ctr[None, :]) + math.pi) % TWO_PI - math.pi) < hw[None, :]).any(axis=1)
    free = float((~covered).sum()) * TWO_PI / _SAMPLES.size
    return free if free > 0.0 else 1e-300


def _contact_arcs(i: int, pos: np.ndarray, radii: np.ndarray, present: np.ndarray, box: np.ndarray,
                  rho_r: float, part_slack: float, wall_slack: float, mate_tol: float) -> list[tuple[float, float]]:
    c0 = radii[i] + rho_r
    arcs = _wall_arcs(pos[i], c0, box, rho_r, wall_slack + mate_tol)
    for j in np.flatnonzero(present):
        if j == i:
            continue
        arc = _disk_arc(pos[i], c0, pos[j], rho_r + radii[j] - part_slack - mate_tol)
        if arc is not None:
            arcs.append(arc)
    return arcs


def contact_freedom(i: int, pos: np.ndarray, radii: np.ndarray, present: np.ndarray, box: np.ndarray,
                    rho_r: float, part_slack: float, wall_slack: float, mate_tol: float) -> float:
    """Largest free arc of contact directions of part i at pos[i] among the ``present`` parts."""
    return free_directions(_contact_arcs(i, pos, radii, present, box, rho_r, part_slack, wall_slack, mate_tol))


def has_contact(i: int, pos: np.ndarray, radii: np.ndarray, present: np.ndarray, box: np.ndarray,
                rho_r: float, part_slack: float, wall_slack: float, mate_tol: float) -> bool:
    """``contact_freedom(...) > 0``, decided exactly and without sampling the circle."""
    return not _covers_circle(_contact_arcs(i, pos, radii, present, box, rho_r, part_slack, wall_slack, mate_tol))


def goal_peel_left(problem, goal_tol: float = 0.05, mate_tol: float = 0.02) -> np.ndarray:
    """The parts ``goal_peel_order`` leaves, found faster: removing a part only frees the others,
    so peeling any free part each round reaches the same fixed set as peeling the widest."""
    present = np.ones(problem.n_parts, dtype=bool)
    changed = True
    while changed and present.any():
        changed = False
        for i in np.flatnonzero(present).tolist():
            if has_contact(i, problem.goals, problem.radii, present, problem.box, problem.robot_radius,
                           2.0 * goal_tol + 1e-9, goal_tol + 1e-9, mate_tol):
                present[i] = False
                changed = True
    return present


def frozen_parts(problem, mate_tol: float = 0.02) -> np.ndarray:
    """The largest set of parts that can never be mated (see ``start-contact``)."""
    n = problem.n_parts
    F = np.ones(n, dtype=bool)
    changed = True
    while changed:
        changed = False
        for i in np.flatnonzero(F).tolist():
            if has_contact(i, problem.starts, problem.radii, F, problem.box, problem.robot_radius,
                           1e-9, 1e-9, mate_tol):
                F[i] = False
                changed = True
    return F


def goal_peel_order(problem, goal_tol: float = 0.05, mate_tol: float = 0.02) -> tuple[list[int], np.ndarray]:
    """Peel the goal assembly, widest free contact arc first. Returns (the parts in the order
    they came off, the mask of the parts left when it stuck). Placing the parts in the reverse
    of that order leaves each one a free contact point at its goal when it is placed."""
    n = problem.n_parts
    present = np.ones(n, dtype=bool)
    order: list[int] = []
    while present.any():
        best, arg = 0.0, -1
        for i in np.flatnonzero(present).tolist():
            f = contact_freedom(i, problem.goals, problem.radii, present, problem.box, problem.robot_radius,
                                2.0 * goal_tol + 1e-9, goal_tol + 1e-9, mate_tol)
            if f > best:
                best, arg = f, i
        if arg < 0:
            break
        order.append(int(arg))
        present[arg] = False
    return order, present


def feasibility(problem, goal_tol: float = 0.05, mate_tol: float = 0.02) -> Verdict:
    """Try to prove the instance infeasible for a towing robot; see the module docstring."""
    at_goal = np.linalg.norm(problem.starts - problem.goals, axis=1) <= goal_tol
    F = frozen_parts(problem, mate_tol)
    stuck = np.flatnonzero(F & ~at_goal)
    if stuck.size:
        return Verdict(INFEASIBLE, "start-contact", tuple(int(i) for i in stuck),
                       f"part {int(stuck[0])} has no contact point the robot could reach at its start")
    for j in np.flatnonzero(~F):
        gap = np.linalg.norm(problem.starts[F] - problem.goals[j], axis=1) - problem.radii[F] - problem.radii[j]
        if gap.size and gap.min() < -goal_tol:
            return Verdict(INFEASIBLE, "start-contact", (int(j),),
                           f"part {int(j)}'s goal is covered by a part that can never be moved")
    left = goal_peel_left(problem, goal_tol, mate_tol)
    if (left & ~at_goal).any():
        parts = tuple(int(i) for i in np.flatnonzero(left))
        return Verdict(INFEASIBLE, "goal-pocket", parts,
                       f"parts {', '.join(map(str, parts))} enclose each other's goals: none of them "
                       "could be the last placed (no room for the robot beside it)")
    return Verdict(UNKNOWN)
