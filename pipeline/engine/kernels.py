"""Compiled kernels: the navigation functions, the integrator and the hybrid automaton.

Everything that runs once per integration step lives here, in one module, so that numba's
on-disk cache is invalidated whenever any of it changes (numba only watches the file of the
function it compiled). Nothing outside :mod:`pipeline.engine` needs to know this is compiled;
:mod:`pipeline.engine.potentials` holds plain-NumPy definitions the tests hold these against.

Notation follows Bozma & Koditschek (1995): ``b`` part centres, ``d`` goals, ``rho`` radii,
``r`` the robot, ``rho_r`` its radius. All potentials are used in log space,
``F = k log(gamma) - sum log(clearance factors)``: the same critical points and descent
directions as the paper's quotients, without ever forming beta (up to 1e57).
"""

from __future__ import annotations

import math
import sys
from typing import NamedTuple

import numpy as np
from numba import njit


def start_numba() -> None:
    """Let numba load its typing registries without probing for BLAS.

    The first compile or cache load of any kernel imports ``numba.np.arraymath``, whose BLAS
    probe imports ``scipy.linalg`` for ``np.dot`` and the like: 0.3-0.4 s of every process
    that runs the engine, a third of a worker's start. No kernel here uses BLAS, so the probe
    is told there is none (numba then refuses ``np.dot`` in a kernel, saying SciPy is
    missing). Where SciPy's linear algebra is already loaded, the probe is free and runs.
    Numba's cffi support is left out the same way.
    """
    if "numba.np.arraymath" in sys.modules or "scipy.linalg.cython_blas" in sys.modules:
        return
    sys.modules["scipy.linalg.cython_blas"] = None  # type: ignore[assignment]  # import fails: no BLAS
    # likewise numba's cffi support (no kernel calls a cffi function): cffi's C parser is 20-25 ms
    # of the first kernel load; cffi itself stays importable for anything else in the process
    cffi_there = "cffi" in sys.modules
    if not cffi_there:
        sys.modules["cffi"] = None  # type: ignore[assignment]
    try:
        import numba.core.typing.cffi_utils  # noqa: F401
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules["scipy.linalg.cython_blas"]
        if not cffi_there:
            del sys.modules["cffi"]

# Automaton modes (the paper's s in {next-part, mate-part, move-part}) plus a terminal state.
MODE_NEXT = 0
MODE_MATE = 1
MODE_MOVE = 2
MODE_DONE = 3
# Segment kinds of _segment that are not automaton modes (their rows are logged as the mode
# named): the robot alone driven to a point, the sequenced executive's waypoints (mate-part);
# move-part toward a waypoint G[m] that ends on arrival within k2 of it (move-part).
SEG_GOTO = 4
SEG_TOW = 5

# Why a transition fired (events table `reason`).
R_START = 0  # the run begins in next-part
R_SELECTED = 1  # next-part picked the part: argmax_m |D_m phi| over non-tabu parts
R_MATED = 2  # mate-part reached contact (gap < mate_tol)
R_MATE_BLOCKED = 3  # mate-part stopped at a critical point away from the part -> tabu
R_MOVE_BLOCKED = 4  # move-part stopped after really moving the part -> tabu cleared
R_MOVE_NO_PROGRESS = 5  # move-part stopped without real progress -> tabu
R_ASSEMBLED = 6  # every part within goal_tol of its goal
R_FIXED_POINT = 7  # every part tabu: the game is at a fixed point
R_SWITCH_BUDGET = 8  # the switch budget is spent
R_STEP_BUDGET = 9  # the integration-step budget is spent
R_RELAXED = 10  # fixed point with an annealed k3: k3 lowered, tabu cleared, the game goes on
R_MATE_RETRY = 11  # mate-part blocked: tried again with k2 * k2_retry

# How a continuous segment ended (events table `cause`).
C_NONE = 0
C_CRITICAL = 1  # the error-controlled step fell below h_min: r in N_eps(C)
C_STALLED = 2  # net displacement over stall_window steps below stall_dist
C_CLEARANCE = 3  # the clearance bound left no step of at least h_min
C_CONTACT = 4  # mate-part: the robot reached contact with the part
C_SEGMENT_BUDGET = 5  # max_segment_steps reached
C_NO_GRADIENT = 6  # the gradient vanished or was not finite

# Policy variants (Params.variant): the navigation functions used by every controller.
VARIANT_CORRECTED = 0  # the paper's functions with the fixes of notes/paper.md (default)
VARIANT_PRINTED = 1  # beta_m exactly as printed (robot factor (r-b_i).(b_m-b_i)-rho^2, all i)
VARIANT_BOUNDED = 2  # Rimon-Koditschek bounded form gamma / (gamma^k + beta)^(1/k)

# Next-part rules (Params.next_part).
RULE_STEEPEST = 0  # the paper: argmax_m |D_m phi|
RULE_CLEAR_PATH = 1  # unplaced parts whose straight tow to the goal is clear first, then steepest
RULE_FARTHEST = 2  # the unplaced part farthest from its goal
RULE_ROUND_ROBIN = 3  # unplaced parts in turn, in index order
RULE_NEAREST = 4  # the unplaced part nearest to the robot

INF = np.inf


