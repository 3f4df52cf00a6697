"""Plan discretely, execute reactively (issue 10): the ``sequenced`` method.

The paper's next-part rule asks for the part of steepest descent of phi, and move-part then
descends psi_m whose gamma sums the errors of *all* parts: as N grows the pull on the towed
part weakens and the choice of part wanders. Here a small discrete executive decides *what*
the controllers are asked to do and in what order; every motion still comes from the same
mate-part and move-part controllers through the same integrator
(:func:`pipeline.engine.kernels._segment`, clearance-bounded steps: safety by construction).

- **Order** (Krontiris & Bekris; Gao, Feng & Yu): the goal assembly is peeled from the outside
  (:func:`pipeline.model.feasibility.goal_peel_order`) and the parts are placed in the reverse
  order, so each part has room for the robot beside its goal when it is placed.
- **Dependencies and parking spots**: before part i is towed, every other part whose current
  disk, inflated by the robot's diameter, covers i's goal is first towed to a parking spot,
  chosen then (lazily) near it, clear of every body and of every goal not yet filled.
- **Cost on the part's own error** (``own_error``): move-part descends
  psi = |b_m - target|^(2 k3) / beta_m, the same function with gamma restricted to the towed
  part: the kernel is handed goals equal to the current positions for every other part (they
  do not move, so their errors are zero), and the target (goal or parking spot) for part m.
- **Replanning**: a step that ends short of its target is retried with a larger k2 (mate) or
  k3 (move); a part that keeps failing has the parts nearest its straight tow path parked, and
  is then put back at the end of the queue. The run ends assembled, when every remaining step
  has failed ``seq_attempts`` times (a fixed point), or on the switch or step budget.
- **Routed motions** (``seq_route``, the ``routed`` policy; :class:`_RoutedRun`): the robot
  reaches a part through waypoints of a grid roadmap of its free space
  (:mod:`pipeline.engine.routes`), each reached by a goto segment (a navigation function with a
  point goal, :func:`pipeline.engine.kernels.point_potential`), and mates on the side opposite
  the tow; the part is towed through roadmap waypoints by move-part segments that end on
  arrival (``SEG_TOW``), and pushed into its goal from a staging point outside the goal pocket
  so that the robot ends on the outer side; the next part is the first in the queue whose
  placement leaves every other part a path to its goal and the robot its reach.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from pipeline.engine import kernels as K
from pipeline.engine.routes import Grid, shortcut, shortest_path
from pipeline.engine.simulate import settings, summary_result
from pipeline.model.feasibility import contact_freedom, goal_peel_order
from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.trajectory import RunResult


def _err(P: np.ndarray, G: np.ndarray, i: int) -> float:
    return float(math.hypot(P[i, 0] - G[i, 0], P[i, 1] - G[i, 1]))


def robot_free_space(box: np.ndarray, rho_r: float, pos: np.ndarray, radii: np.ndarray, present: np.ndarray,
                     res: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot's free space among the ``present`` disks on a grid of cell ``res``: (labels of
    its connected components, grid origin). Label 0 is occupied."""
    xs = np.arange(box[0] + rho_r + res / 2, box[1] - rho_r, res)
    ys = np.arange(box[2] + rho_r + res / 2, box[3] - rho_r, res)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    free = np.ones(X.shape, dtype=bool)
    for k in np.flatnonzero(present):
        free &= (X - pos[k, 0]) ** 2 + (Y - pos[k, 1]) ** 2 > (radii[k] + rho_r + 0.1) ** 2
    labels, _ = ndimage.label(free)
    return labels, np.array([xs[0], ys[0]])


