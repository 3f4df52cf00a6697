"""Random problems graded by the packing density of the goal assembly.

Density is the fraction of the goal's enclosing disk covered by the parts,
sum(rho_i^2) / R^2 with R the radius of the smallest disk about the goals' centroid that
holds every goal disk: 1 is impossible, ~0.3 is loose, ~0.55 is about as tight as random
sequential packing reaches. It grades difficulty independently of N, where the paper's beta
grows with N.

A generated study file looks like::

    name: generated
    robot: {radius: 3.0}
    generate:
      n_parts: [4, 8, 12]
      radius: [2.5, 5.0]       # radii uniform in this range
      density: [0.30, 0.45]
      instances: 5             # per (n_parts, density)
      seed: 7
      fill: 0.044              # part area / workspace area (the paper's study: 0.044)
    params: {k3: 24}

Two more dimensions (issue 10): ``fill`` may be a list, and ``layout`` (one name or a list)
says where the goals go: ``compact`` (a cluster at the goal density, as above) or
``scattered`` (uniform over the workspace, non-overlapping, as rearrangement benchmarks
use; ``density`` does not apply). With a ``layout`` key the workspace is sized so that the
fill is hit exactly; a cell that cannot be placed at that fill (a compact cluster wider than
the box, starts or goals that do not fit) is an InputError naming the cell. Without it the
box is widened, as before, when the cluster needs room (legacy studies keep their instances).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.errors import InputError
from pipeline.model.paper import random_configuration
from pipeline.model.problem import Problem


def goal_density(goals: np.ndarray, radii: np.ndarray) -> float:
    """sum(rho^2) / R^2, R the radius of the disk about the centroid holding every goal disk."""
    c = goals.mean(axis=0)
    R = float((np.linalg.norm(goals - c, axis=1) + radii).max())
    return float((radii**2).sum() / R**2)


def packed_goals(rng: np.random.Generator, radii: np.ndarray, density: float, centre: np.ndarray,
                 tries: int = 200) -> np.ndarray:
    """Goal positions of exactly ``density``: random sequential packing in the disk of that
    density (largest part first), then scaled about the centroid to hit the target.
    """
    from scipy.optimize import brentq  # here, not at import: scipy.optimize costs ~0.3 s to load

    if not 0 < density < 0.8:
        raise InputError(f"density {density}: must be in (0, 0.8)")
    Rc = math.sqrt((radii**2).sum() / density)
    order = np.argsort(radii)[::-1]
    n = len(radii)
    if n == 1:  # one disk fills its own enclosing disk: density is 1 whatever is asked
        return centre[None, :].copy()
    for _ in range(tries):
        pos = np.full((n, 2), np.nan)
        ok = True
        for i in order:
            for _ in range(2000):
                a = rng.uniform(0, 2 * math.pi)
                rad = (Rc - radii[i]) * math.sqrt(rng.uniform(0, 1))
                p = centre + rad * np.array([math.cos(a), math.sin(a)])
                placed = ~np.isnan(pos[:, 0])
                if np.all(np.linalg.norm(pos[placed] - p, axis=1) > radii[placed] + radii[i] + 1e-6):
                    pos[i] = p
                    break
            else:
                ok = False
                break
        if not ok:
            continue
        # scale about the centroid to the exact density: up only widens the gaps; down is
        # allowed until the closest pair would come within 1 % of touching
        c = pos.mean(axis=0)

        def f(s: float, pos: np.ndarray = pos, c: np.ndarray = c) -> float:
            return goal_density(c + s * (pos - c), radii) - density

        if f(1.0) >= 0:
            s = brentq(f, 1.0, 100.0, xtol=1e-13)
        else:
            dist = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(n) * 1e300
            s_min = 1.01 * float(((radii[:, None] + radii[None]) / dist).max()) if n > 1 else 1e-6
            if s_min >= 1.0 or f(s_min) < 0:
                continue  # this packing cannot be made that dense: draw another
            s = brentq(f, s_min, 1.0, xtol=1e-13)
        pos = c + s * (pos - c)
        return pos - pos.mean(axis=0) + centre
    raise InputError(f"density {density}: could not pack {n} parts of these radii this tightly; "
                     "try a lower density")


LAYOUTS = ("compact", "scattered")


def workspace_fill(problem: Problem) -> float:
    """Part area / workspace area."""
    b = problem.box
    return float(math.pi * (problem.radii**2).sum() / ((b[1] - b[0]) * (b[3] - b[2])))


def scattered_goals(rng: np.random.Generator, radii: np.ndarray, box: np.ndarray, robot_start: np.ndarray,
                    robot_radius: float, margin: float) -> np.ndarray:
    """Goals uniform over the workspace, every gap (goal-goal, goal-wall, goal-robot start)
    at least ``margin``: the rearrangement benchmarks' layout."""
    try:
        return random_configuration(rng, radii, box, robot_start, robot_radius, margin)
    except InputError:
        raise InputError("cannot scatter the goals without overlap: the workspace is too full") from None