class Settings(NamedTuple):
    """Everything the automaton reads besides the problem: built from Params by the engine
    (``pipeline.engine.simulate.settings``); the names are Params' own, the codes are above.
    """

    k1: float
    k2: float
    k3: float
    k3_anneal: float
    k3_clear: float
    k2_retry: float
    goal_tol: float
    mate_tol: float
    progress_min: float
    h_init: float
    h_min: float
    h_max: float
    atol: float
    dtol: float
    stall_window: int
    stall_dist: float
    switch_budget: int
    max_steps: int
    max_segment_steps: int
    variant: int  # VARIANT_*
    rule: int  # RULE_*
    log_arc: float
    log_rel: float
    log_all: bool
    pi_budget_switches: int  # switches after which pi_budget is measured


class Summary(NamedTuple):
    """What ``run_automaton`` reports besides the trace and the events (``summary_of`` its array)."""

    termination: int  # R_*: the reason of the terminal event
    steps: int
    switches: int
    robot_path: float
    part_path: float
    t_final: float
    pi_budget: float
    evaluations: int


def summary_of(a: np.ndarray) -> Summary:
    """The named Summary of ``run_automaton``'s summary array (plain Python, not compiled)."""
    return Summary(int(a[0]), int(a[1]), int(a[2]), float(a[3]), float(a[4]), float(a[5]), float(a[6]), int(a[7]))


# --------------------------------------------------------------------------------------
# Navigation functions
# --------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def wall_barrier(
    x: float, y: float, rad: float, box: np.ndarray, value: bool
) -> tuple[float, float, float]:
    """-sum log(distance to wall): keeps the robot and the carried part inside the box.

    Returns (value, d/dx, d/dy); the value is inf outside the box, and 0 inside unless
    ``value`` is asked for (the integrator needs only the gradient: logs are costly).
    """
    w0 = x - box[0] - rad
    w1 = box[1] - x - rad
    w2 = y - box[2] - rad
    w3 = box[3] - y - rad
    if w0 <= 0.0 or w1 <= 0.0 or w2 <= 0.0 or w3 <= 0.0:
        return INF, 0.0, 0.0
    v = -(math.log(w0) + math.log(w1) + math.log(w2) + math.log(w3)) if value else 0.0
    return v, -1.0 / w0 + 1.0 / w1, -1.0 / w2 + 1.0 / w3


@njit(cache=True, nogil=True)
def selection_scores(
    P: np.ndarray, G: np.ndarray, R: np.ndarray, k1: float, scores: np.ndarray
) -> float:
    """Next-part: |D_m log phi(b)| for every part m, phi = gamma^k1 / beta (eq. 5).

    beta is the product over ordered pairs i != j, so each pair's factor appears twice and
    contributes 2 * 2 (b_m - b_j) / c_mj to D_m log beta. Returns log phi.
    """
    n = P.shape[0]
    gam = 0.0
    for i in range(n):
        ex = P[i, 0] - G[i, 0]
        ey = P[i, 1] - G[i, 1]
        gam += ex * ex + ey * ey
    gam = max(gam, 1e-300)
    logbeta = 0.0
    for m in range(n):
        gx = 2.0 * k1 * (P[m, 0] - G[m, 0]) / gam
        gy = 2.0 * k1 * (P[m, 1] - G[m, 1]) / gam
        for j in range(n):
            if j == m:
                continue
            dx = P[m, 0] - P[j, 0]
            dy = P[m, 1] - P[j, 1]
            rho = R[m] + R[j]
            c = dx * dx + dy * dy - rho * rho
            gx -= 4.0 * dx / c
            gy -= 4.0 * dy / c
            logbeta += math.log(c) if c > 0.0 else -INF
        scores[m] = math.sqrt(gx * gx + gy * gy)
    return k1 * math.log(gam) - logbeta


@njit(cache=True, nogil=True)
def mate_potential(
    rx: float,
    ry: float,
    m: int,
    P: np.ndarray,
    R: np.ndarray,
    rho_r: float,
    k2: float,
    box: np.ndarray,
    grad: np.ndarray,
    value: bool = True,
) -> float:
    """Mate-part: log phi_m(r) = k2 log gamma_m - log beta_r + wall barrier (robot).

    gamma_m = c_m^2 with c_m = |r - b_m|^2 - rho_rm^2, and beta_r = prod_i c_i keeps i = m as
    printed (it is a real clearance), so the coefficient of log c_m is 2 k2 - 1.
    Writes the gradient w.r.t. r into ``grad``; returns inf where infeasible.
    """
    grad[0] = 0.0
    grad[1] = 0.0
    F = 0.0
    for i in range(P.shape[0]):
        dx = rx - P[i, 0]
        dy = ry - P[i, 1]
        rho = rho_r + R[i]
        c = dx * dx + dy * dy - rho * rho
        if c <= 0.0:
            return INF
        a = 2.0 * k2 - 1.0 if i == m else -1.0
        if value:
            F += a * math.log(c)
        grad[0] += a * 2.0 * dx / c
        grad[1] += a * 2.0 * dy / c
    wv, wx, wy = wall_barrier(rx, ry, rho_r, box, value)
    grad[0] += wx
    grad[1] += wy
    return F + wv