def connected_peel_order(problem, goal_tol: float, mate_tol: float) -> list[int]:
    """Like :func:`goal_peel_order`, but a part comes off only if the robot, at a free contact
    point beside its goal, is in the largest component of its free space among the goals still
    present: placing the parts in the reverse order never leaves the robot shut in a pocket of
    the assembly. Falls back to the plain peel when no part qualifies."""
    n = problem.n_parts
    G, R, rho_r, box = problem.goals, problem.radii, problem.robot_radius, problem.box
    res = max(0.25, min(1.0, float(R.min()) / 3))
    present = np.ones(n, dtype=bool)
    order: list[int] = []
    ang = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    U = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    while present.any():
        labels, origin = robot_free_space(box, rho_r, G, R, present, res)
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        main = int(np.argmax(sizes))
        best, arg = 0.0, -1
        for i in np.flatnonzero(present).tolist():
            if contact_freedom(i, G, R, present, box, rho_r, 2 * goal_tol, goal_tol, mate_tol) <= 0:
                continue
            pts = G[i] + (R[i] + rho_r + 0.3) * U
            idx = np.round((pts - origin) / res).astype(int)
            ok = (idx[:, 0] >= 0) & (idx[:, 0] < labels.shape[0]) & (idx[:, 1] >= 0) & (idx[:, 1] < labels.shape[1])
            lab = np.zeros(len(pts), dtype=int)
            lab[ok] = labels[idx[ok, 0], idx[ok, 1]]
            score = float((lab == main).sum())
            if score > best:
                best, arg = score, int(i)
        if arg < 0:
            rest, _ = goal_peel_order(problem, goal_tol, mate_tol)
            order += [i for i in rest if present[i] and i not in order]
            order += [int(i) for i in np.flatnonzero(present) if int(i) not in order]
            break
        order.append(arg)
        present[arg] = False
    return order