def generate_problem(
    rng: np.random.Generator,
    n_parts: int,
    radius_range: tuple[float, float] = (2.5, 5.0),
    density: float = 0.4,
    robot_radius: float = 3.0,
    fill: float = 0.044,
    margin: float = 1.0,
    name: str = "generated",
    layout: str | None = None,
) -> Problem:
    """A problem of ``n_parts`` parts: radii uniform in ``radius_range``, goals packed at
    ``density`` in the middle of a square workspace whose size keeps the parts' area at
    ``fill`` of it, starts uniform and non-overlapping, the robot in the upper-left corner.

    ``layout``: ``None`` (legacy: compact, the box widened if the cluster needs room, so the
    fill may fall short), ``compact`` (the same cluster, the fill exact, an InputError if the
    cluster does not fit) or ``scattered`` (goals uniform over the box; ``density`` unused).
    """
    if layout is not None and layout not in LAYOUTS:
        raise InputError(f"layout: must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if n_parts < 1:
        raise InputError(f"n_parts: need at least 1, got {n_parts}")
    lo, hi = radius_range
    if not 0 < lo <= hi:
        raise InputError(f"radius: need 0 < min <= max, got {radius_range}")
    if not 0 < fill < 0.5:
        raise InputError(f"fill: must be in (0, 0.5), got {fill}")
    radii = rng.uniform(lo, hi, n_parts)
    side = math.sqrt(math.pi * (radii**2).sum() / fill)
    cluster = 2 * math.sqrt((radii**2).sum() / density) if layout != "scattered" else 0.0
    if layout is None:
        side = max(side, cluster + 4 * robot_radius + 4 * margin)
    elif layout == "compact" and cluster + 2 * margin > side:
        raise InputError(f"cannot place {n_parts} parts at fill {fill:g} with compact goals at density "
                         f"{density:g}: the goal cluster ({cluster:.1f} wide) does not fit the "
                         f"{side:.1f}-wide workspace; lower the fill or raise the density")
    box = np.array([0.0, side, 0.0, side])
    r0 = np.array([robot_radius + margin, side - robot_radius - margin])
    if layout == "scattered":
        goals = scattered_goals(rng, radii, box, r0, robot_radius, margin)
    else:
        goals = packed_goals(rng, radii, density, np.array([side / 2, side / 2]))
        if layout is not None:
            _check_clear_of_robot(goals, radii, r0, robot_radius, n_parts, fill)
    try:
        starts = random_configuration(rng, radii, box, r0, robot_radius, margin)
    except InputError:
        if layout is None:
            raise
        raise InputError(f"cannot place {n_parts} parts at fill {fill:g} ({layout} goals): the starts do "
                         "not fit without overlap; lower the fill") from None
    return Problem(box, robot_radius, r0, radii, starts, goals, name=name)


def _check_clear_of_robot(goals: np.ndarray, radii: np.ndarray, r0: np.ndarray, robot_radius: float,
                          n: int, fill: float) -> None:
    gap = np.linalg.norm(goals - r0, axis=1) - radii - robot_radius
    if gap.min() <= 0:
        raise InputError(f"cannot place {n} parts at fill {fill:g} with compact goals: the goal cluster "
                         "reaches the robot's start; lower the fill")