@njit(cache=True, nogil=True)
def move_potential(
    rx: float,
    ry: float,
    th: float,
    cg: float,
    m: int,
    P: np.ndarray,
    G: np.ndarray,
    R: np.ndarray,
    rho_r: float,
    k3: float,
    box: np.ndarray,
    printed: bool,
    grad: np.ndarray,
    value: bool = True,
) -> float:
    """Move-part: log |psi_m(r, theta)|, psi_m = gamma^k3 / beta_m, b_m = r + c_g (cos, sin).

    gamma is eq. 5 (all parts). Corrected beta_m (default) = prod_{i != m} c^pp_mi c^rp_i with
    the clearance c^rp_i = |r - b_i|^2 - rho_ri^2. ``printed`` uses the paper's robot factor
    (r - b_i).(b_m - b_i) - rho_ri^2 and all i (the i = m factors are constants whose product is
    positive, so they change nothing); its factors may be negative, so the descent direction is
    -sign(psi) grad log|psi| and the sign is folded into ``grad``.

    ``grad`` gets (dF/dr_x, dF/dr_y, dF/ds) in the metric (r, s = c_g theta): dF/dr is the
    explicit r-derivative plus D_{b_m} F (b_m moves with r), dF/ds = (-sin, cos) . D_{b_m} F.
    """
    ct = math.cos(th)
    st = math.sin(th)
    bx = rx + cg * ct
    by = ry + cg * st
    n = P.shape[0]
    gam = 0.0
    for i in range(n):
        if i == m:
            ex = bx - G[i, 0]
            ey = by - G[i, 1]
        else:
            ex = P[i, 0] - G[i, 0]
            ey = P[i, 1] - G[i, 1]
        gam += ex * ex + ey * ey
    gam = max(gam, 1e-300)
    # D_{b_m} F and the explicit D_r F
    gbx = 2.0 * k3 * (bx - G[m, 0]) / gam
    gby = 2.0 * k3 * (by - G[m, 1]) / gam
    grx = 0.0
    gry = 0.0
    F = k3 * math.log(gam) if value else 0.0
    sign = 1.0
    for i in range(n):
        if i == m:
            continue
        dx = bx - P[i, 0]
        dy = by - P[i, 1]
        rho = R[m] + R[i]
        c = dx * dx + dy * dy - rho * rho
        if c <= 0.0:
            return INF
        if value:
            F -= math.log(c)
        gbx -= 2.0 * dx / c
        gby -= 2.0 * dy / c
        ux = rx - P[i, 0]
        uy = ry - P[i, 1]
        rho = rho_r + R[i]
        if printed:
            f = ux * dx + uy * dy - rho * rho
            if f == 0.0:
                return INF
            if f < 0.0:
                sign = -sign
            if value:
                F -= math.log(abs(f))
            grx -= dx / f
            gry -= dy / f
            gbx -= ux / f
            gby -= uy / f
        else:
            c = ux * ux + uy * uy - rho * rho
            if c <= 0.0:
                return INF
            if value:
                F -= math.log(c)
            grx -= 2.0 * ux / c
            gry -= 2.0 * uy / c
    wv, wx, wy = wall_barrier(rx, ry, rho_r, box, value)
    F += wv
    grx += wx
    gry += wy
    wv, wx, wy = wall_barrier(bx, by, R[m], box, value)
    F += wv
    gbx += wx
    gby += wy
    if F == INF:
        return INF
    grad[0] = sign * (grx + gbx)
    grad[1] = sign * (gry + gby)
    grad[2] = sign * (-st * gbx + ct * gby)
    return F


@njit(cache=True, nogil=True)
def point_potential(
    rx: float,
    ry: float,
    qx: float,
    qy: float,
    P: np.ndarray,
    R: np.ndarray,
    rho_r: float,
    k: float,
    box: np.ndarray,
    grad: np.ndarray,
    value: bool = True,
) -> float:
    """Drive the robot to a point q: log phi_q(r) = k log |r - q|^2 - sum_i log c_i + wall barrier,
    c_i = |r - b_i|^2 - rho_ri^2 (every part an obstacle, none mated).

    The mate-part function with the part's clearance replaced by the squared distance to q: a
    navigation function with a point goal (Rimon-Koditschek), used for waypoints of the robot.
    Writes the gradient w.r.t. r into ``grad``; returns inf where infeasible.
    """
    dx = rx - qx
    dy = ry - qy
    d2 = max(dx * dx + dy * dy, 1e-300)
    grad[0] = 2.0 * k * dx / d2
    grad[1] = 2.0 * k * dy / d2
    F = k * math.log(d2) if value else 0.0
    for i in range(P.shape[0]):
        ux = rx - P[i, 0]
        uy = ry - P[i, 1]
        rho = rho_r + R[i]
        c = ux * ux + uy * uy - rho * rho
        if c <= 0.0:
            return INF
        if value:
            F -= math.log(c)
        grad[0] -= 2.0 * ux / c
        grad[1] -= 2.0 * uy / c
    wv, wx, wy = wall_barrier(rx, ry, rho_r, box, value)
    grad[0] += wx
    grad[1] += wy
    return F + wv


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def disk_clearance(
    x: float, y: float, rad: float, P: np.ndarray, R: np.ndarray, skip1: int, skip2: int,
    box: np.ndarray,
) -> float:
    """Smallest gap between a disk at (x, y) and every part but skip1/skip2, and the walls."""
    c = min(x - box[0], box[1] - x, y - box[2], box[3] - y) - rad
    for i in range(P.shape[0]):
        if i == skip1 or i == skip2:
            continue
        dx = x - P[i, 0]
        dy = y - P[i, 1]
        g = math.sqrt(dx * dx + dy * dy) - rad - R[i]
        if g < c:
            c = g
    return c