def parking_spot(j: int, P: np.ndarray, G: np.ndarray, R: np.ndarray, rho_r: float, box: np.ndarray,
                 avoid: np.ndarray, keep_clear: list[tuple[np.ndarray, float]]) -> np.ndarray | None:
    """A spot for part j near it: inside the box with room for the robot on its way round,
    clear of every other part (inflated by the robot's diameter), of the goals of the parts
    not placed yet and of the regions in ``keep_clear`` (centre, radius). None if none."""
    lo = box[[0, 2]] + R[j] + 0.5
    hi = box[[1, 3]] - R[j] - 0.5
    if np.any(hi <= lo):
        return None
    step = max(0.5, R[j] / 2)
    xs = np.arange(lo[0], hi[0] + 1e-9, step)
    ys = np.arange(lo[1], hi[1] + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    C = np.stack([X.ravel(), Y.ravel()], axis=1)
    for inflate in (2 * rho_r + 0.5, rho_r + 0.5, 1.0):
        ok = np.ones(len(C), dtype=bool)
        for k in range(P.shape[0]):
            if k == j:
                continue
            ok &= np.linalg.norm(C - P[k], axis=1) > R[j] + R[k] + inflate
            if avoid[k]:
                ok &= np.linalg.norm(C - G[k], axis=1) > R[j] + R[k] + inflate
        for c, rad in keep_clear:
            ok &= np.linalg.norm(C - c, axis=1) > R[j] + rad
        if ok.any():
            d = np.linalg.norm(C[ok] - P[j], axis=1)
            return C[ok][int(np.argmin(d))].copy()
    return None


def blockers_of_goal(i: int, P: np.ndarray, G: np.ndarray, R: np.ndarray, rho_r: float) -> list[int]:
    """Parts whose current disk, inflated by the robot's diameter, covers part i's goal disk."""
    out = []
    for j in range(P.shape[0]):
        if j != i and math.hypot(*(P[j] - G[i])) < R[i] + R[j] + 2 * rho_r:
            out.append(j)
    return out


def blockers_of_path(i: int, P: np.ndarray, G: np.ndarray, R: np.ndarray, rho_r: float) -> list[int]:
    """Parts within the robot's diameter of part i's straight tow b_i -> d_i, nearest first."""
    a = P[i]
    v = G[i] - a
    L2 = float(v @ v)
    out = []
    for j in range(P.shape[0]):
        if j == i:
            continue
        w = P[j] - a
        u = 0.0 if L2 == 0 else min(1.0, max(0.0, float(w @ v) / L2))
        d = float(np.linalg.norm(w - u * v))
        if d < R[i] + R[j] + 2 * rho_r:
            out.append((u, j))
    return [j for _, j in sorted(out)]


class _Run:
    """The state of one sequenced run and the buffers it logs into."""

    def __init__(self, problem, p) -> None:
        self.p = p
        self.box = np.ascontiguousarray(problem.box)
        self.rho_r = float(problem.robot_radius)
        self.R = np.ascontiguousarray(problem.radii)
        self.G = np.ascontiguousarray(problem.goals)
        self.P = np.ascontiguousarray(problem.starts).copy()
        self.r = np.ascontiguousarray(problem.robot_start).copy()
        n = self.P.shape[0]
        self.n = n
        self.trace = np.empty((4096, 8 + 2 * n))
        self.events = np.empty((256, 7))
        self.nt = 0
        self.ne = 0
        self.stats = np.zeros(6)
        self.step = 0
        self.t = 0.0
        self.switches = 0
        self.pi_budget = -1.0
        self.s = settings(p, n)
        cl = K.min_clearance(self.r[0], self.r[1], self.rho_r, self.P, self.R, -1, self.box)
        self.trace, self.nt = K._log_state(self.trace, self.nt, 0, 0.0, K.MODE_NEXT, -1, self.r[0], self.r[1],
                                           self.P, 0.0, cl)
        self.event(K.MODE_NEXT, K.MODE_NEXT, -1, K.R_START, K.C_NONE)

    def event(self, frm: int, to: int, part: int, reason: int, cause: int) -> None:
        self.events, self.ne = K._log_event(self.events, self.ne, self.step, self.t, frm, to, part, reason, cause)

    def segment(self, mode: int, m: int, G: np.ndarray, k2: float, k3: float, cg: float, th: float) -> int:
        cause, self.trace, self.nt = K._segment(mode, m, self.r, self.P, G, self.R, self.rho_r, self.box, self.s,
                                                k2, k3, cg, th, self.step, self.t, self.trace, self.nt, self.stats)
        self.step = int(self.stats[2])
        self.t = float(self.stats[3])
        return int(cause)

    def budget_reason(self) -> int:
        if K.max_part_error(self.P, self.G) <= self.p.goal_tol:
            return K.R_ASSEMBLED
        if self.switches >= self.p.switch_budget:
            return K.R_SWITCH_BUDGET
        if self.step >= self.p.max_steps:
            return K.R_STEP_BUDGET
        return -1

    def mate_segment(self, m: int) -> int:
        """Mate-part on part m, retried with a larger k2 when blocked; returns the cause."""
        cause = K.C_NONE
        for k2 in (self.p.k2, self.p.k2 * 4.0):
            cause = self.segment(K.MODE_MATE, m, self.G, k2, self.p.k3, 1.0, 0.0)
            if cause == K.C_CONTACT:
                break
            self.event(K.MODE_MATE, K.MODE_MATE, m, K.R_MATE_RETRY, cause)
        return cause

    def mate(self, m: int) -> bool:
        """Bring the robot into contact with part m. When mate-part is blocked (a spurious
        minimum of phi_m behind other parts), hop: mate-part on a part nearer to m (without
        moving it), then try m again, up to 2N hops."""
        cause = self.mate_segment(m)
        tried: set[int] = set()
        hops = 0
        while cause != K.C_CONTACT and hops < 2 * self.n:
            dm = float(np.linalg.norm(self.r - self.P[m]))
            cand = [(float(np.linalg.norm(self.r - self.P[j])), j) for j in range(self.n)
                    if j != m and j not in tried and float(np.linalg.norm(self.P[j] - self.P[m])) < dm - 1.0]
            if not cand:
                break
            _, j = min(cand)
            tried.add(j)
            hops += 1
            self.event(K.MODE_MATE, K.MODE_MATE, j, K.R_MATE_RETRY, cause)
            if self.mate_segment(j) == K.C_CONTACT:
                tried.clear()
                tried.add(j)
            cause = self.mate_segment(m)
        if cause != K.C_CONTACT:
            self.event(K.MODE_MATE, K.MODE_NEXT, m, K.R_MATE_BLOCKED, cause)
            return False
        return True

    def tow(self, m: int, target: np.ndarray, tol: float) -> bool:
        """One step of the plan: mate with part m, then tow it to ``target`` (escalating k2 on
        a blocked mate, k3 on a move that stops short). True when the part ends within tol."""
        p = self.p
        for attempt in range(3):
            if self.budget_reason() in (K.R_SWITCH_BUDGET, K.R_STEP_BUDGET):
                return False
            if self.switches == p.pi_budget_switches_per_part * self.n and self.pi_budget < 0:
                self.pi_budget = K.assembly_error(self.P, self.G)
            self.switches += 1
            self.event(K.MODE_NEXT, K.MODE_MATE, m, K.R_SELECTED, K.C_NONE)
            if not self.mate(m):
                return False
            self.event(K.MODE_MATE, K.MODE_MOVE, m, K.R_MATED, K.C_CONTACT)
            Gm = self.P.copy() if p.own_error else self.G.copy()
            Gm[m] = target
            cg = math.hypot(self.P[m, 0] - self.r[0], self.P[m, 1] - self.r[1])
            th = math.atan2(self.P[m, 1] - self.r[1], self.P[m, 0] - self.r[0])
            e0 = float(np.linalg.norm(self.P[m] - target))
            s0 = self.P[m].copy()
            cause = self.segment(K.MODE_MOVE, m, np.ascontiguousarray(Gm), p.k2, p.k3 * (2.0 ** attempt), cg, th)
            e1 = float(np.linalg.norm(self.P[m] - target))
            moved = float(np.linalg.norm(self.P[m] - s0))
            good = moved > min(p.progress_min, 0.5 * e0)
            self.event(K.MODE_MOVE, K.MODE_NEXT, m, K.R_MOVE_BLOCKED if good else K.R_MOVE_NO_PROGRESS, cause)
            if e1 <= tol:
                return True
        return False

    def choose(self, candidates: list[int]) -> int:
        """The part to place next: the first candidate in the queue."""
        return candidates[0]

    def finish(self, term: int):
        last = int(self.events[self.ne - 1, 4]) if self.ne else -1
        self.event(K.MODE_NEXT, K.MODE_DONE, last, term, K.C_NONE)
        cl = K.min_clearance(self.r[0], self.r[1], self.rho_r, self.P, self.R, -1, self.box)
        if self.trace[self.nt - 1, 0] == self.step:
            self.nt -= 1
        self.trace, self.nt = K._log_state(self.trace, self.nt, self.step, self.t, K.MODE_DONE, -1, self.r[0],
                                           self.r[1], self.P, 0.0, cl)
        if self.pi_budget < 0:
            self.pi_budget = K.assembly_error(self.P, self.G)
        summary = K.Summary(int(term), int(self.step), int(self.switches), float(self.stats[0]),
                            float(self.stats[1]), float(self.t), float(self.pi_budget), int(self.stats[5]))
        return self.trace[: self.nt].copy(), self.events[: self.ne].copy(), summary


def run_sequenced(problem, p):
    """Run one assembly with the sequenced executive; returns (trace, events, summary) like
    :func:`pipeline.engine.kernels.run_automaton`."""
    run = _RoutedRun(problem, p) if p.seq_route else _Run(problem, p)
    n = run.n
    P, G, R, rho_r = run.P, run.G, run.R, run.rho_r
    order = connected_peel_order(problem, p.goal_tol, p.mate_tol)
    queue = list(reversed(order))
    queue += [i for i in range(n) if i not in queue]  # parts the peel could not take: last
    fails = np.zeros(n, dtype=int)
    tol = 0.5 * p.goal_tol
    stuck_rounds = 0
    while True:
        term = run.budget_reason()
        if term >= 0:
            return run.finish(term)
        todo = [i for i in queue if _err(P, G, i) > p.goal_tol]
        if not todo:
            return run.finish(K.R_ASSEMBLED)
        candidates = [i for i in todo if fails[i] < p.seq_attempts]
        if not candidates:
            return run.finish(K.R_FIXED_POINT)
        i = run.choose(candidates)
        progress = False
        # clear the goal of part i first: park every part standing on it
        avoid = np.array([_err(P, G, k) > p.goal_tol for k in range(n)])
        # (parts already at their goals stay: the peel order leaves room beside them)
        blockers = [j for j in blockers_of_goal(i, P, G, R, rho_r) if avoid[j]]
        if fails[i] > 0:
            blockers += [j for j in blockers_of_path(i, P, G, R, rho_r)[:fails[i]] if j not in blockers and avoid[j]]
        for j in blockers:
            keep = [(G[i], R[i] + 2 * rho_r), (P[i], R[i] + 2 * rho_r)]
            spot = parking_spot(j, P, G, R, rho_r, run.box, avoid, keep)
            if spot is None:
                continue
            before = P[j].copy()
            run.tow(j, spot, 1.0)
            if np.linalg.norm(P[j] - before) > p.progress_min:
                progress = True
            if run.budget_reason() in (K.R_SWITCH_BUDGET, K.R_STEP_BUDGET):
                break
        if run.budget_reason() >= 0:
            continue
        before = P[i].copy()
        ok = run.tow(i, G[i], tol)
        near = float(np.linalg.norm(P[i] - G[i])) < 2 * (R[i] + rho_r)
        placed = ~avoid
        placed[i] = False
        if not ok and near and placed.any() and run.budget_reason() < 0:
            # stopped short beside its goal, the robot on the wrong side: back the part out
            # away from the placed parts and come in again
            u = G[i] - P[placed].mean(axis=0)
            u /= max(float(np.linalg.norm(u)), 1e-9)
            stage = G[i] + u * (2 * R[i] + 2 * rho_r)
            stage = np.clip(stage, run.box[[0, 2]] + R[i] + 1.0, run.box[[1, 3]] - R[i] - 1.0)
            run.tow(i, stage, 1.0)
            if run.budget_reason() < 0:
                ok = run.tow(i, G[i], tol)
        if ok:
            fails[:] = np.minimum(fails, p.seq_attempts - 1)  # a placement may unblock a failed part
            stuck_rounds = 0
        else:
            fails[i] += 1
            if np.linalg.norm(P[i] - before) > p.progress_min:
                progress = True
            # put it back at the end of the queue
            queue.remove(i)
            queue.append(i)
        if not ok and not progress:
            stuck_rounds += 1
        else:
            stuck_rounds = 0


def sequenced(problem: Problem, params: Params) -> RunResult:
    """The ``sequenced`` method (:mod:`pipeline.solve`): run_sequenced read as a RunResult."""
    return summary_result(problem, *run_sequenced(problem, params))


class _RoutedRun(_Run):
    """The sequenced run with routed motions (``seq_route``): the robot reaches the part
    through waypoints of a roadmap of its free space (each a goto segment: a navigation
    function with a point goal), mates on the side opposite the tow's first leg, and tows the
    part through waypoints of a roadmap of the part's free space (each a move-part segment
    toward the waypoint); a part bound for its goal is towed first to a staging point outside
    its goal pocket and pushed in from there, so that the robot ends on the outer side."""

    def __init__(self, problem, p) -> None:
        super().__init__(problem, p)
        side = float(max(self.box[1] - self.box[0], self.box[3] - self.box[2]))
        self.grid = Grid(self.box, max(0.5, side / 160.0))

    # -- the robot alone -------------------------------------------------------------
    def _robot_gap(self, q: np.ndarray) -> float:
        return K.disk_clearance(float(q[0]), float(q[1]), self.rho_r, self.P, self.R, -1, -1, self.box)

    def _straight(self, a: np.ndarray, b: np.ndarray, rad: float, skip: int, need: float) -> bool:
        """Whether a disk of radius ``rad`` moves straight from a to b with a gap of at least
        ``need`` to every part but ``skip`` and the walls."""
        k = max(2, int(math.ceil(float(np.linalg.norm(b - a)) / 0.2)))
        for t in np.linspace(0.0, 1.0, k + 1)[1:]:
            q = a + t * (b - a)
            if K.disk_clearance(float(q[0]), float(q[1]), rad, self.P, self.R, skip, -1, self.box) < need:
                return False
        return True

    def goto(self, target: np.ndarray) -> bool:
        """Drive the robot to ``target`` through the roadmap's waypoints (goto segments)."""
        g = self.grid
        clear = g.clearance(self.P, self.R, [], self.rho_r)
        free = clear >= 0.3
        r0 = self.r.copy()
        a = g.nearest_free(self.r, free, 3.0, lambda q: self._straight(r0, q, self.rho_r, -1, 0.0))
        b = g.nearest_free(target, free, 1.5, lambda q: self._straight(target, q, self.rho_r, -1, 0.0))
        if a is None or b is None:
            return False
        path = shortest_path(g, free, 1.0 + np.clip(2.0 - clear, 0.0, None), a, b)
        if path is None:
            return False
        wps = shortcut(g, free, path, 15.0)[1:] + [target]
        for k, w in enumerate(wps):
            last = k == len(wps) - 1
            cause = self.segment(K.SEG_GOTO, -1, np.ascontiguousarray(w.reshape(1, 2)), self.p.k_goto,
                                 self.p.k3, 0.1 if last else 1.0, 0.0)
            if cause != K.C_CONTACT:
                return False
        return True

    def mate_from(self, m: int, v: np.ndarray) -> bool:
        """Mate with part m from the side opposite the direction v it is to be towed in:
        goto a point just off that side, then mate-part; other sides nearest to it next;
        the plain mate (hops) last."""
        ang0 = math.atan2(-v[1], -v[0])
        offs = sorted(np.linspace(-math.pi, math.pi, 24, endpoint=False), key=abs)
        g = self.grid
        free = g.clearance(self.P, self.R, [], self.rho_r) >= 0.3
        lab, _ = ndimage.label(free)
        r0 = self.r.copy()
        a = g.nearest_free(r0, free, 3.0, lambda q: self._straight(r0, q, self.rho_r, -1, 0.0))
        home = lab[a] if a is not None else -1
        tries = 0
        for da in offs:
            w = np.array([math.cos(ang0 + da), math.sin(ang0 + da)])
            pre = self.P[m] + w * (self.R[m] + self.rho_r + 0.6)
            if self._robot_gap(pre) < 0.35:
                continue
            b = g.nearest_free(pre, free, 1.5)
            if b is None or lab[b] != home:
                continue  # a side the robot cannot reach
            tries += 1
            if self.goto(pre) and self.mate_segment(m) == K.C_CONTACT:
                return True
            if tries >= 3:
                break
        return self.mate(m)

    # -- the order -------------------------------------------------------------------
    def _fields(self, P: np.ndarray) -> np.ndarray:
        """Distance from every cell to the surface of each part at P: (n, nx, ny)."""
        g = self.grid
        X = g.C[:, 0].reshape(g.shape)
        Y = g.C[:, 1].reshape(g.shape)
        return np.stack([np.hypot(X - P[k, 0], Y - P[k, 1]) - self.R[k] for k in range(P.shape[0])])

    def _reachable(self, F: np.ndarray, P: np.ndarray, todo: list[int]) -> tuple[bool, bool]:
        """With the parts at P (their distance fields F): (whether every part in ``todo`` has
        a free-space path for itself to the neighbourhood of its goal, whether the robot can
        reach every one)."""
        g = self.grid
        two = np.partition(F, 1, axis=0)[:2] if F.shape[0] > 1 else np.stack([F[0], F[0] * 0 + np.inf])
        first = np.minimum(two[0], g.wall)
        second = np.minimum(two[1], g.wall)
        arg = np.argmin(F, axis=0)
        near = g.C.reshape(g.shape + (2,))
        parts_ok = True
        for j in todo:
            clear = np.where(arg == j, second, first)
            lab, _ = ndimage.label(clear >= self.R[j] + 0.4)
            a = lab[g.cell(P[j])]
            dg = np.hypot(near[..., 0] - self.G[j, 0], near[..., 1] - self.G[j, 1])
            if a == 0 or not (lab[dg <= self.R[j] + 2 * self.rho_r + 2.0] == a).any():
                parts_ok = False
                break
        lab, _ = ndimage.label(first - self.rho_r >= 0.3)
        a = lab[g.cell(self.r)]
        robot_ok = True
        for j in todo:
            dj = np.hypot(near[..., 0] - P[j, 0], near[..., 1] - P[j, 1])
            if a == 0 or not (lab[dj <= self.R[j] + self.rho_r + 1.5] == a).any():
                robot_ok = False
                break
        return parts_ok, robot_ok

    def choose(self, candidates: list[int]) -> int:
        """The first candidate in the queue whose placement leaves every other part a path
        to its goal and within the robot's reach; else the first that leaves the parts their
        paths; else the first."""
        if len(candidates) == 1:
            return candidates[0]
        todo = [k for k in range(self.n) if _err(self.P, self.G, k) > self.p.goal_tol]
        F = self._fields(self.P)
        fallback = -1
        for i in candidates:
            Q = self.P.copy()
            Q[i] = self.G[i]
            Fi = F.copy()
            Fi[i] = self._field(Q[i], float(self.R[i]))
            rest = [k for k in todo if k != i]
            parts_ok, robot_ok = self._reachable(Fi, Q, rest)
            if parts_ok and robot_ok:
                return i
            if parts_ok and fallback < 0:
                fallback = i
        return fallback if fallback >= 0 else candidates[0]

    def _field(self, c: np.ndarray, rad: float) -> np.ndarray:
        g = self.grid
        return np.hypot(g.C[:, 0] - c[0], g.C[:, 1] - c[1]).reshape(g.shape) - rad

    # -- the part in tow -------------------------------------------------------------
    def staging(self, m: int) -> np.ndarray | None:
        """A point outside part m's goal from which a straight push brings it in with the
        robot behind it, on the free side: the corridor of the part and of the robot behind
        it clear of every other part; the widest corridor, outward preferred."""
        G, P, R, rho = self.G[m], self.P, self.R, self.rho_r
        D = R[m] + 2 * rho + 1.0
        placed = [k for k in range(self.n) if k != m and _err(P, self.G, k) <= self.p.goal_tol]
        out = G - P[placed].mean(axis=0) if placed else np.zeros(2)
        no = float(np.linalg.norm(out))
        out = out / no if no > 0 else out
        gp0 = K.disk_clearance(float(G[0]), float(G[1]), float(R[m]), P, R, m, -1, self.box)
        best, arg = -np.inf, None
        for a in np.linspace(-math.pi, math.pi, 48, endpoint=False):
            u = np.array([math.cos(a), math.sin(a)])
            score = np.inf
            for t in np.linspace(0.0, D, 13):
                b = G + u * t
                rr = b + u * (R[m] + rho + 0.05)
                gr = K.disk_clearance(float(rr[0]), float(rr[1]), rho, P, R, m, -1, self.box)
                score = min(score, gr)
                if t > 0:
                    gp = K.disk_clearance(float(b[0]), float(b[1]), float(R[m]), P, R, m, -1, self.box)
                    if gp < min(0.3, gp0):
                        score = -np.inf
                    score = min(score, gp + 0.3)
                if score < 0.2:
                    score = -np.inf
                    break
            score = min(score, 3.0) + 0.5 * float(u @ out)
            if score > best:
                best, arg = score, G + u * D
        return arg

    def part_route(self, m: int, target: np.ndarray, goal: bool) -> list[np.ndarray]:
        """Waypoints of part m to ``target`` (via the staging point when it is its goal)."""
        end = self.staging(m) if goal else target
        if end is None:
            end = target
        if goal and float(np.linalg.norm(self.P[m] - target)) < self.R[m]:
            return [target]
        g = self.grid
        clear = g.clearance(self.P, self.R, [m], 0.0)
        free = clear >= self.R[m] + 0.4
        comfy = max(float(self.R[m]), self.rho_r) + 1.5
        b0 = self.P[m].copy()
        a = g.nearest_free(b0, free, 3.0, lambda q: self._straight(b0, q, float(self.R[m]), m, 0.05))
        b = g.nearest_free(end, free, 1.5, lambda q: self._straight(end, q, float(self.R[m]), m, 0.05))
        wps: list[np.ndarray] = []
        if a is not None and b is not None:
            path = shortest_path(g, free, 1.0 + 4.0 * np.clip(comfy - clear, 0.0, None) / comfy, a, b)
            if path is not None:
                wps = shortcut(g, free, path, 20.0)[1:]
        wps = wps[:-1] if wps else wps
        wps.append(end)
        if goal and end is not target:
            wps.append(target)
        return wps

    def tow(self, m: int, target: np.ndarray, tol: float) -> bool:
        p = self.p
        goal = bool(np.array_equal(target, self.G[m]))
        for attempt in range(2):
            if self.budget_reason() in (K.R_SWITCH_BUDGET, K.R_STEP_BUDGET):
                return False
            if self.switches == p.pi_budget_switches_per_part * self.n and self.pi_budget < 0:
                self.pi_budget = K.assembly_error(self.P, self.G)
            self.switches += 1
            self.event(K.MODE_NEXT, K.MODE_MATE, m, K.R_SELECTED, K.C_NONE)
            wps = self.part_route(m, target, goal)
            v = wps[0] - self.P[m]
            nv = float(np.linalg.norm(v))
            v = v / nv if nv > 1e-9 else np.array([1.0, 0.0])
            if not self.mate_from(m, v):
                return False
            self.event(K.MODE_MATE, K.MODE_MOVE, m, K.R_MATED, K.C_CONTACT)
            cg = math.hypot(self.P[m, 0] - self.r[0], self.P[m, 1] - self.r[1])
            e0 = float(np.linalg.norm(self.P[m] - target))
            s0 = self.P[m].copy()
            cause = K.C_NONE
            for k, w in enumerate(wps):
                Gm = self.P.copy()
                Gm[m] = w
                th = math.atan2(self.P[m, 1] - self.r[1], self.P[m, 0] - self.r[0])
                last = k == len(wps) - 1
                arrive = 0.5 * p.goal_tol if last and goal else 1.0 if not last else 0.25
                cause = self.segment(K.SEG_TOW, m, np.ascontiguousarray(Gm), arrive, p.k3 * (2.0 ** attempt),
                                     cg, th)
                if not last and float(np.linalg.norm(self.P[m] - w)) > 1.5:
                    break
            moved = float(np.linalg.norm(self.P[m] - s0))
            good = moved > min(p.progress_min, 0.5 * e0)
            self.event(K.MODE_MOVE, K.MODE_NEXT, m, K.R_MOVE_BLOCKED if good else K.R_MOVE_NO_PROGRESS, cause)
            if float(np.linalg.norm(self.P[m] - target)) <= tol:
                return True
        return False