@njit(cache=True, nogil=True)
def min_clearance(rx: float, ry: float, rho_r: float, P: np.ndarray, R: np.ndarray,
                  mated: int, box: np.ndarray) -> float:
    """The safety margin of a state: min gap over part pairs, robot-part pairs (except the
    mated part) and body-wall pairs. Negative means the safety property is violated.
    """
    c = disk_clearance(rx, ry, rho_r, P, R, mated, -1, box)
    n = P.shape[0]
    for i in range(n):
        c = min(c, min(P[i, 0] - box[0], box[1] - P[i, 0], P[i, 1] - box[2],
                       box[3] - P[i, 1]) - R[i])
        for j in range(i + 1, n):
            dx = P[i, 0] - P[j, 0]
            dy = P[i, 1] - P[j, 1]
            c = min(c, math.sqrt(dx * dx + dy * dy) - R[i] - R[j])
    return c


@njit(cache=True, nogil=True)
def assembly_error(P: np.ndarray, G: np.ndarray) -> float:
    """|b - d| in R^{2N}: the paper's positioning inaccuracy pi."""
    s = 0.0
    for i in range(P.shape[0]):
        ex = P[i, 0] - G[i, 0]
        ey = P[i, 1] - G[i, 1]
        s += ex * ex + ey * ey
    return math.sqrt(s)


@njit(cache=True, nogil=True)
def max_part_error(P: np.ndarray, G: np.ndarray) -> float:
    e = 0.0
    for i in range(P.shape[0]):
        ex = P[i, 0] - G[i, 0]
        ey = P[i, 1] - G[i, 1]
        e = max(e, math.sqrt(ex * ex + ey * ey))
    return e


# --------------------------------------------------------------------------------------
# Trace buffers (grown by doubling; numba has no list of arrays worth using here)
# --------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _grow(buf: np.ndarray, n: int) -> np.ndarray:
    if n < buf.shape[0]:
        return buf
    new = np.empty((buf.shape[0] * 2, buf.shape[1]))
    new[: buf.shape[0]] = buf
    return new


@njit(cache=True, nogil=True)
def _log_state(buf, n, step, t, mode, active, rx, ry, P, F, clear):
    buf = _grow(buf, n)
    buf[n, 0] = step
    buf[n, 1] = t
    buf[n, 2] = mode
    buf[n, 3] = active
    buf[n, 4] = rx
    buf[n, 5] = ry
    k = 6
    for i in range(P.shape[0]):
        buf[n, k] = P[i, 0]
        buf[n, k + 1] = P[i, 1]
        k += 2
    buf[n, k] = F
    buf[n, k + 1] = clear
    return buf, n + 1


@njit(cache=True, nogil=True)
def _log_event(buf, n, step, t, frm, to, part, reason, cause):
    buf = _grow(buf, n)
    buf[n, 0] = step
    buf[n, 1] = t
    buf[n, 2] = frm
    buf[n, 3] = to
    buf[n, 4] = part
    buf[n, 5] = reason
    buf[n, 6] = cause
    return buf, n + 1


# --------------------------------------------------------------------------------------
# One continuous segment: mate-part or move-part, integrated until it ends
# --------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _potential(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, value):
    if mode == MODE_MATE:
        F = mate_potential(x[0], x[1], m, P, R, rho_r, k2, box, grad, value)
    elif mode == SEG_GOTO:
        F = point_potential(x[0], x[1], G[0, 0], G[0, 1], P, R, rho_r, k2, box, grad, value)
    else:
        F = move_potential(x[0], x[1], x[2], cg, m, P, G, R, rho_r, k3, box, variant == VARIANT_PRINTED,
                           grad, value)
    if variant == VARIANT_BOUNDED and value and math.isfinite(F):
        return _bounded_log(F, k3 if mode == MODE_MOVE else k2)
    return F


@njit(cache=True, inline="always")
def _bounded_log(F: float, k: float) -> float:
    """Log of gamma / (gamma^k + beta)^(1/k) from F = log(gamma^k / beta).

    The bounded form is (phi / (1 + phi))^(1/k) of the unbounded phi = gamma^k / beta: a
    monotone transform, so its level sets and normalised descent directions are the same.
    """
    return (F - (F + math.log1p(math.exp(-F)) if F > 0 else math.log1p(math.exp(F)))) / k


@njit(cache=True, inline="always")
def _bounded_scale(F: float, k: float) -> float:
    """D log(bounded) / d F = 1 / (k (1 + e^F)): the factor on the unbounded gradient.

    It underflows to 0 where F > ~745: there the bounded form has no usable gradient in
    float64 and the controller is blocked (the one place the variants differ).
    """
    if F > 745.0:
        return 0.0
    return 1.0 / (k * (1.0 + math.exp(F)))


@njit(cache=True, inline="always")
def _direction(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, d):
    """Unit descent direction of the active potential; returns (F, ok), F = 0 where feasible
    (the value itself is computed only for logged rows, and for the bounded variant).
    """
    bounded = variant == VARIANT_BOUNDED
    F = _potential(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, VARIANT_CORRECTED if bounded else variant,
                   grad, bounded)
    nd = 3 if mode == MODE_MOVE else 2
    if bounded and math.isfinite(F):
        sc = _bounded_scale(F, k3 if mode == MODE_MOVE else k2)
        for k in range(nd):
            grad[k] *= sc
    nrm = 0.0
    for k in range(nd):
        nrm += grad[k] * grad[k]
    nrm = math.sqrt(nrm)
    if not (nrm > 0.0) or not math.isfinite(nrm) or not math.isfinite(F):
        return F, False
    for k in range(nd):
        d[k] = -grad[k] / nrm
    if nd == 2:
        d[2] = 0.0
    return F, True


@njit(cache=True, nogil=True)
def _segment(mode, m, r, P, G, R, rho_r, box, s, k2, k3, cg, th0, step0, t0, trace, nt, stats):
    """Integrate the normalised gradient flow x' = -grad F / |grad F| of one controller.

    Mate-part: x = r. Move-part: x = (r, theta), the metric (r, c_g theta). Goto
    (``SEG_GOTO``, the sequenced executive's waypoints): x = r descends
    :func:`point_potential` toward the point G[0] with exponent k2 and arrives (cause
    C_CONTACT) within ``cg`` of it; m is -1 and its rows are logged as mate-part. Tow
    (``SEG_TOW``): move-part that arrives (cause C_CONTACT) when part m is within ``k2`` of
    G[m] (move-part has no k2), logged as move-part. An embedded
    Euler/Heun pair controls the step: the local error is estimated as
    h/2 |d(x + h d(x)) - d(x)| and kept below ``atol``, and the turn of the direction over
    the step below ``dtol``. The Heun point is kept (local extrapolation): averaging the
    two directions cancels the step-to-step zig-zag an Euler point keeps in stiff valleys,
    which would otherwise inflate the path-length metrics. The direction at the new point
    is reused by the next step: two potential evaluations per accepted step.

    Safety by construction: every step is at most half the clearance of each moving body
    (for the carried part, whose centre moves at most sqrt(2) h, half over sqrt(2)), so no
    point of the motion reaches another body or a wall.

    ``s`` is the Settings; ``k2``/``k3`` are the exponents this segment uses (a retry or an
    annealed k3 differs from the settings'). Mutates r, P (the carried part) and ``stats``
    [robot path, part path, steps, t]; returns (cause, trace, nt).
    """
    variant = s.variant
    h_min = s.h_min
    h_max = s.h_max
    atol = s.atol
    dtol = s.dtol
    stall_window = s.stall_window
    stall_dist = s.stall_dist
    mate_tol = s.mate_tol
    max_segment_steps = s.max_segment_steps
    log_arc = s.log_arc
    log_rel = s.log_rel
    log_all = s.log_all
    lmode = MODE_MATE if mode == SEG_GOTO else MODE_MOVE if mode == SEG_TOW else mode  # as logged
    tow = mode == SEG_TOW
    arrive = k2 if tow else 0.0
    if tow:
        mode = MODE_MOVE
    x = np.empty(3)
    x[0] = r[0]
    x[1] = r[1]
    x[2] = th0
    d = np.zeros(3)
    d2 = np.zeros(3)
    grad = np.zeros(3)
    xt = np.empty(3)
    F, ok = _direction(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, d)
    if not ok:
        return C_NO_GRADIENT, trace, nt
    h = s.h_init
    step = step0
    t = t0
    nacc = 0
    ring_r = np.empty((stall_window, 2))
    ring_b = np.empty((stall_window, 2))
    # decimation of the logged trace: keep rows where the chord would lose path length
    lr = np.array([r[0], r[1]])
    lb = np.array([P[m, 0], P[m, 1]])
    arc_r = 0.0
    arc_b = 0.0
    sq2 = math.sqrt(2.0)
    cause = C_NONE
    while True:
        if mode == MODE_MATE:
            gap = math.sqrt((x[0] - P[m, 0]) ** 2 + (x[1] - P[m, 1]) ** 2) - rho_r - R[m]
            if gap < mate_tol:
                cause = C_CONTACT
                break
            cl = disk_clearance(x[0], x[1], rho_r, P, R, -1, -1, box)
            hb = 0.5 * cl
        elif mode == SEG_GOTO:
            # arrival: within cg (the arrival radius) of the point G[0]
            if math.sqrt((x[0] - G[0, 0]) ** 2 + (x[1] - G[0, 1]) ** 2) < cg:
                cause = C_CONTACT
                break
            cl = disk_clearance(x[0], x[1], rho_r, P, R, -1, -1, box)
            hb = 0.5 * cl
        else:
            if tow and math.sqrt((P[m, 0] - G[m, 0]) ** 2 + (P[m, 1] - G[m, 1]) ** 2) < arrive:
                cause = C_CONTACT
                break
            clr = disk_clearance(x[0], x[1], rho_r, P, R, m, -1, box)
            clb = disk_clearance(P[m, 0], P[m, 1], R[m], P, R, m, -1, box)
            hb = 0.5 * min(clr, clb / sq2)
        if nacc >= max_segment_steps:
            cause = C_SEGMENT_BUDGET
            break
        h = min(h, h_max)
        # A step limited by clearance may go below h_min: the robot must be able to creep
        # away from the part it has just released (left at the mating gap, < mate_tol).
        # h_min only bounds the steps that error control shrinks (a critical point).
        if hb < 0.01 * h_min:
            cause = C_CLEARANCE
            break
        h = min(h, hb)
        h_floor = min(h_min, hb)
        accepted = False
        fac = 1.0
        Ft = F
        while h >= h_floor:
            for k in range(3):
                xt[k] = x[k] + h * d[k]
            if mode == MODE_MOVE:
                xt[2] = x[2] + h * d[2] / cg
            Ft, okt = _direction(mode, xt, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, d2)
            stats[5] += 1.0
            if not okt or not math.isfinite(Ft):
                h *= 0.5
                continue
            e = 0.0
            for k in range(3):
                e += (d2[k] - d[k]) ** 2
            turn = math.sqrt(e)
            # the local error of the Euler step grows like h^2, the turn of the
            # direction like h: keep both below tolerance (the turn bound stops the
            # flow from zig-zagging along stiff valleys, which would inflate path length)
            grow = 2.0 if turn == 0.0 else min(math.sqrt(atol / (0.5 * h * turn)), dtol / turn)
            if grow >= 1.0:
                # advance with the Heun point: averaging the two directions cancels the
                # oscillating component that the Euler point would keep
                for k in range(3):
                    xt[k] = x[k] + 0.5 * h * (d[k] + d2[k])
                if mode == MODE_MOVE:
                    xt[2] = x[2] + 0.5 * h * (d[2] + d2[2]) / cg
                Ft, okt = _direction(mode, xt, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, d2)
                stats[5] += 1.0
                if not okt or not math.isfinite(Ft):
                    h *= 0.5
                    continue
                accepted = True
                fac = min(2.0, 0.9 * grow)
                break
            h *= max(0.2, 0.9 * grow)
        if not accepted:
            cause = C_CRITICAL
            break
        # accept the Euler point
        ox = x[0]
        oy = x[1]
        obx = P[m, 0]
        oby = P[m, 1]
        for k in range(3):
            x[k] = xt[k]
            d[k] = d2[k]
        F = Ft
        dr = math.sqrt((x[0] - ox) ** 2 + (x[1] - oy) ** 2)
        stats[0] += dr
        arc_r += dr
        if mode == MODE_MOVE:
            P[m, 0] = x[0] + cg * math.cos(x[2])
            P[m, 1] = x[1] + cg * math.sin(x[2])
            db = math.sqrt((P[m, 0] - obx) ** 2 + (P[m, 1] - oby) ** 2)
            stats[1] += db
            arc_b += db
        t += h
        step += 1
        nacc += 1
        h *= fac
        # stall detection over a window of accepted steps
        slot = nacc % stall_window
        if nacc >= stall_window:
            dsr = math.sqrt((x[0] - ring_r[slot, 0]) ** 2 + (x[1] - ring_r[slot, 1]) ** 2)
            dsb = math.sqrt((P[m, 0] - ring_b[slot, 0]) ** 2 + (P[m, 1] - ring_b[slot, 1]) ** 2)
            if max(dsr, dsb) < stall_dist:
                cause = C_STALLED
        ring_r[slot, 0] = x[0]
        ring_r[slot, 1] = x[1]
        ring_b[slot, 0] = P[m, 0]
        ring_b[slot, 1] = P[m, 1]
        # log this step if the chord since the last logged row would lose path length
        chord_r = math.sqrt((x[0] - lr[0]) ** 2 + (x[1] - lr[1]) ** 2)
        chord_b = math.sqrt((P[m, 0] - lb[0]) ** 2 + (P[m, 1] - lb[1]) ** 2)
        if (
            log_all
            or arc_r >= log_arc
            or arc_b >= log_arc
            or arc_r - chord_r > log_rel * arc_r
            or arc_b - chord_b > log_rel * arc_b
            or cause != C_NONE
        ):
            cl = min_clearance(x[0], x[1], rho_r, P, R, m if mode == MODE_MOVE else -1, box)
            F = _potential(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, True)
            trace, nt = _log_state(trace, nt, step, t, lmode, m, x[0], x[1], P, F, cl)
            lr[0] = x[0]
            lr[1] = x[1]
            lb[0] = P[m, 0]
            lb[1] = P[m, 1]
            arc_r = 0.0
            arc_b = 0.0
        if cause != C_NONE:
            break
    r[0] = x[0]
    r[1] = x[1]
    # the segment's last state is always a logged row (events sit on logged steps)
    if nt == 0 or trace[nt - 1, 0] != step:
        cl = min_clearance(x[0], x[1], rho_r, P, R, m if mode == MODE_MOVE else -1, box)
        F = _potential(mode, x, cg, m, P, G, R, rho_r, k2, k3, box, variant, grad, True)
        trace, nt = _log_state(trace, nt, step, t, lmode, m, x[0], x[1], P, F, cl)
    stats[2] = step
    stats[3] = t
    stats[4] = x[2]
    return cause, trace, nt


# --------------------------------------------------------------------------------------
# Next-part rules
# --------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def tow_path_clear(m: int, P: np.ndarray, G: np.ndarray, R: np.ndarray) -> bool:
    """Whether part m could slide straight to its goal: no other part within rho_m + rho_i
    of the segment b_m -> d_m.
    """
    ax, ay = P[m, 0], P[m, 1]
    vx, vy = G[m, 0] - ax, G[m, 1] - ay
    L2 = vx * vx + vy * vy
    for i in range(P.shape[0]):
        if i == m:
            continue
        wx, wy = P[i, 0] - ax, P[i, 1] - ay
        u = 0.0 if L2 == 0.0 else min(1.0, max(0.0, (wx * vx + wy * vy) / L2))
        dx, dy = wx - u * vx, wy - u * vy
        if dx * dx + dy * dy <= (R[m] + R[i]) ** 2:
            return False
    return True


@njit(cache=True, nogil=True)
def select_part(rule: int, P: np.ndarray, G: np.ndarray, R: np.ndarray, r: np.ndarray,
                scores: np.ndarray, tabu: np.ndarray, goal_tol: float, last: int) -> int:
    """The part next-part hands to mate-part, or -1 when every part is tabu (a fixed point).

    ``steepest`` is the paper's rule. The others prefer parts not yet within goal_tol of their
    goal ("unplaced") and fall back to the steepest part once every non-tabu part is placed.
    """
    n = P.shape[0]
    best = -1.0
    m = -1
    for i in range(n):
        if not tabu[i] and scores[i] > best:
            best = scores[i]
            m = i
    if rule == RULE_STEEPEST or m < 0:
        return m
    steepest = m
    m = -1
    best = -INF
    best_clear = False
    for k in range(n):
        i = (last + 1 + k) % n if rule == RULE_ROUND_ROBIN else k
        if tabu[i]:
            continue
        err = math.sqrt((P[i, 0] - G[i, 0]) ** 2 + (P[i, 1] - G[i, 1]) ** 2)
        if err <= goal_tol:
            continue
        if rule == RULE_ROUND_ROBIN:
            return i
        if rule == RULE_FARTHEST:
            key = err
        elif rule == RULE_NEAREST:
            key = -math.sqrt((P[i, 0] - r[0]) ** 2 + (P[i, 1] - r[1]) ** 2)
        else:  # RULE_CLEAR_PATH: parts with a clear straight tow first, steepest among them
            clear = tow_path_clear(i, P, G, R)
            if clear and not best_clear:
                best = -INF
                best_clear = True
            elif best_clear and not clear:
                continue
            key = scores[i]
        if key > best:
            best = key
            m = i
    return m if m >= 0 else steepest


# --------------------------------------------------------------------------------------
# The hybrid automaton (section 2.2-2.3): next-part -> mate-part -> move-part -> next-part
# --------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def run_automaton(
    box: np.ndarray, rho_r: float, r0: np.ndarray, R: np.ndarray, P0: np.ndarray, G: np.ndarray, s: Settings,
):
    """Run one assembly to termination.

    Returns (trace, events, summary): ``summary_of(summary)`` names it; trace rows are [step, t, mode, active, robot_x,
    robot_y, part_x/part_y for each part..., active potential, min clearance]; event rows
    are [step, t, from_mode, to_mode, part, reason, cause] (pipeline.trajectory names both).

    Tabu rule (needed for termination: next-part depends on b alone, so a failed mate would
    be retried forever): a part whose mate failed, or whose move achieved nothing, is
    excluded until some part really moves; the part just moved is excluded likewise; when
    every part is excluded the game is at a fixed point.
    """
    k1 = s.k1
    k2 = s.k2
    k3 = s.k3
    k2_retry = s.k2_retry
    k3_clear = s.k3_clear
    goal_tol = s.goal_tol
    variant = s.variant
    rule = s.rule
    n = P0.shape[0]
    P = P0.copy()
    r = r0.copy()
    trace = np.empty((4096, 8 + 2 * n))
    events = np.empty((256, 7))
    nt = 0
    ne = 0
    tabu = np.zeros(n, dtype=np.bool_)
    scores = np.zeros(n)
    stats = np.zeros(6)  # robot path, part path, step, t, theta, potential evaluations
    step = 0
    t = 0.0
    switches = 0
    pi_budget = -1.0
    logphi = selection_scores(P, G, R, k1, scores)
    cl = min_clearance(r[0], r[1], rho_r, P, R, -1, box)
    trace, nt = _log_state(trace, nt, 0, 0.0, MODE_NEXT, -1, r[0], r[1], P, logphi, cl)
    events, ne = _log_event(events, ne, 0, 0.0, MODE_NEXT, MODE_NEXT, -1, R_START, C_NONE)
    last_m = -1
    k3c = k3 * s.k3_anneal
    while True:
        # ---- next-part (S1): u = 0, pick the part of steepest descent of phi ----
        if switches == s.pi_budget_switches and pi_budget < 0.0:
            pi_budget = assembly_error(P, G)
        term = -1
        if max_part_error(P, G) <= goal_tol:
            term = R_ASSEMBLED
        elif switches >= s.switch_budget:
            term = R_SWITCH_BUDGET
        elif step >= s.max_steps:
            term = R_STEP_BUDGET
        logphi = selection_scores(P, G, R, k1, scores)
        if variant == VARIANT_BOUNDED:
            sc = _bounded_scale(logphi, k1)
            for i in range(n):
                scores[i] *= sc
            logphi = _bounded_log(logphi, k1)
        m = -1
        if term < 0:
            m = select_part(rule, P, G, R, r, scores, tabu, goal_tol, last_m)
            if m < 0 and k3c > k3:
                # annealed move-part: a deadlock of the goal-greedy psi_m (large k3) is
                # retried with a smaller k3, whose parts move out of each other's way more
                k3c = max(k3, 0.5 * k3c)
                tabu[:] = False
                events, ne = _log_event(events, ne, step, t, MODE_NEXT, MODE_NEXT, -1, R_RELAXED, C_NONE)
                m = select_part(rule, P, G, R, r, scores, tabu, goal_tol, last_m)
            if m < 0:
                term = R_FIXED_POINT
        if term >= 0:
            break  # (the terminal event is logged after the loop: numba mis-types a
            # buffer reassigned in a branch that ends in break)
        switches += 1
        last_m = m
        events, ne = _log_event(events, ne, step, t, MODE_NEXT, MODE_MATE, m, R_SELECTED, C_NONE)
        # ---- mate-part (S2): descend phi_m with the robot ----
        cause, trace, nt = _segment(MODE_MATE, m, r, P, G, R, rho_r, box, s, k2, k3c, 1.0, 0.0, step, t,
                                    trace, nt, stats)
        step = int(stats[2])
        t = stats[3]
        if cause != C_CONTACT and k2_retry != 1.0:
            # a blocked mate is often a spurious minimum of phi_m behind other parts; a
            # larger k2 flattens the obstacle terms relative to the goal (Rimon-Koditschek:
            # large enough k makes phi_m a navigation function), so try once more with it
            events, ne = _log_event(events, ne, step, t, MODE_MATE, MODE_MATE, m, R_MATE_RETRY, cause)
            cause, trace, nt = _segment(MODE_MATE, m, r, P, G, R, rho_r, box, s, k2 * k2_retry, k3c, 1.0, 0.0,
                                        step, t, trace, nt, stats)
            step = int(stats[2])
            t = stats[3]
        if cause != C_CONTACT:
            tabu[m] = True
            events, ne = _log_event(events, ne, step, t, MODE_MATE, MODE_NEXT, m, R_MATE_BLOCKED, cause)
            continue
        events, ne = _log_event(events, ne, step, t, MODE_MATE, MODE_MOVE, m, R_MATED, cause)
        # ---- move-part (S3): descend psi_m on (r, theta) with part m in tow ----
        cg = math.sqrt((P[m, 0] - r[0]) ** 2 + (P[m, 1] - r[1]) ** 2)
        th = math.atan2(P[m, 1] - r[1], P[m, 0] - r[0])
        sx = P[m, 0]
        sy = P[m, 1]
        err0 = math.sqrt((sx - G[m, 0]) ** 2 + (sy - G[m, 1]) ** 2)
        # goal-greedy when nothing stands between the part and its goal: the obstacle
        # terms of psi_m then only hold the part back, so weigh the goal more
        k3m = k3c * k3_clear if k3_clear != 1.0 and tow_path_clear(m, P, G, R) else k3c
        cause, trace, nt = _segment(MODE_MOVE, m, r, P, G, R, rho_r, box, s, k2, k3m, cg, th, step, t,
                                    trace, nt, stats)
        step = int(stats[2])
        t = stats[3]
        moved = math.sqrt((P[m, 0] - sx) ** 2 + (P[m, 1] - sy) ** 2)
        if moved > min(s.progress_min, 0.5 * err0):
            tabu[:] = False
            tabu[m] = True
            events, ne = _log_event(events, ne, step, t, MODE_MOVE, MODE_NEXT, m, R_MOVE_BLOCKED, cause)
        else:
            tabu[m] = True
            events, ne = _log_event(events, ne, step, t, MODE_MOVE, MODE_NEXT, m, R_MOVE_NO_PROGRESS, cause)
    events, ne = _log_event(events, ne, step, t, MODE_NEXT, MODE_DONE, last_m, term, C_NONE)
    # the terminal state, logged in next-part/done so the final mode change is on a row
    cl = min_clearance(r[0], r[1], rho_r, P, R, -1, box)
    if trace[nt - 1, 0] == step:
        nt -= 1  # replace the segment's last row by the terminal one (same state)
    trace, nt = _log_state(trace, nt, step, t, MODE_DONE, -1, r[0], r[1], P, logphi, cl)
    if pi_budget < 0.0:
        pi_budget = assembly_error(P, G)
    # an array, made a Summary by ``summary_of`` outside: numba boxing a namedtuple segfaults when
    # a Ctrl-C is pending as the kernel returns (an array boxes without calling Python)
    summary = np.empty(8)
    summary[0] = events[ne - 1, 5]
    summary[1] = step
    summary[2] = switches
    summary[3] = stats[0]
    summary[4] = stats[1]
    summary[5] = t
    summary[6] = pi_budget
    summary[7] = stats[5]
    return trace[:nt].copy(), events[:ne].copy(), summary
