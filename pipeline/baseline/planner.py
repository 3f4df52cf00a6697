"""The planning baseline of issue 6: one part at a time, along collision-free paths.

For each move the robot travels to a contact point on the part (around every other body),
then tows it, robot and part translating rigidly as one two-disk body, to its goal (or to a
buffer position). Both motions are shortest paths on a configuration-space grid, shortcut
and verified exactly (:mod:`pipeline.baseline.grid`, :mod:`pipeline.baseline.geometry`).

Order: a dependency graph over the parts not yet at their goals, with an edge u -> v (u
moves first) when u's current disk covers v's goal (hard), when u's current disk lies on
v's straight corridor, or when v's corridor crosses u's goal (placing u first would wall v
off). Parts are tried in topological order, cycles broken at the part with the fewest
incoming edges; the first part with a plan moves. A plan is refused if it would shut the
robot in (placing a part can close the pocket the robot stands in).

Placements are guarded: one is refused if the goals still to be filled could then not be
peeled (each needs a free contact direction among the goals present and the parts placed,
the feasibility check's goal-pocket test), nor taken off one by one by the robot and the part
together (assembly by disassembly: each towed out of its goal into the main free space,
grasps joined where the robot can walk round, on a coarser grid: ``_pair_peel_ok``); if it
shuts the robot in (placing a part can close the pocket the robot stands in); if it walls a
part still to be placed off its own goal among the placed parts only (its disk alone, by
connected components: the walls that stay); and, as long as another placement exists, if it
does so among all the parts. Buffer spots are only where a part's disk could still slide home
among the placed parts (``_homeward``), never in a pocket they close.

When no part can reach its goal, a part that blocks one of them (covers its goal, stands
near it or on its corridor; or the part itself, to re-grasp it from an open spot when no
contact direction fits both where it is and at its goal) is moved to a buffer position
clear of the goals and corridors, but only if the blocked part then has a plan: the
buffer move and the placement are made together (a blocker none of whose spots can help is
not tried: ``_helps``). Failing that: a re-grasp (the part towed
to a node where the robot can walk round it to a grasp that fits at its goal, then home);
a relocation of a part the robot reaches to a spot off the remaining goals, chosen by the
state it leaves (parts reachable, goals freed: it must improve, so the plan cannot cycle);
two buffer moves and the placement. Searches run on a coarse grid first (at most
GRID_NODES nodes) and on the fine one only when the coarse one finds nothing.

That greedy plan comes first, and it is kept whenever it assembles within GREEDY_WORK_S of
work (so its plans, the paper study's included, do not depend on what follows). Most greedy
failures at high fill are dead ends it made itself: a part parked where it walls itself or
another part in, or an order that closes a pocket too early. Filling a dense goal cluster is
where they happen, and taking it apart is easy: so next the reversed problem (the parts from
their goals to their starts) is planned the same way, greedy plan and search, and its plan is
played backwards (``_Planner._reversed``; a tow or a walk run backwards is as collision-free as
forwards). Its last move must leave the robot where it can walk to the robot's real start.
Where the reversed greedy plan gets stuck, it is packing the last parts among their starts, the
same dead end in the other direction; so that tail is planned forwards, from the starts to the
state it reached, and played backwards to finish it (``_Planner._joined``, on JOIN_WORK_S of
work), before the reversed problem's own search.
Failing that, on the work left, a search from where the greedy plan stopped
(``_Planner._search``): the greedy plan continued with looser rules
(a part parked more often, parked on a goal still to be filled), then backtracking over the
parkings (the last parking of a part still left taken back and its spot banned) and over the
placements that wall a part off (taken back, that part deferred), the later first, then restarts
in perturbed dependency orders. The search may also tow a part with changes of grasp on the
way (``_towing_graph_move``: a grid layer per grasp, linked where the robot can walk round the
part), for bends no single grasp gets round. It is deterministic, and gives up a step after a fixed amount
of grid work rather than a time, so only the time limit can make two runs differ (the work
limit cannot: see below). Both skip
work whose result is known (same plans, less time): a tow search whose ends lie in different
components of the pair's free grid, every tow of a placement that walls a part in
(which does not depend on the grasp), and the placement guard where a cheaper refusal comes
first (a goal occupied, no contact direction, a blocker that cannot help); node distances and
connectivity are cached per state, and the grid memoizes its free masks, searches and labels
(the search revisits states; a repeat counts its settled nodes again, so the work limits, and
the plans, do not depend on the memo).

If nothing helps, or the move budget (``4 N``; the search's ``8 N``), the time limit (CPU time, ``planner_time_s``) or
the work limit (grid nodes settled, ``planner_work``) is spent, the planner gives up and says
why (``RunResult.failure``, the runs table's ``failure_reason``): ``stuck: no part can move
(...)`` with, for each part left, whether the robot cannot reach it, its goal is occupied, placing
it would wall another part left off its goal among the placed parts (which one), or no tow fits
(one survey event per part, ``mate_blocked`` / ``move_blocked``, before the final
``fixed_point`` / ``critical_point``; the greedy plan's, with ``; search: no plan ...`` after it
when the search found none either); ``budget: moves`` (``switch_budget``); ``budget: time`` or
``budget: work`` (``step_budget``, the planner's compute budget). An instance the feasibility
check proves infeasible is not searched: ``infeasible: <check>`` (final event ``fixed_point`` /
``clearance``). Runs are deterministic unless the time limit cuts them short: a slower machine
does less in the same CPU time. The work limit, where set, counts the same on every machine, so
a run it ends, like one that ends on its own, is replayed bit for bit anywhere.

The result is a :class:`~pipeline.trajectory.RunResult` like the reactive engine's,
so tables, recordings and analysis treat both alike. Its trace samples every path at most
every ``ROW_SPACING`` (and at every corner); ``potential`` is the remaining assembly error
``|b - d|``; ``t`` is the robot's cumulative path length; ``evaluations`` counts the grid
nodes settled by all shortest-path searches (the planner's cost, as potential evaluations
are the engine's).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import label
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.baseline import kernels, work
from pipeline.baseline.geometry import Body, point_segment_distance, polyline_length, wall_gaps
from pipeline.baseline.grid import Grid, Search, Visible, shortcut
from pipeline.model.feasibility import feasibility, has_contact
from pipeline.model.params import Params
from pipeline.model.problem import Problem
from pipeline.trajectory import REASONS, Cause, Mode, Reason, RunResult, Trace

ROW_SPACING = 0.25  # largest distance between logged rows along a path
MOVES_PER_PART = 4  # the move budget is MOVES_PER_PART * N
SEARCH_MOVES_PER_PART = 8  # the search's move budget, a part (see _search)
CYCLE_REPEATS = 6  # a placed set seen this often before ends a search attempt (see _circles)
BUFFERS_PER_PART = 2  # a part goes to a buffer at most this often
BLOCKERS_PER_PART = 4  # blockers tried per stuck part
BUFFER_ANGLES = 12  # contact directions searched for a buffer position
FINE_RESOLUTION = 0.5  # grid spacing where it matters (narrow passages, tight goal pockets)
GRID_NODES = 26_000  # the coarse grid's node count, at most: the paper's 80 x 80 box stays on the fine 0.5 grid
RELOCATE_SPOTS = 6  # buffer spots scored per part and strictness level when relocating
RELOCATE_TRIES = 6  # best relocations tried for a placement right after
SEARCH_BUFFERS_PER_PART = 4  # the search's looser buffer limit (see _search)
SEARCH_STEP_WORK = 60  # the search gives up a step after settling this many grids' worth of nodes
SEARCH_RESTARTS = 1000  # restarts of the search at most (the time limit ends it first)
RESULT_RESERVE_S = 0.25  # of the time limit, kept for the final survey and the result's layout
TOW_GRASPS = 12  # grasps of the towing graph (see _towing_graph_move)
TOW_REGRASP_COST = 4.0  # added to the walk of each change of grasp there: fewer, longer tows
TOW_GRAPH_TRIES = 3  # parts a search step tries the towing graph for
PAIR_OUT_SHARE = 0.5  # a goal is out when its pair's class has this share of the largest one's nodes
GUARD_RESOLUTION = 1.0  # the grid of the pair peel (_pair_out): a guard, so coarser than the searches'
GREEDY_WORK_S = 1.0  # seconds of work the greedy plan may take before the reversed plan runs (see solve)
REVERSED = True  # plan the reversed problem when the greedy plan fails (see _reversed)
REVERSED_SHARE = 1.0  # of the work left after the greedy plan, what the reversed plan may spend (the search: the rest)
JOINED = True  # plan the reversed plan's tail forwards (see _joined)
JOIN_WORK_S = 4.0  # seconds of work the join's forward plan may take (see _joined)




class _OutOfTime(Exception):
    pass


class _StepTooLong(Exception):
    """The search's work limit for one step is spent (see _search)."""


@dataclass(frozen=True)
class _End:
    """How a plan ended: the final event's reason and cause, the runs table's ``failure``
    (empty when assembled) and, when stuck, one event per part left (part, reason, cause):
    ``mate_blocked``/``clearance`` (the robot cannot reach a contact point),
    ``move_blocked``/``contact`` (its goal is occupied), ``move_blocked``/``critical_point``
    (no tow to its goal fits).
    """

    reason: int
    cause: int = Cause.NONE
    failure: str = ""
    blocked: tuple[tuple[int, int, int], ...] = ()


@dataclass
class _Field:
    """The robot's shortest-path field from where it stands, with the parts as obstacles."""

    P: np.ndarray
    r: np.ndarray
    free: np.ndarray
    search: Search
    reach: dict[int, bool] = field(default_factory=dict)  # part -> robot reaches its ring
    tows: dict[int, list] = field(default_factory=dict)  # part -> tow fields (buffer search)


@dataclass
class Move:
    """One planned move: robot travel to the contact point, then the tow."""

    part: int
    travel: np.ndarray  # robot positions, from where it is to the contact point
    tow: np.ndarray  # part centres, from where the part is to its destination (exact)
    offset: np.ndarray  # robot - part while towing
    buffer: bool = False
    after: _Field | None = field(default=None, repr=False)  # the robot's field once done


class _Planner:
    """The planner's state between moves: the grid, the contact directions, the deadline."""

    def __init__(self, problem: Problem, params: Params, resolution: float | None, n_angles: int, time_limit: float,
                 started: float | None = None, work_limit: float = math.inf, meter: work.Meter | None = None,
                 home: np.ndarray | None = None, join: bool = False):
        self.pb = problem
        self.join = join  # the reversed problem's planner: plans its tail forwards (see _joined)
        self.params, self.resolution, self.n_angles = params, resolution, n_angles
        # the reversed problem's planner (see _reversed): its last move must leave the robot where
        # it can walk to ``home``, the forward problem's robot start
        self.home = None if home is None else np.asarray(home, dtype=np.float64)
        self.home_fields: dict[int, _Field] = {}  # grid id -> the robot's field from home, every part placed
        self.other_evaluations = 0  # grid nodes settled by the reversed problem's planner
        self.n = problem.n_parts
        self.R = np.asarray(problem.radii)
        self.robot_radius = problem.robot_radius
        self.box = np.asarray(problem.box)
        self.G = np.asarray(problem.goals)
        # attach at half the mating tolerance (the engine mates below mate_tol); keep the same
        # gap as the smallest clearance of any planned motion
        self.gap = 0.5 * params.mate_tol
        self.eps = self.gap
        # a coarse grid first in a large workspace (searches cost about the node count),
        # the fine one as soon as the coarse one finds no placement
        self.fine = FINE_RESOLUTION if resolution is None else resolution
        area = float((self.box[1] - self.box[0]) * (self.box[3] - self.box[2]))
        coarse = max(self.fine, math.sqrt(area / GRID_NODES)) if resolution is None else resolution
        self.grid = Grid(self.box, coarse)
        self.grids = [self.grid] if coarse == self.fine else [self.grid, Grid(self.box, self.fine)]
        self.robot = Body([[0.0, 0.0]], [self.robot_radius])
        self.guard = Grid(self.box, GUARD_RESOLUTION)  # see _pair_out
        a = 2 * np.pi * np.arange(n_angles) / n_angles
        self.units = np.column_stack([np.cos(a), np.sin(a)])
        self.time_limit = time_limit
        # CPU time: the limit holds on a busy machine. It is the whole run's (from ``started``, the
        # feasibility check included), less RESULT_RESERVE_S for laying the plan out afterwards
        started = time.process_time() if started is None else started
        self.started = started
        self.deadline = started + time_limit - min(RESULT_RESERVE_S, 0.1 * time_limit)
        # the work limit (reference seconds, pipeline.baseline.work): the same on every machine
        self.work_limit = work_limit
        self.meter = meter or work.Meter()
        self.work_stop = (work_limit - min(RESULT_RESERVE_S, 0.1 * work_limit)) * 1e6  # in microseconds
        self.spent = ""  # which limit ended the run: "time" or "work"
        self.buffered = np.zeros(self.n, dtype=int)
        self.strict = True  # refuse placements that wall a part in (see _escape)
        self.buffer_cap = BUFFERS_PER_PART
        self.relaxed = False  # the search's looser rules (see _search)
        self.step_stop: int | None = None  # the search's work limit for the current step (evaluations)
        self.bans: list[tuple[int, np.ndarray]] = []  # (part, spot) parkings the search refuses
        self.defer: set[tuple[int, int]] = set()  # (p, i): the search places p only once i is placed
        self.history: list[tuple[np.ndarray, np.ndarray, np.ndarray, int, list[Move]]] = []  # see _attempt
        self.rng: np.random.Generator | None = None  # set by the search: perturbs the order (see _search)
        self.peels: dict[bytes, bool] = {}  # placed parts -> whether the rest can still be peeled
        self.homes: dict[tuple[int, int, bytes], np.ndarray] = {}  # see _homeward
        self.pair_peels: dict[tuple[int, bytes], bool] = {}  # see _pair_peel_ok
        self.pair_outs: dict[tuple[int, bytes], bool] = {}  # see _pair_out
        self.connected: dict[tuple[int, int, bytes], bool] = {}  # see _connected
        self.could: dict[tuple[int, int, int, bytes], bool] = {}  # see _could_place
        self.node_dists: dict[tuple[int, bytes], np.ndarray] = {}  # see _node_dist
        self.unbanned: dict[tuple[int, int], tuple[list, int, np.ndarray]] = {}  # see _unbanned
        self.spots: dict[tuple[int, int, int, bytes], list[np.ndarray]] = {}  # see _spot_masks
        self.opens: dict[tuple[int, int, bytes], np.ndarray] = {}  # see _open_spots
        self.rings: dict[tuple[int, bytes, float], np.ndarray] = {}  # see _ring
        self.cuts: dict[tuple[int, bytes, bytes], tuple[np.ndarray, np.ndarray, int]] = {}  # see _shut_in
        self.moves: dict[tuple, tuple[Move | None, int]] = {}  # see plan_move

    # ------------------------------------------------------------------ helpers

    def _tick(self) -> None:
        work.charge(work.TICK)
        if self.meter.us > self.work_stop:
            self.spent = "work"
            raise _OutOfTime
        if time.process_time() > self.deadline:
            self.spent = "time"
            raise _OutOfTime
        if self.step_stop is not None and self.evaluations > self.step_stop:
            raise _StepTooLong

    def _others(self, P: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        keep = np.arange(self.n) != m
        return P[keep], self.R[keep]

    def _placed(self, P: np.ndarray) -> np.ndarray:
        return np.all(P == self.G, axis=1)

    def remaining(self, P: np.ndarray) -> list[int]:
        """The parts not yet exactly at their goals (placements are exact)."""
        return [int(i) for i in np.flatnonzero(~np.all(P == self.G, axis=1))]

    # ------------------------------------------------------------------ robot travel

    def robot_field(self, P: np.ndarray, r: np.ndarray) -> _Field:
        free = self.grid.free(self.robot, P, self.R, self.eps)
        src = self.grid.connect(r, free, self._robot_vis(P))
        return _Field(P.copy(), r.copy(), free, self.grid.search(free, src))

    def _home_field(self) -> _Field:
        hf = self.home_fields.get(id(self.grid))
        if hf is None:
            assert self.home is not None
            hf = self.home_fields[id(self.grid)] = self.robot_field(self.G, self.home)
        return hf

    def _reach_home(self, q: np.ndarray) -> np.ndarray:
        """Whether the robot at each point (M, 2) could walk home once every part is placed."""
        return np.isfinite(self._travel(self._home_field(), q)[0])

    def _robot_vis(self, P: np.ndarray) -> Visible:
        return lambda a, b: self.robot.clear(a, b, P, self.R, self.box, self.eps)

    def _travel(self, f: _Field, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimated travel to each point (M, 2): exact where in sight (node -1), else the
        grid distance to a nearby node plus the last leg (inf where unreachable).
        """
        vis = self._robot_vis(f.P)
        cost = np.full(len(q), np.inf)
        node = np.full(len(q), -1)
        direct = vis(f.r, q)
        cost[direct] = np.linalg.norm(q[direct] - f.r, axis=1)
        rest = np.flatnonzero(~direct)
        if rest.size:
            cost[rest], node[rest] = self.grid.reach(f.search, q[rest], f.free, vis)
        return cost, node

    def _travel_path(self, f: _Field, q: np.ndarray, node: int) -> np.ndarray | None:
        if node < 0:
            return np.array([f.r, q])
        return shortcut(np.vstack([f.r, self.grid.path(f.search, node), q]), self._robot_vis(f.P))

    # ------------------------------------------------------------------ one move

    def _contacts(self, P: np.ndarray, m: int, f: _Field, units: np.ndarray,
                  dest: np.ndarray | None) -> list[tuple[float, np.ndarray, int]]:
        """Contact offsets the robot can reach (and, with ``dest``, that still fit there):
        (estimated travel, offset, travel node), one per direction in ``units``.
        """
        C, RC = self._others(P, m)
        offs = (self.robot_radius + self.R[m] + self.gap) * units
        ok = self.robot.gaps(P[m] + offs, C, RC, self.box) > self.eps
        if dest is not None:
            ok &= self.robot.gaps(dest + offs, C, RC, self.box) > self.eps
        offs = offs[ok]
        travel, node = self._travel(f, P[m] + offs)
        return [(float(t), o, int(nd)) for t, o, nd in zip(travel, offs, node) if math.isfinite(t)]

    def plan_move(self, P: np.ndarray, m: int, f: _Field, dest: np.ndarray | None = None,
                  guard: Callable[[], bool] | None = None, loose: int | None = None) -> Move | None:
        """The shortest move of part m to ``dest`` (its goal) over the contact angles, or None.

        Branch and bound over the contact directions: each is bounded below by its travel
        plus the straight tow (if that is clear for the pair) or the part's own shortest
        path with no robot attached (one search shared by all directions; the pair's free
        space is a subset of it), and searched on the grid only while it can still win.
        ``guard()`` False refuses the move; it is asked only once the cheap refusals (the goal
        occupied, no contact direction) have not: the placement guard costs more than they do.
        """
        dest = self.G[m] if dest is None else dest
        # the same question comes back (a deeper unblock retries its first level's buffer moves,
        # the search revisits states): asked again, answer as before, settled nodes counted again
        key = (id(self.grid), self.strict, P.tobytes(), f.P.tobytes(), f.r.tobytes(), m, dest.tobytes(),
               guard is not None, loose)
        hit = self.moves.get(key)
        if hit is not None:
            self.grid.evaluations += hit[1]
            return None if hit[0] is None else dataclasses.replace(hit[0])
        if len(self.moves) > 20_000:
            self.moves.clear()
        before = self.grid.evaluations
        mv = self._plan_move(P, m, f, dest, guard, loose)
        # kept without the robot's field after the move (megabytes): a repeat's caller searches it again
        self.moves[key] = (None if mv is None else dataclasses.replace(mv, after=None), self.grid.evaluations - before)
        return mv

    def _plan_move(self, P: np.ndarray, m: int, f: _Field, dest: np.ndarray,
                   guard: Callable[[], bool] | None, loose: int | None) -> Move | None:
        C, RC = self._others(P, m)
        part = Body([[0.0, 0.0]], [self.R[m]])
        if part.gap(dest, C, RC, self.box) <= 0:
            return None  # the destination is occupied
        units = self.units
        d = dest - P[m]
        straight = float(np.linalg.norm(d))
        if straight > 0:
            units = np.vstack([-d / straight, d / straight, units])  # pushing from behind, pulling ahead
        cands = self._contacts(P, m, f, units, dest)
        if cands and self.home is not None and self.remaining(P) == [m] and np.array_equal(dest, self.G[m]):
            home = self._reach_home(dest + np.array([o for _, o, _ in cands]))  # the last move: end where home is
            cands = [c for c, ok in zip(cands, home) if ok]
        if cands:
            shut = self._shut_in(P, m, dest, np.array([o for _, o, _ in cands]), f, loose)
            cands = [c for c, s in zip(cands, shut) if not s]
        if not cands or (guard is not None and not guard()):
            return None
        # walling a part in does not depend on the grasp: if this move does, every grasp's does,
        # so it is refused before any tow is searched (the same answer as after: None)
        if self._walls_in(P, m, dest):
            return None
        part_clear = bool(part.clear(P[m], dest, C, RC, self.box, self.eps)[0])
        if part_clear:
            offs = np.array([o for _, o, _ in cands])
            line = self.robot.clear(P[m] + offs, dest + offs, C, RC, self.box, self.eps)
            bound = straight
        else:
            line = np.zeros(len(cands), dtype=bool)
            bound = self._part_bound(P, m, dest)
        lbs = [t + (straight if ln else bound) for (t, _, _), ln in zip(cands, line)]
        tows: dict[int, tuple[float, np.ndarray | None]] = {}  # k -> (limit searched, tow)
        refused: set[int] = set()
        while True:
            best: tuple[float, int] | None = None
            for k in np.argsort(lbs, kind="stable"):
                self._tick()
                travel = cands[k][0]
                if not math.isfinite(lbs[k]) or (best is not None and best[0] <= lbs[k]):
                    break
                if k in refused:
                    continue
                limit = np.inf if best is None else (best[0] - travel) * 1.1
                if k not in tows or (tows[k][1] is None and tows[k][0] < limit):
                    tow = np.array([P[m], dest]) if line[k] else self._tow(P, m, cands[k][1], dest, limit)
                    tows[k] = (limit, tow)
                tow = tows[k][1]
                if tow is not None and (best is None or travel + polyline_length(tow) < best[0]):
                    best = (travel + polyline_length(tow), int(k))
            if best is None:
                return None
            # only the winner is checked for shutting the robot in (a search of its own)
            _, o, node = cands[best[1]]
            after = self._escape(P, m, dest, o, f, walls=False)
            if after is not None:
                break
            refused.add(best[1])
        tow = tows[best[1]][1]
        travel_path = self._travel_path(f, P[m] + o, node)
        if travel_path is None or tow is None:
            return None
        return Move(m, travel_path, tow, o, after=after)

    def _part_bound(self, P: np.ndarray, m: int, dest: np.ndarray) -> float:
        """A lower estimate of any tow of part m to ``dest``: its own grid distance, the
        8-connected grid's worst inflation (about 8 %) taken off; inf if it cannot get there.
        """
        C, RC = self._others(P, m)
        part = Body([[0.0, 0.0]], [self.R[m]])

        def vis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return part.clear(a, b, C, RC, self.box, self.eps)

        free = self.grid.free(part, C, RC, self.eps)
        src = self.grid.connect(P[m], free, vis)
        if not src[0].size:
            return math.inf
        dist, _ = self.grid.reach(self.grid.search(free, src), dest[None], free, vis)
        return float(dist[0]) / 1.09

    def _tow(self, P: np.ndarray, m: int, o: np.ndarray, dest: np.ndarray, limit: float) -> np.ndarray | None:
        """The pair's shortest tow of part m (robot at offset ``o``) to ``dest`` on the grid, or None."""
        C, RC = self._others(P, m)
        pair = Body(np.vstack([(0.0, 0.0), o]), [self.R[m], self.robot_radius])

        def vis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return pair.clear(a, b, C, RC, self.box, self.eps)

        free = self.grid.free(pair, C, RC, self.eps)
        src = self.grid.connect(P[m], free, vis)
        if not src[0].size or not self._linked(free, src[0], dest):
            return None
        s = self.grid.search(free, src, limit)
        dist, node = self.grid.reach(s, dest[None], free, vis)
        if not math.isfinite(dist[0]):
            return None
        return shortcut(np.vstack([P[m], self.grid.path(s, int(node[0])), dest]), vis)

    def _linked(self, free: np.ndarray, src: np.ndarray, dest: np.ndarray) -> bool:
        """Whether some source node and some free node near ``dest`` (where a search's last leg
        may start) are in one 8-connected component of the free nodes: a search that cannot
        succeed is not run (labelling costs a tenth of a search)."""
        lab = self.grid.components(free)
        end = lab[self.grid.near(dest, 3.0 * self.grid.res)]
        return _meet(lab[src], end)

    def _reachable(self, f: _Field, i: int) -> bool:
        """Whether the robot's field reaches the grid ring around part i (cheap, approximate)."""
        if i not in f.reach:
            f.reach[i] = bool(np.isfinite(f.search.dist[self._ring(f.P[i], self.R[i])]).any())
        return f.reach[i]

    def _escape(self, P: np.ndarray, m: int, dest: np.ndarray, o: np.ndarray, f: _Field,
                walls: bool = True) -> _Field | None:
        """The robot's field after the move, or None if the move would shut the robot in.

        Placing a part can close the pocket the robot towed it from (or wedge the robot
        between the part and a wall off the grid): refuse moves after which some part still
        to be moved, reachable before, is no longer reachable. With ``walls``, also refuse
        it if it walls a part off its goal (``_walls_in``).
        """
        P2 = P.copy()
        P2[m] = dest
        need = [i for i in self.remaining(P2) if i != m and self._reachable(f, i)]
        f2 = self.robot_field(P2, dest + o)
        if not all(self._reachable(f2, i) for i in need):
            return None
        return None if walls and self._walls_in(P, m, dest) else f2

    def _shut_in(self, P: np.ndarray, m: int, dest: np.ndarray, offs: np.ndarray, f: _Field,
                 loose: int | None) -> np.ndarray:
        """For each grasp offset, whether ``_escape`` must refuse the move: the robot, left at
        ``dest`` + offset, is cut off from some part it reaches now, even with part ``loose``
        taken away (a relaxation: fewer obstacles only join regions, and the robot's sources
        here are all free nodes near it, in sight or not; so a cut here is a cut there).

        Cheap where ``_escape`` is dear: a labelling of the robot's free grid against a search
        of it, and one labelling serves every grasp and, with ``loose`` the part a buffer move
        parked, every spot tried for it (the greedy's unblock trials: most placements tried
        after a buffer move were refused because the filled cluster cuts the workspace in two,
        and each refusal cost a search of the robot's whole field). Refusing here what
        ``_escape`` would refuse leaves the plans as they were, and only saves work."""
        P2 = P.copy()
        P2[m] = dest
        need = [i for i in self.remaining(P2) if i != m and self._reachable(f, i)]
        if not need:
            return np.zeros(len(offs), dtype=bool)
        keep = np.ones(self.n, dtype=bool)
        if loose is not None and loose != m:
            keep[loose] = False
        C, RC = P2[keep], self.R[keep]
        key = (id(self.grid), C.tobytes(), RC.tobytes())
        hit = self.cuts.get(key)
        if hit is None:
            if len(self.cuts) > 64:
                self.cuts.clear()
            free = self.grid.free(self.robot, C, RC, self.eps)
            lab = self.grid.components(free)
            hit = self.cuts[key] = (free, lab, int(lab.max()) + 1)
        free, lab, n_lab = hit
        rings = [self._ring(P2[i], self.R[i]) for i in need]
        # in_ring[i, l]: part need[i]'s ring meets component l (0: blocked nodes, never the robot's)
        in_ring = np.zeros((len(need), n_lab), dtype=bool)
        in_ring[np.repeat(np.arange(len(need)), [len(x) for x in rings]), lab[np.concatenate(rings)]] = True
        in_ring[:, 0] = False
        # the robot's grid sources, loosened: every free node near it, in sight or not
        reach = 3.0 * self.grid.res
        near = self.grid.near(dest, float(np.sqrt((offs**2).sum(axis=1).max())) + reach)
        near = near[free[near]]
        d = ((self.grid.nodes[near][None] - (dest + offs)[:, None]) ** 2).sum(axis=2) <= reach**2
        mine = np.zeros((len(offs), n_lab), dtype=bool)
        a, b = np.nonzero(d)
        mine[a, lab[near[b]]] = True
        work.charge(work.CUT_TEST)
        met = in_ring.astype(np.int32) @ mine.T.astype(np.int32) > 0  # [i, a]: part i's ring in grasp a's region
        return np.asarray(~met.all(axis=0))

    def _ring(self, p: np.ndarray, radius: float) -> np.ndarray:
        """``_reachable``'s grid ring around a part of ``radius`` at ``p`` (cached per grid)."""
        key = (id(self.grid), p.tobytes(), float(radius))
        hit = self.rings.get(key)
        if hit is None:
            if len(self.rings) > 20_000:
                self.rings.clear()
            hit = self.rings[key] = self.grid.near(p, self.robot_radius + radius + 2 * self.grid.res)
        return hit

    def _walls_in(self, P: np.ndarray, m: int, dest: np.ndarray) -> bool:
        """Whether moving part m to ``dest`` walls a part still to be placed off its goal (its
        own disk, no robot: a cheap necessary condition, by connected components of its free
        grid nodes), among all the parts (only while placements are strict) or, for a
        placement, among the placed parts only (``_open``: the wall that will stay, refused
        always: nothing but taking placed parts off again could open it)."""
        P2 = P.copy()
        P2[m] = dest
        rem = self.remaining(P2)
        if self.strict and any(i != m and self._connected(P, i) and not self._connected(P2, i) for i in rem):
            return True
        if not np.array_equal(dest, self.G[m]):
            return False
        return any(i != m and self._open(P, i) and not self._open(P2, i) for i in rem)

    def _open(self, P: np.ndarray, i: int) -> bool:
        """``_connected`` among the placed parts only: whether part i could still slide to its
        goal if every part not yet placed were out of the way. Placed parts move again only
        to unblock, so a placement that closes this closes it for good, most likely."""
        return self._open_among(self._placed(P), i, P[i])

    def _open_among(self, placed: np.ndarray, i: int, at: np.ndarray) -> bool:
        """``_open`` for part i at ``at`` among the parts ``placed`` (i itself left out)."""
        placed = placed.copy()
        placed[i] = False
        key = (id(self.grid), -1 - i, placed.tobytes() + at.tobytes())
        if key not in self.connected:
            if len(self.connected) > 20_000:
                self.connected.clear()
            C, RC = self.G[placed], self.R[placed]  # placed parts sit exactly on their goals
            body = Body([[0.0, 0.0]], [self.R[i]])
            lab = self.grid.components(self.grid.free(body, C, RC, self.eps))
            near = 3.0 * self.grid.res
            a = lab[self.grid.near(at, near)]
            b = lab[self.grid.near(self.G[i], near)]
            self.connected[key] = _meet(a, b)
        return self.connected[key]

    def _homeward(self, P: np.ndarray, k: int) -> np.ndarray:
        """Grid nodes from which part k's disk could still slide to its goal among the placed
        parts (the walls that stay): a buffer spot elsewhere parks it in a pocket for good."""
        placed = self._placed(P)
        placed[k] = False
        key = (id(self.grid), k, placed.tobytes())
        if key not in self.homes:
            if len(self.homes) > 400:
                self.homes.clear()
            body = Body([[0.0, 0.0]], [self.R[k]])
            lab = self.grid.components(self.grid.free(body, P[placed], self.R[placed], self.eps))
            b = lab[self.grid.near(self.G[k], 3.0 * self.grid.res)]
            b = np.unique(b[b > 0])
            self.homes[key] = np.isin(lab, b) if b.size else np.ones(self.grid.n, dtype=bool)
        return self.homes[key]

    def _connected(self, P: np.ndarray, i: int) -> bool:
        """Whether part i's disk alone could still slide from where it is to its goal: some
        free node near each in one 8-connected component of its free grid nodes (cached per
        state: a pure function of the positions)."""
        key = (id(self.grid), i, P.tobytes())
        if key not in self.connected:
            if len(self.connected) > 20_000:
                self.connected.clear()
            self.connected[key] = self._components(P, i)
        return self.connected[key]

    def _components(self, P: np.ndarray, i: int) -> bool:
        C, RC = self._others(P, i)
        lab = self.grid.components(self.grid.free(Body([[0.0, 0.0]], [self.R[i]]), C, RC, self.eps))
        near = 3.0 * self.grid.res
        a = lab[self.grid.near(P[i], near)]
        b = lab[self.grid.near(self.G[i], near)]
        return _meet(a, b)

    # ------------------------------------------------------------------ order

    def order(self, P: np.ndarray, r: np.ndarray, rem: list[int]) -> list[int]:
        """Topological order of the dependency graph over ``rem`` (see the module docstring)."""
        idx = np.asarray(rem)
        Pr, Gr, Rr = P[idx], self.G[idx], self.R[idx]
        rad = Rr[:, None] + Rr[None, :]  # [a, b]: rho_u + rho_v
        # w[a, b]: weight of "rem[a] moves before rem[b]"
        w = 3.0 * (np.linalg.norm(Pr[:, None] - Gr[None], axis=2) < rad + self.eps)  # u sits on v's goal
        w += point_segment_distance(Pr, Pr, Gr) < rad  # u sits on v's corridor
        w += (point_segment_distance(Gr, Pr, Gr) < rad).T  # u, once placed, would sit on v's corridor
        np.fill_diagonal(w, 0.0)
        key = np.linalg.norm(Pr - r, axis=1) + np.linalg.norm(Pr - Gr, axis=1)
        if self.rng is not None:  # a restart of the search: another order near the greedy one
            w = w * self.rng.uniform(0.5, 1.5, w.shape)
            key = key * self.rng.uniform(0.5, 1.5, key.shape)
        left = np.ones(len(rem), dtype=bool)
        out = []
        while left.any():
            indeg = np.where(left, w[left].sum(axis=0), np.inf)
            cand = np.flatnonzero(indeg == indeg.min())
            pick = int(cand[np.argmin(key[cand])])
            out.append(rem[pick])
            left[pick] = False
        return out

    # ------------------------------------------------------------------ buffers

    def blockers(self, P: np.ndarray, j: int) -> list[int]:
        """Parts that may keep part j from its goal, most likely first."""
        reach = 2 * self.robot_radius
        # every part at once, the same arithmetic as one at a time (a row's norm is its own)
        rad = self.R + self.R[j]
        dg = np.linalg.norm(P - self.G[j], axis=1)
        corr = point_segment_distance(P, P[j], self.G[j])[:, 0] - rad
        dp = np.linalg.norm(P - P[j], axis=1)
        cls = np.select([dg < rad + self.eps, dg < rad + reach, corr < reach, dp < rad + reach], [0, 1, 2, 3], 4)
        cls[j] = 4
        scored = sorted((int(c), float(d), k) for k, (c, d) in enumerate(zip(cls.tolist(), dg.tolist())) if c < 4)
        return [k for _, _, k in scored[:BLOCKERS_PER_PART]]

    def _node_dist(self, p: np.ndarray) -> np.ndarray:
        """Distance from every grid node to point p (cached: buffer masks ask for goals often)."""
        key = (id(self.grid), p.tobytes())
        if key not in self.node_dists:
            if len(self.node_dists) > 400:
                self.node_dists.clear()
            self.node_dists[key] = np.linalg.norm(self.grid.nodes - p, axis=1)
        return self.node_dists[key]

    def _node_seg_dist(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Distance from every grid node to segment a-b (cached like _node_dist)."""
        key = (id(self.grid), a.tobytes() + b.tobytes())
        if key not in self.node_dists:
            if len(self.node_dists) > 400:
                self.node_dists.clear()
            self.node_dists[key] = point_segment_distance(self.grid.nodes, a, b)[:, 0]
        return self.node_dists[key]

    def _spot_masks(self, P: np.ndarray, k: int, j: int) -> Iterator[np.ndarray]:
        """Acceptable buffer centres for part k (on the grid nodes), strictest first.

        To unblock another part j: off the goals of the parts still to be placed (with room
        for the robot at the strictest level), off their straight corridors, and away from
        j's goal. To re-grasp j itself (k == j: no contact direction fits both where it is
        and at its goal, e.g. from one corner to the opposite one): an open spot, where the
        robot can attach from any side. Lazy, level by level, and cached per state (the
        search revisits states): the masks are read-only.
        """
        key = (id(self.grid), k, j, P.tobytes())
        done = self.spots.get(key)
        if done is None:
            if len(self.spots) > 400:
                self.spots.clear()
            done = self.spots[key] = []
        for level in range(3):
            if level == len(done):
                mask = self._spot_level(P, k, j, level)
                mask.flags.writeable = False
                done.append(mask)
            yield done[level]

    def _disk_gaps(self, points: np.ndarray, k: int, C: np.ndarray, RC: np.ndarray) -> np.ndarray:
        """Part k's disk's gap at each point to the walls and the disks C (compiled:
        ``_disk_gaps_numpy``)."""
        work.charge(work.SPOT_POINT * len(points))
        return kernels.disk_gaps(points, self.box, float(self.R[k]), np.asarray(C, dtype=np.float64).reshape(-1, 2),
                                 np.asarray(RC, dtype=np.float64))

    def _disk_gaps_numpy(self, points: np.ndarray, k: int, C: np.ndarray, RC: np.ndarray) -> np.ndarray:
        """``_disk_gaps`` in NumPy: its definition."""
        gap = wall_gaps(points, self.box, self.R[k])
        for cc, rc in zip(C, RC):
            gap = np.minimum(gap, np.linalg.norm(points - cc, axis=1) - rc - self.R[k])
        return gap

    def _spot_level(self, P: np.ndarray, k: int, j: int, level: int) -> np.ndarray:
        c = self.grid.nodes
        rem = [i for i in self.remaining(P) if i != k]
        room = 2 * self.robot_radius

        def off_goals(extra: float) -> np.ndarray:
            ok = np.ones(len(c), dtype=bool)
            for i in rem + ([] if k == j else [k]):
                ok &= self._node_dist(self.G[i]) > self.R[k] + self.R[i] + extra
            return ok

        def off_corridors(extra: float) -> np.ndarray:
            ok = np.ones(len(c), dtype=bool)
            for i in rem:
                seg = self._node_seg_dist(P[i], self.G[i])
                ok &= seg > self.R[k] + self.R[i] + (extra if i == j else 0.0)
            return ok

        if k == j:
            open_ = self._open_spots(P, k)
            if level == 0:
                return open_ & off_goals(room) & off_corridors(0.0)
            return open_ & off_goals(0.0) if level == 1 else open_
        near_j = self._node_dist(self.G[j]) - self.R[k] - self.R[j]
        if level == 0:
            return off_goals(room) & off_corridors(room)
        if level == 1:
            return off_goals(0.0) & off_corridors(0.0) & (near_j > room)
        return off_goals(0.0) & (near_j > self.robot_radius)

    def _open_spots(self, P: np.ndarray, k: int) -> np.ndarray:
        """Grid nodes where part k's disk has room for the robot all round (re-grasp spots), the
        same at every level of ``_spot_level``: cached per state."""
        key = (id(self.grid), k, P.tobytes())
        hit = self.opens.get(key)
        if hit is None:
            if len(self.opens) > 100:
                self.opens.clear()
            C, RC = self._others(P, k)
            hit = self.opens[key] = self._disk_gaps(self.grid.nodes, k, C, RC) > 2 * self.robot_radius + 4 * self.eps
        return hit

    def _tow_fields(self, P: np.ndarray, k: int, f: _Field) -> list[tuple[float, np.ndarray, int, Search]]:
        """Shortest-path fields of part k in tow, from where it is, for up to BUFFER_ANGLES
        reachable contact directions spread around it (cached per state in ``f``).
        """
        if k in f.tows:
            return f.tows[k]
        C, RC = self._others(P, k)
        cands = self._contacts(P, k, f, self.units, None)
        if len(cands) > BUFFER_ANGLES:
            cands = [cands[i] for i in np.linspace(0, len(cands) - 1, BUFFER_ANGLES).round().astype(int)]
        out = []
        for travel, o, node in cands:
            self._tick()
            pair = Body(np.vstack([(0.0, 0.0), o]), [self.R[k], self.robot_radius])
            free = self.grid.free(pair, C, RC, self.eps)
            src = self.grid.connect(P[k], free, self._clear_check(pair, C, RC))
            if src[0].size:
                out.append((travel, o, node, self.grid.search(free, src)))
        f.tows[k] = out
        return out

    def _unbanned(self, k: int) -> np.ndarray:
        """Grid nodes part k may be parked on: away from the spots the search banned for it
        (parking it there led to a dead end, see _search); everywhere in the greedy plan."""
        # bans only grow between resets (a new list), so each is applied once per grid and part
        key = (id(self.grid), k)
        bans, seen, ok = self.unbanned.get(key, (None, 0, None))
        if bans is not self.bans or ok is None:
            seen, ok = 0, np.ones(self.grid.n, dtype=bool)
        else:
            ok = ok.copy()
        for i, spot in self.bans[seen:]:
            if i == k:
                ok &= np.linalg.norm(self.grid.nodes - spot, axis=1) >= 2 * self.R[k]
        ok.flags.writeable = False
        self.unbanned[key] = (self.bans, len(self.bans), ok)
        return ok

    def _clear_check(self, pair: Body, C: np.ndarray, RC: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """Whether ``pair`` sweeps clear between reference points a and b (for grid searches)."""
        return lambda a, b: pair.clear(a, b, C, RC, self.box, self.eps)

    def buffer_moves(self, P: np.ndarray, k: int, j: int, f: _Field, per_level: int = 2) -> Iterator[Move]:
        """Cheapest buffer moves of part k (to unblock part j), a few per strictness level,
        cheapest level first. Lazy: the caller mostly stops at the first that helps, so the
        paths (and the looser levels) of the others are never built."""
        C, RC = self._others(P, k)
        fields = self._tow_fields(P, k, f)
        seen: set[int] = set()
        allowed = self._unbanned(k) & self._homeward(P, k)
        for mask in self._spot_masks(P, k, j):
            mask = mask & allowed
            idx = np.flatnonzero(mask)
            found = []
            for travel, o, node, s in fields:
                spot = kernels.masked_argmin(s.dist, idx)
                if mask[spot] and math.isfinite(s.dist[spot]) and spot not in seen:
                    found.append((travel + float(s.dist[spot]), spot, o, s, node))
            for _, spot, o, s, node in sorted(found, key=lambda x: x[0])[:per_level]:
                seen.add(spot)
                pair = Body(np.vstack([(0.0, 0.0), o]), [self.R[k], self.robot_radius])
                pts = np.vstack([P[k], self.grid.path(s, spot)])
                tow = shortcut(pts, self._clear_check(pair, C, RC))
                travel_path = self._travel_path(f, P[k] + o, node)
                if tow is not None and travel_path is not None:
                    yield Move(k, travel_path, tow, o, buffer=True)

    def _regrasp_first(self, P: np.ndarray, j: int, f: _Field) -> bool:
        """Whether part j's own grasp is the problem: reachable, goal free, but no contact
        direction fits both where it is and at its goal.
        """
        C, RC = self._others(P, j)
        if Body([[0.0, 0.0]], [self.R[j]]).gap(self.G[j], C, RC, self.box) <= 0:
            return False
        # ``_contacts`` without and with the goal, sharing the travel estimate
        offs = (self.robot_radius + self.R[j] + self.gap) * self.units
        here = self.robot.gaps(P[j] + offs, C, RC, self.box) > self.eps
        if not here.any():
            return False
        reached = np.isfinite(self._travel(f, P[j] + offs[here])[0])
        at_goal = self.robot.gaps(self.G[j] + offs[here], C, RC, self.box) > self.eps
        return bool(reached.any()) and not bool((reached & at_goal).any())

    def unblock(self, P: np.ndarray, order: list[int], f: _Field, depth: int = 1) -> list[Move] | None:
        """Up to ``depth`` buffer moves and the placement they make possible, or None.

        The first level tries every stuck part in order; deeper levels stay with the same
        part and only its likeliest helpers (re-grasping it, its two first blockers), which
        keeps the search small: it runs only when no pair of moves helps.
        """
        for j in order if depth == 1 else order[:3]:
            chain = self._unblock_part(P, j, f, depth)
            if chain is not None:
                return chain
        return None

    def _unblock_part(self, P: np.ndarray, j: int, f: _Field, depth: int,
                      used: tuple[int, ...] = ()) -> list[Move] | None:
        ks = self.blockers(P, j)
        ks = [j, *ks] if self._regrasp_first(P, j, f) else [*ks, j]
        if depth > 1 or used:
            ks = ks[:3]
        for k in ks:
            if self.buffered[k] + used.count(k) >= self.buffer_cap:
                continue
            if depth == 1 and not self._helps(P, j, k):
                continue  # no spot of k's helps: not one of its buffer moves is worth trying
            for bm in self.buffer_moves(P, k, j, f, per_level=1 if used else 2):
                self._tick()
                P2 = P.copy()
                P2[k] = bm.tow[-1]
                f2 = self.robot_field(P2, bm.tow[-1] + bm.offset)
                mv = self.plan_move(P2, j, f2, guard=functools.partial(self._peel_ok, P2, j), loose=k)
                if mv is not None:
                    return [bm, mv]
                if depth > 1:
                    rest = self._unblock_part(P2, j, f2, depth - 1, (*used, k))
                    if rest is not None:
                        return [bm, *rest]
        return None

    def _helps(self, P: np.ndarray, j: int, k: int) -> bool:
        """Whether a buffer move of part k might let part j be placed next: False only when
        a test that holds alike for every spot of k's fails. The placement guard (``_peel_ok``)
        sees the same placed parts after any of them (k off its goal, never on it: the spots
        keep off it), and so does ``_walls_off``; ``_could_place`` has k gone. Cheapest first."""
        placed = self._placed(P)
        if k != j:
            placed[k] = False
        after = placed.copy()
        after[j] = True
        return not self._walls_off(placed, after, P, j, k) and (k == j or self._could_place(P, j, k)) \
            and self._peelable(after)

    def _walls_off(self, placed: np.ndarray, after: np.ndarray, P: np.ndarray, j: int, k: int) -> bool:
        """Whether placing part j walls off, among the placed parts, some part other than j and k
        (``_walls_in``'s refusal that always holds): the same after every buffer move of k, since
        it sees only the placed parts (k off its goal) and the others where they are."""
        return any(self._open_among(placed, i, P[i]) and not self._open_among(after, i, P[i])
                   for i in np.flatnonzero(~after).tolist() if i != k)

    def _could_place(self, P: np.ndarray, j: int, k: int) -> bool:
        """Whether part j could be towed to its goal at all were part k gone: a relaxation of
        ``plan_move`` after any buffer move of k (fewer obstacles, the robot's travel ignored),
        so when it fails, every buffer move of k fails to unblock j and none is tried.

        Its disk alone first (one labelling: the pair's free space lies inside the disk's), then
        the pair for each contact direction that fits at both ends; a direction passes on a
        clear straight tow or a source linked to the goal, the tests ``plan_move`` needs. Cached
        per state: the greedy asks it again after every placement elsewhere.
        """
        key = (id(self.grid), j, k, P.tobytes())
        hit = self.could.get(key)
        if hit is not None:
            return hit
        if len(self.could) > 20_000:
            self.could.clear()
        keep = (np.arange(self.n) != j) & (np.arange(self.n) != k)
        C, RC = P[keep], self.R[keep]
        dest = self.G[j]

        def linked(body: Body) -> bool:
            if body.clear(P[j], dest, C, RC, self.box, self.eps)[0]:
                return True
            free = self.grid.free(body, C, RC, self.eps)
            src = self.grid.connect(P[j], free, self._clear_check(body, C, RC))
            return bool(src[0].size) and self._linked(free, src[0], dest)

        ok = Body([[0.0, 0.0]], [self.R[j]]).gap(dest, C, RC, self.box) > 0 and linked(Body([[0.0, 0.0]], [self.R[j]]))
        if ok:
            d = dest - P[j]
            straight = float(np.linalg.norm(d))
            units = self.units if straight == 0 else np.vstack([-d / straight, d / straight, self.units])
            offs = (self.robot_radius + self.R[j] + self.gap) * units
            fits = (self.robot.gaps(P[j] + offs, C, RC, self.box) > self.eps) \
                & (self.robot.gaps(dest + offs, C, RC, self.box) > self.eps)
            ok = False
            for o in offs[fits]:
                self._tick()
                if linked(Body(np.vstack([(0.0, 0.0), o]), [self.R[j], self.robot_radius])):
                    ok = True
                    break
        self.could[key] = ok
        return ok

    # ------------------------------------------------------------------ relocation

    def _goal_free(self, P: np.ndarray, i: int) -> bool:
        C, RC = self._others(P, i)
        return Body([[0.0, 0.0]], [self.R[i]]).gap(self.G[i], C, RC, self.box) > 0

    def _score(self, P: np.ndarray, f: _Field, rem: list[int]) -> tuple[int, int]:
        """How close a state is to a placement: (parts the robot reaches whose goal is free,
        parts it reaches plus parts whose goal is free), cheap proxies of what can move next."""
        reach = [self._reachable(f, i) for i in rem]
        free = [self._goal_free(P, i) for i in rem]
        return sum(a and b for a, b in zip(reach, free)), sum(reach) + sum(free)

    def _spread_spots(self, D: np.ndarray, mask: np.ndarray, k: int) -> list[int]:
        """Up to RELOCATE_SPOTS candidate buffer nodes: the nearest acceptable one, then the
        ones farthest from those already picked (farthest-point sampling), so that moves of
        every length are tried."""
        ok = np.flatnonzero(mask & np.isfinite(D))
        if not ok.size:
            return []
        picked = [int(ok[np.argmin(D[ok])])]
        pts = self.grid.nodes[ok]
        near = np.linalg.norm(pts - self.grid.nodes[picked[0]], axis=1)
        while len(picked) < RELOCATE_SPOTS:
            i = int(np.argmax(near))
            if near[i] < (1.0 if self.relaxed else 2.0) * self.R[k]:  # the search: shorter moves too
                break
            picked.append(int(ok[i]))
            near = np.minimum(near, np.linalg.norm(pts - pts[i], axis=1))
        return picked

    def _off_goals(self, P: np.ndarray, k: int, rem: list[int]) -> list[np.ndarray]:
        """Buffer centres for part k off the goals of the other parts still to be placed:
        with room for the robot between (first), or just not overlapping them."""
        c = self.grid.nodes
        d = np.full(len(c), np.inf)
        for i in rem:
            if i != k:
                d = np.minimum(d, self._node_dist(self.G[i]) - self.R[k] - self.R[i])
        levels = [d > 2 * self.robot_radius, d > self.eps]
        return [*levels, np.ones(len(c), dtype=bool)] if self.relaxed else levels  # the search: on a goal too

    def relocate(self, P: np.ndarray, f: _Field, rem: list[int]) -> list[Move] | None:
        """A buffer move of a part the robot reaches that opens the way: to a spot off the
        remaining goals, chosen by the state it leaves (``_score``: parts reachable, goals
        freed). The best few are tried for a placement right after; failing that, the best
        buffer move alone if it improves the score (so the plan cannot cycle: every step
        raises (parts placed, score) lexicographically), else None.
        """
        base = self._score(P, f, rem)
        found = []  # (score, cost, k, spot, field)
        for k in rem:
            if self.buffered[k] >= self.buffer_cap or not self._reachable(f, k):
                continue
            fields = self._tow_fields(P, k, f)
            if not fields:
                continue
            cost = np.array([tr + s.dist[: self.grid.n] for tr, _, _, s in fields])
            which = np.argmin(cost, axis=0)
            D = cost[which, np.arange(self.grid.n)]
            spots: list[int] = []
            allowed = self._unbanned(k) & self._homeward(P, k)
            for mask in self._off_goals(P, k, rem):
                spots += [x for x in self._spread_spots(D, mask & allowed, k) if x not in spots]
            for spot in spots:
                self._tick()
                tr, o, node, srch = fields[int(which[spot])]
                P2 = P.copy()
                P2[k] = self.grid.nodes[spot]
                f2 = self.robot_field(P2, P2[k] + o)
                found.append((self._score(P2, f2, rem), float(D[spot]), k, spot, int(which[spot]), f2))
        found.sort(key=lambda x: (-x[0][0], -x[0][1], x[1]))
        best: Move | None = None
        for score, _, k, spot, w, f2 in found[:RELOCATE_TRIES]:
            if score <= base:
                break
            travel, o, node, srch = self._tow_fields(P, k, f)[w]
            C, RC = self._others(P, k)
            pair = Body(np.vstack([(0.0, 0.0), o]), [self.R[k], self.robot_radius])
            tow = shortcut(np.vstack([P[k], self.grid.path(srch, spot)]), self._clear_check(pair, C, RC))
            travel_path = self._travel_path(f, P[k] + o, node)
            if tow is None or travel_path is None:
                continue
            bm = Move(k, travel_path, tow, o, buffer=True, after=f2)
            best = best or bm
            P2 = P.copy()
            P2[k] = tow[-1]
            for m in self.order(P2, tow[-1] + o, rem):
                if self._reachable(f2, m) and self._goal_free(P2, m) and self._peel_ok(P2, m):
                    mv = self.plan_move(P2, m, f2)
                    if mv is not None:
                        return [bm, mv]
        return [best] if best is not None else None

    def regrasp(self, P: np.ndarray, f: _Field, order: list[int]) -> list[Move] | None:
        """Two tows of one part, with a change of grasp between: when part j's goal is free and
        the robot reaches j, but no single contact direction both fits the way and ends in
        the goal pocket. The change happens at the grid node q that minimises the travel, the
        tow there with grasp o1 (forward fields from where j is) and the tow on with a grasp
        o2 that fits at the goal (fields searched back from the goal); the robot must be able
        to walk around j from o1 to o2 at q.
        """
        n = self.grid.n
        for j in order:
            if self.buffered[j] >= self.buffer_cap or not self._reachable(f, j) or not self._goal_free(P, j):
                continue
            if not self._peel_ok(P, j):
                continue
            fwd = self._tow_fields(P, j, f)
            if not fwd:
                continue
            C, RC = self._others(P, j)
            offs = (self.robot_radius + self.R[j] + self.gap) * self.units
            offs = offs[self.robot.gaps(self.G[j] + offs, C, RC, self.box) > self.eps]
            if len(offs) > BUFFER_ANGLES:
                offs = offs[np.linspace(0, len(offs) - 1, BUFFER_ANGLES).round().astype(int)]
            found = []
            for o2 in offs:
                self._tick()
                pair2 = Body(np.vstack([(0.0, 0.0), o2]), [self.R[j], self.robot_radius])
                free2 = self.grid.free(pair2, C, RC, self.eps)
                src = self.grid.connect(self.G[j], free2, self._clear_check(pair2, C, RC))
                if not src[0].size:
                    continue
                back = self.grid.search(free2, src)
                for k, (travel, _, _, s1) in enumerate(fwd):
                    tot = travel + s1.dist[:n] + back.dist[:n]
                    q = int(np.argmin(tot))
                    if math.isfinite(tot[q]):
                        found.append((float(tot[q]), q, k, o2, back))
            found.sort(key=lambda x: x[0])
            allowed = self._unbanned(j)
            found = [x for x in found if allowed[x[1]]]
            for _, q, k, o2, back in found[:RELOCATE_TRIES]:
                self._tick()
                _, o1, node, s1 = fwd[k]
                pair1 = Body(np.vstack([(0.0, 0.0), o1]), [self.R[j], self.robot_radius])
                pair2 = Body(np.vstack([(0.0, 0.0), o2]), [self.R[j], self.robot_radius])
                qp = self.grid.nodes[q]
                tow1 = shortcut(np.vstack([P[j], self.grid.path(s1, q)]), self._clear_check(pair1, C, RC))
                travel1 = self._travel_path(f, P[j] + o1, node)
                P2 = P.copy()
                P2[j] = qp
                f2 = self.robot_field(P2, qp + o1)
                cost2, node2 = self._travel(f2, (qp + o2)[None])
                if tow1 is None or travel1 is None or not math.isfinite(cost2[0]):
                    continue
                travel2 = self._travel_path(f2, qp + o2, int(node2[0]))
                tow2 = shortcut(np.vstack([self.grid.path(back, q)[::-1], self.G[j]]), self._clear_check(pair2, C, RC))
                after = self._escape(P2, j, self.G[j], o2, f2)
                if travel2 is None or tow2 is None or after is None:
                    continue
                return [Move(j, travel1, tow1, o1, buffer=True), Move(j, travel2, tow2, o2, after=after)]
        return None

    def towing_graph(self, P: np.ndarray, f: _Field, order: list[int]) -> list[Move] | None:
        """The search's last way to place a part: a tow that changes grasp on the way as often
        as it needs (``_towing_graph_move``), for the first TOW_GRAPH_TRIES parts in order whose
        goal is free, that the robot reaches and whose placement keeps the rest peelable."""
        tried = 0
        for m in order:
            if tried >= TOW_GRAPH_TRIES:
                break
            if not self._reachable(f, m) or not self._goal_free(P, m) or not self._peel_ok(P, m):
                continue
            tried += 1
            step = self._towing_graph_move(P, m, f)
            if step is not None:
                return step
        return None

    def _towing_graph_move(self, P: np.ndarray, m: int, f: _Field) -> list[Move] | None:
        """Part m towed to its goal with changes of grasp on the way, as moves, or None.

        A single grasp must fit the whole way; in a cluttered workspace the way often has a
        bend that no one grasp gets round (pulled along a wall, then pushed down a gap too
        narrow for the robot beside the part). So: one grid layer per grasp (TOW_GRASPS
        directions), where the pair robot + part fits, and links between neighbouring grasps
        at the nodes where the robot can walk round the part from one contact to the next (by
        the corner where the two contacts' tangents meet, so the walk keeps the gap to the
        part). One Dijkstra over the stack gives the shortest tow with its changes of grasp;
        every tow is shortcut and every walk checked exactly, and the plan is refused if any
        fails. Each change of grasp is a move of its own (walk round, tow on).
        """
        C, RC = self._others(P, m)
        dest = self.G[m]
        grid, n, K = self.grid, self.grid.n, TOW_GRASPS
        rho = self.robot_radius + self.R[m] + self.gap
        a = 2 * np.pi * np.arange(K) / K
        offs = rho * np.column_stack([np.cos(a), np.sin(a)])
        b = a + np.pi / K
        corners = rho / math.cos(np.pi / K) * np.column_stack([np.cos(b), np.sin(b)])  # between k and k + 1
        pairs = [Body(np.vstack([(0.0, 0.0), o]), [self.R[m], self.robot_radius]) for o in offs]
        layers = np.array([grid.free(pair, C, RC, self.eps) for pair in pairs])
        self._tick()
        walk = 2 * rho * math.tan(np.pi / K) + TOW_REGRASP_COST
        links = [(k, (k + 1) % K, layers[k] & layers[(k + 1) % K]
                  & grid.free(Body([c], [self.robot_radius]), C, RC, self.eps), walk)
                 for k, c in enumerate(corners)]
        # the sources: the contacts the robot reaches, each joined to its layer's nodes
        ok = np.flatnonzero(self.robot.gaps(P[m] + offs, C, RC, self.box) > self.eps)
        travel, tnode = self._travel(f, P[m] + offs[ok]) if ok.size else (np.empty(0), np.empty(0, dtype=int))
        src_idx, src_d, first = [], [], {}
        for k, t, nd in zip(ok.tolist(), travel, tnode):
            if not math.isfinite(t):
                continue
            idx, d = grid.connect(P[m], layers[k], self._clear_check(pairs[k], C, RC))
            src_idx.append(idx + k * n)
            src_d.append(d + t)
            first[int(k)] = (float(t), int(nd))
        if not src_idx:
            return None
        s = grid.search_layers(layers, links, (np.concatenate(src_idx), np.concatenate(src_d)))
        self._tick()
        # the end: a grasp that fits at the goal, through a nearby node of its layer
        best = (math.inf, -1, -1)
        for g in np.flatnonzero(self.robot.gaps(dest + offs, C, RC, self.box) > self.eps).tolist():
            sub = Search(s.dist[g * n:(g + 1) * n], s.pred, -1)
            d, node = grid.reach(sub, dest[None], layers[g], self._clear_check(pairs[g], C, RC))
            if d[0] < best[0]:
                best = (float(d[0]), g, int(node[0]))
        if not math.isfinite(best[0]):
            return None
        path: list[tuple[int, int]] = []
        x = best[1] * n + best[2]
        while x >= 0 and x != s.source:
            path.append((x // n, x % n))
            x = int(s.pred[x])
        path.reverse()
        # split into tows (a layer's run of nodes) and walks (changes of layer at one node)
        segments: list[tuple[int, list[int]]] = []
        for k, v in path:
            if segments and segments[-1][0] == k:
                segments[-1][1].append(v)
            else:
                segments.append((k, [v]))
        moves: list[Move] = []
        start = P[m]
        k_prev = tow_k = -1  # the grasp of the last layer passed, of the last tow
        walk_pts: list[np.ndarray] = []
        obstacles = (np.vstack([C, P[m][None]]), np.r_[RC, self.R[m]])
        for i, (k, nodes) in enumerate(segments):
            last = i == len(segments) - 1
            # after a change of grasp the tow starts at the node where it happened, nodes[0]
            ahead = nodes if i == 0 else nodes[1:]
            pts = np.vstack([start[None], grid.nodes[ahead]] + ([dest[None]] if last else []))
            if i > 0:
                v = grid.nodes[nodes[0]]
                step = 1 if (k - k_prev) % K == 1 else -1
                walk_pts.append(v + corners[k_prev if step == 1 else k])
                walk_pts.append(v + offs[k])
                if len(pts) == 1 and not last:  # only passing through this grasp
                    k_prev = k
                    continue
                walk = np.vstack([v + offs[tow_k], *walk_pts])
                ob = (obstacles[0].copy(), obstacles[1])
                ob[0][-1] = v
                if not self.robot.clear(walk[:-1], walk[1:], ob[0], ob[1], self.box, self.eps).all():
                    return None
            else:
                walk = self._travel_path(f, P[m] + offs[k], first[k][1])
                if walk is None:
                    return None
            tow = shortcut(pts, self._clear_check(pairs[k], C, RC)) if len(pts) > 1 else None
            if tow is None:
                return None
            moves.append(Move(m, walk, tow, offs[k]))
            start, k_prev, tow_k, walk_pts = tow[-1], k, k, []
        if not moves or not np.array_equal(moves[-1].tow[-1], dest):
            return None
        self._tick()
        before = P.copy()
        for mv in moves[:-1]:
            before[m] = mv.tow[-1]
        after = self._escape(before, m, dest, moves[-1].offset, f, walls=False)
        if after is None or self._walls_in(P, m, dest):
            return None
        moves[-1].after = after
        return moves

    def _peel_ok(self, P: np.ndarray, m: int) -> bool:
        """Whether placing part m now leaves the parts still to be placed a way in: peeling
        their goals (each needs a free contact direction among the goals still present and
        the parts already placed) must take them all off. Placed parts are moved again only
        to unblock, so a placement that fails this would most likely wall the rest in (exact
        arcs, as the feasibility check's goal-pocket, with no tolerance slack)."""
        placed = np.all(P == self.G, axis=1)
        placed[m] = True
        return self._peelable(placed)

    def _peelable(self, placed: np.ndarray) -> bool:
        """``_peel_ok`` for the parts ``placed`` (the one to place among them)."""
        key = placed.tobytes()
        if key not in self.peels:
            present = np.ones(self.n, dtype=bool)
            todo = np.flatnonzero(~placed).tolist()
            while todo:  # taking parts off only frees the others: peel all that can go at once
                work.charge(work.CONTACT_FREEDOM * len(todo))
                off = [i for i in todo if has_contact(i, self.G, self.R, present, self.box, self.robot_radius,
                                                      0.0, 0.0, self.gap)]
                if not off:
                    break
                present[off] = False
                todo = [i for i in todo if i not in off]
            self.peels[key] = not todo
        return self.peels[key] and self._pair_peel_ok(placed)

    def _pair_peel_ok(self, placed: np.ndarray) -> bool:
        """Assembly by disassembly, for the pair: whether the goals not in ``placed`` can be
        taken off one by one, each towed out of its goal (``_pair_out``) among the goals still
        present and the placed parts. Then every one of them has a way in among the placed
        parts, in the reverse order; the contact-freedom peel above only asks for a free
        direction at the goal, not for a way out for the robot and the part together."""
        key = (id(self.grid), placed.tobytes())
        if key not in self.pair_peels:
            present = np.ones(self.n, dtype=bool)
            todo = np.flatnonzero(~placed).tolist()
            while todo:  # taking parts off only frees the others: peel all that can go at once
                off = [i for i in todo if self._pair_out(i, present)]
                if not off:
                    break
                present[off] = False
                todo = [i for i in todo if i not in off]
            self.pair_peels[key] = not todo
        return self.pair_peels[key]

    def _pair_out(self, i: int, present: np.ndarray) -> bool:
        """Whether the pair, part i at its goal with some grasp, lies in the main part of its
        free space among the goals of ``present``: a class of at least half the largest one's
        nodes, where a class joins the components of the TOW_GRASPS grasp layers that the robot
        can walk round between (as ``_towing_graph_move`` links them), so that a workspace cut
        into strips for any one grasp still counts as one."""
        key = (i, present.tobytes())
        if key not in self.pair_outs:
            self._tick()
            self.pair_outs[key] = self._pair_classes(i, present)
        return self.pair_outs[key]

    def _pair_layers(self, i: int,
                     present: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray] | None:
        """The pair peel's grids: for each of the TOW_GRASPS grasps, where the pair (part i, the
        robot at that grasp) fits among the goals of ``present`` (i's own excepted); for each
        grasp k, where it fits with both grasps k and k + 1 and the robot can walk round between
        them; the guard grid's nodes near i's goal. None when no grasp fits there."""
        mask = present.copy()
        mask[i] = False
        C, RC = self.G[mask], self.R[mask]
        grid, K = self.guard, TOW_GRASPS
        rho = self.robot_radius + self.R[i] + self.gap
        a = 2 * np.pi * np.arange(K) / K
        offs = rho * np.column_stack([np.cos(a), np.sin(a)])
        b = a + np.pi / K
        corners = rho / math.cos(np.pi / K) * np.column_stack([np.cos(b), np.sin(b)])
        layers = [grid.free(Body(np.vstack([(0.0, 0.0), o]), [self.R[i], self.robot_radius]), C, RC, self.eps)
                  for o in offs]
        near = grid.near(self.G[i], 3.0 * grid.res)
        if not any(layer[near].any() for layer in layers):
            return None
        links = []
        for k, c in enumerate(corners):
            link = layers[k] & layers[(k + 1) % K]
            if link.any():
                link &= grid.free(Body([c], [self.robot_radius]), C, RC, self.eps)
            links.append(link)
        return layers, links, near

    def _pair_classes(self, i: int, present: np.ndarray) -> bool:
        got = self._pair_layers(i, present)
        if got is None:
            return False
        layers, links, near = got
        grid = self.guard
        # one labelling of the stacked layers, 8-connected within each layer only
        labels, count = kernels.label8(np.stack(layers), grid.ny, grid.nx)
        work.charge(work.PAIR_LABEL)
        return kernels.main_class(labels, count, np.stack(links), near, PAIR_OUT_SHARE)

    def _pair_classes_numpy(self, i: int, present: np.ndarray) -> bool:
        """``_pair_classes`` by ``scipy.ndimage.label`` per grasp layer and the components of
        the links between them: its definition."""
        got = self._pair_layers(i, present)
        if got is None:
            return False
        layers, links, near = got
        grid, K = self.guard, TOW_GRASPS
        labs, base = [], 0
        for layer in layers:
            lab, count = label(layer.reshape(grid.ny, grid.nx), structure=np.ones((3, 3), dtype=int))
            lab = lab.ravel()
            labs.append(np.where(lab > 0, lab + base, 0))
            base += count
        us, vs = [], []
        for k, link in enumerate(links):
            if link.any():
                us.append(labs[k][link])
                vs.append(labs[(k + 1) % K][link])
        u = np.concatenate(us) if us else np.zeros(0, dtype=np.int64)
        v = np.concatenate(vs) if vs else np.zeros(0, dtype=np.int64)
        g = coo_matrix((np.ones(u.size, dtype=np.int8), (u, v)), shape=(base + 1, base + 1)).tocsr()
        roots = connected_components(g, directed=False)[1]
        L = np.concatenate(labs)
        size = np.bincount(roots[L[L > 0]], minlength=base + 1)
        here = np.concatenate([lab[near] for lab in labs])
        here = np.unique(roots[here[here > 0]])
        return bool(here.size) and size[here].max() >= PAIR_OUT_SHARE * size.max()

    # ------------------------------------------------------------------ the loop

    def _place(self, P: np.ndarray, order: list[int], f: _Field) -> list[Move] | None:
        """The first part in ``order`` that can go straight to its goal, as a one-move step:
        first among placements that wall no other part in, then among any."""
        for strict in (True, False):
            self.strict = strict
            for m in order:
                mv = self.plan_move(P, m, f, guard=functools.partial(self._peel_ok, P, m))
                if mv is not None:
                    self.strict = True
                    return [mv]
        self.strict = True
        return None

    def diagnose(self, P: np.ndarray, f: _Field) -> _End:
        """Why no part left can move: each one unreachable, its goal occupied, placing it would
        wall another part left off its goal among the placed parts (a wall only taking placed
        parts off again opens: the placement order's dead end), or no tow fits."""
        unreachable, occupied, walls, no_tow = [], [], [], []
        blocked = []
        rem = self.remaining(P)
        for j in rem:
            C, RC = self._others(P, j)
            if not self._contacts(P, j, f, self.units, None):
                unreachable.append(j)
                blocked.append((j, Reason.MATE_BLOCKED, Cause.CLEARANCE))
                continue
            if Body([[0.0, 0.0]], [self.R[j]]).gap(self.G[j], C, RC, self.box) <= 0:
                occupied.append(j)
                blocked.append((j, Reason.MOVE_BLOCKED, Cause.CONTACT))
                continue
            blocked.append((j, Reason.MOVE_BLOCKED, Cause.CRITICAL))
            P2 = P.copy()
            P2[j] = self.G[j]
            walled = [i for i in rem if i != j and self._open(P, i) and not self._open(P2, i)]
            if walled:
                walls.append(f"{j} (walls {', '.join(map(str, walled))} off)")
            else:
                no_tow.append(j)
        what = [f"{name}: {', '.join(map(str, js))}" for name, js in
                (("robot cannot reach", unreachable), ("goal occupied", occupied),
                 ("placing it walls a part off", walls), ("no tow fits", no_tow)) if js]
        return _End(Reason.FIXED_POINT, Cause.CRITICAL, "stuck: no part can move (" + "; ".join(what) + ")",
                    tuple(blocked))

    @property
    def evaluations(self) -> int:
        """Grid nodes settled by every search, on both grids (and the reversed problem's)."""
        return sum(g.evaluations for g in self.grids) + self.other_evaluations

    def _on(self, grid: Grid, fn: Callable, *args):
        """``fn(*args)`` with ``grid`` as the current grid."""
        was, self.grid = self.grid, grid
        try:
            return fn(*args)
        finally:
            self.grid = was

    def solve(self) -> tuple[list[Move], _End]:
        """Plan until every part is at its goal, or give up; returns (moves, how it ended).

        The greedy plan first, cut at GREEDY_WORK_S of work (where it fails at high fill, it
        fails late: 0.2-9.5 s of work on the hard benchmark's fill-0.20 instances); if it gets
        stuck, spends its moves or is cut, the reversed plan (``_reversed``), then the search
        from where the greedy plan stopped (``_search``), on the work left. The greedy plan's
        end is reported when neither assembles, with how both ended. The reversed problem's own
        planner runs the greedy plan uncut, then the search.
        """
        P = np.array(self.pb.starts, dtype=np.float64)
        r = np.array(self.pb.robot_start, dtype=np.float64)
        forward = self.home is None and REVERSED
        stop = self.work_stop
        if forward:  # the greedy plan's cap: where it fails, it fails late (see _reversed)
            self.work_stop = min(stop, self.meter.us + GREEDY_WORK_S * 1e6)
        try:
            moves, end, state = self._attempt(P, r, [])
        finally:
            self.work_stop = stop
        capped = end.reason == Reason.STEP_BUDGET and self.spent == "work" and self.meter.us <= stop
        if end.reason == Reason.ASSEMBLED or (end.reason == Reason.STEP_BUDGET and not capped):
            return moves, end
        if capped:
            self.spent = ""
        notes = []
        if forward:
            found, why = self._reversed()
            if found is not None:
                return found, _End(Reason.ASSEMBLED)
            notes.append(f"reversed: {why}")
        if self.join and moves:
            found, why = self._joined(moves, state)
            if found is not None:
                return found, _End(Reason.ASSEMBLED)
            notes.append(f"join: {why}")
        found, why = self._search(moves, state)
        if found is not None:
            return found, _End(Reason.ASSEMBLED)
        notes.append(f"search: {why}")
        if capped:  # the greedy plan did not end on its own: say where it was cut, and what ended the rest
            left = _listed(self.remaining(state[0]))
            cut = f"the greedy plan, cut at {GREEDY_WORK_S:g} s, left parts {left} off goal"
            if self.spent:
                limit = f"{self.work_limit:g} s of work" if self.spent == "work" else f"{self.time_limit:g} s"
                end = _End(Reason.STEP_BUDGET, Cause.NONE, f"budget: {self.spent} ({limit} spent; {cut})")
            else:
                end = _End(Reason.FIXED_POINT, Cause.CRITICAL, f"stuck: {cut}")
        return moves, _End(end.reason, end.cause, "; ".join([end.failure, *notes]), end.blocked)

    def _reversed(self) -> tuple[list[Move] | None, str]:
        """Plan the problem backwards, then play the plan in reverse.

        A tow or a walk run backwards is as collision-free as forwards, so a plan that takes the
        parts from their goals to their starts, read from its end, assembles. Filling a dense goal
        cluster is where forward plans dead-end (placing a part walls another off); the reversed
        problem takes the cluster apart instead, which the pair peel finds easy. The robot's
        start there is free with every part placed (the robot start itself, else the nearest
        node of the largest free region); its plan must end where the robot can walk to its real
        start (``home``), since that walk opens the forward plan. On the work and time left.
        """
        r0 = np.array(self.pb.robot_start, dtype=np.float64)
        start = r0
        if self.robot.gaps(r0[None], self.G, self.R, self.box)[0] <= 2 * self.eps:
            free = self.grid.free(self.robot, self.G, self.R, self.eps)
            lab = self.grid.components(free)
            if not lab.any():
                return None, "no room for the robot among the goals"
            biggest = np.bincount(lab[lab > 0]).argmax()
            nodes = np.flatnonzero(lab == biggest)
            start = self.grid.nodes[nodes[np.argmin(np.linalg.norm(self.grid.nodes[nodes] - r0, axis=1))]]
        problem = Problem(self.box, self.robot_radius, start, self.R, self.G, np.array(self.pb.starts),
                          f"{self.pb.name or 'problem'} reversed")
        rev = _Planner(problem, self.params, self.resolution, self.n_angles, self.time_limit, self.started,
                       self.work_limit, self.meter, home=r0, join=JOINED)
        rev.work_stop = min(rev.work_stop, self.meter.us + REVERSED_SHARE * (self.work_stop - self.meter.us))
        try:
            back, end = rev.solve()
        finally:
            self.other_evaluations += rev.evaluations
        if end.reason != Reason.ASSEMBLED:  # how its greedy plan ended (without the survey), its join, its search
            head, _, search = end.failure.partition("; search: ")
            head, _, join = head.partition("; join: ")
            return None, head.split(" (")[0] + (f", then {join}" if join else "") + \
                (f", then no plan from its search ({search})" if search else "")
        walk = rev._walk_home(back)
        if walk is None:
            return None, "no walk from the robot's start to the reversed plan's end"
        moves = _backwards(back, walk, self.G)
        self._check(moves)
        return moves, ""

    def _joined(self, back: list[Move],
                state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[list[Move] | None, str]:
        """The reversed problem's plan finished forwards: its greedy plan ``back`` took it to
        ``state`` and got stuck. What is left is the hard part of the reversed problem, packing
        the last parts among their starts, and packing is what a plan in the other direction
        takes apart: so a forward plan from the starts to that state (the parts ``back`` left
        where they are, the others to where it put them), its robot ending where it can walk to
        where ``back`` left the robot, played backwards, finishes ``back``. On at most
        JOIN_WORK_S of the work left; the reversed problem's search gets the rest.
        """
        P, r, _ = state
        assert self.home is not None
        problem = Problem(self.box, self.robot_radius, self.home, self.R, self.G, P.copy(),
                          f"{self.pb.name} joined")
        sub = _Planner(problem, self.params, self.resolution, self.n_angles, self.time_limit, self.started,
                       self.work_limit, self.meter, home=r)
        sub.work_stop = min(self.work_stop, self.meter.us + JOIN_WORK_S * 1e6)
        try:
            tail, end = sub.solve()
        finally:
            self.other_evaluations += sub.evaluations
        if end.reason != Reason.ASSEMBLED:
            why = f"in {JOIN_WORK_S:g} s of work" if sub.spent == "work" else f"({end.failure.split(' (')[0]})"
            return None, f"no forward plan to its state {why}"
        walk = sub._walk_home(tail)
        if walk is None:
            return None, "no walk between the two plans"
        moves = back + _backwards(tail, walk, self.G)
        self._check(moves)
        return moves, ""

    def _walk_home(self, moves: list[Move]) -> np.ndarray | None:
        """The robot's walk from ``home`` to where ``moves`` leave it, every part placed (the
        first walk of ``moves`` played backwards), or None."""
        e = moves[-1].tow[-1] + moves[-1].offset
        for g in self.grids:
            self.grid = g
            cost, node = self._travel(self._home_field(), e[None])
            if math.isfinite(cost[0]):
                return self._travel_path(self._home_field(), e, int(node[0]))
        return None

    def _check(self, moves: list[Move]) -> None:
        """A plan made from plans played backwards still takes each part from where it is."""
        P = np.array(self.pb.starts, dtype=np.float64)
        for mv in moves:
            assert np.array_equal(P[mv.part], mv.tow[0]), "a move starts where its part is"
            P[mv.part] = mv.tow[-1]
        assert not self.remaining(P), "the plan assembles"

    def _search(self, moves: list[Move],
                state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[list[Move] | None, str]:
        """What runs when the greedy plan fails with CPU time left: (an assembling plan or
        None, how the search ended).

        The greedy plan is first continued from where it stuck with looser rules (a part may
        be parked more often, relocations may also park a part on a goal still to be filled
        and move it less far). Then backtracking (``_take_back``), to the later of two steps:
        the last one that parked a part still left (a part parked where it walls itself or
        another in), whose spot is then banned for that part; or the last placement without
        which the parts left could be placed without walling each other off (``_walling_step``),
        that part then deferred until the walled one is placed. Greedily on from the state
        before it. When every parking is banned, start again from the start in another
        dependency order (edge weights and keys scaled at random, a fixed seed per restart).
        Each step of the search may settle at most SEARCH_STEP_WORK grids' worth of nodes (a
        step that fails costs several times one that succeeds), a plan may have up to
        SEARCH_MOVES_PER_PART moves a part (the greedy plan MOVES_PER_PART), and a plan that
        keeps taking parts off their goals only to come back to parts placed before is cut
        (``_circles``). All of it is deterministic; only the time limit ends it early.
        """
        self.buffer_cap = SEARCH_BUFFERS_PER_PART
        self.relaxed = True
        try:
            P, r, buffered = state
            self.buffered = buffered.copy()
            out, end, (P, _, _) = self._attempt(P, r, list(moves))
            seed = tries = 0
            for _ in range(SEARCH_RESTARTS):
                if end.reason == Reason.ASSEMBLED:
                    return out, ""
                if end.reason == Reason.STEP_BUDGET:
                    return None, f"no plan in the {self.spent or 'time'} left ({tries} tries)"
                tries += 1
                t = self._take_back(P)
                if t is None:  # nothing left to take back: start again, in another order
                    seed += 1
                    self.rng = np.random.default_rng(seed)
                    self.bans, self.history, self.defer = [], [], set()
                    self.buffered = np.zeros(self.n, dtype=int)
                    P = np.array(self.pb.starts, dtype=np.float64)
                    r = np.array(self.pb.robot_start, dtype=np.float64)
                    out, end, (P, _, _) = self._attempt(P, r, [])
                    continue
                P, r, buffered, n_moves, _ = self.history[t]
                del self.history[t:]
                self.buffered = buffered.copy()
                out, end, (P, _, _) = self._attempt(P.copy(), r.copy(), out[:n_moves])
        finally:
            self.buffer_cap = BUFFERS_PER_PART
            self.relaxed = False
            self.bans = []
            self.defer = set()
            self.rng = None
        return None, f"no plan ({tries} tries)"

    def _circles(self, step: list[Move], P: np.ndarray) -> bool:
        """Whether the search goes round in circles: the step took a part off its goal, and
        the same parts are placed as before CYCLE_REPEATS earlier steps of this plan. Not at the
        first repeat: taking a placed part off to let another pass and placing it again is how
        a dense goal cluster gets filled (cut at the first, the fill-0.20 slice assembled 48 of
        80, at six 56, and 58 with 8 N moves: benchmarks/planner.md); the move budget bounds the rest."""
        before = self.history[-1][0]
        if not any(mv.buffer and np.array_equal(before[mv.part], self.G[mv.part]) for mv in step):
            return False
        return sum(np.array_equal(self._placed(P), self._placed(h[0])) for h in self.history) >= CYCLE_REPEATS

    def _walling_step(self, P: np.ndarray) -> tuple[int, int, int] | None:
        """The step of the plan so far to take back when the plan ends walled: some part q left
        cannot be placed without walling another part i left off its goal among the placed parts
        (``_walls_in``'s refusal that always holds), and that would not be so were some placed part
        p off its goal: (the step that last placed the latest such p, p, i), for ``_take_back`` to
        take back and defer p until i is placed. None when there is no such p, or every such
        (p, i) is deferred already."""
        rem = self.remaining(P)
        if len(rem) < 2:
            return None
        placed = self._placed(P)
        last: dict[int, int] = {}  # placed part -> the latest step that placed it
        for t, h in enumerate(self.history):
            for mv in h[4]:
                if not mv.buffer and np.array_equal(mv.tow[-1], self.G[mv.part]):
                    last[mv.part] = t
        keep = self.grid
        self.grid = self.grids[-1]
        try:
            best: tuple[int, int, int] | None = None  # (step, p, i)
            for q in rem:
                with_q = placed.copy()
                with_q[q] = True
                for i in rem:
                    if i == q or not self._open_among(placed, i, P[i]) or self._open_among(with_q, i, P[i]):
                        continue
                    for p in sorted(np.flatnonzero(placed).tolist(), key=lambda k: -last.get(k, -1)):
                        step = last.get(p)
                        if step is None or (p, i) in self.defer or (best is not None and step <= best[0]):
                            continue
                        without_q = with_q.copy()
                        without_q[p] = False
                        if self._open_among(without_q, i, P[i]):
                            best = (step, p, i)
                            break
        finally:
            self.grid = keep
        return best

    def _take_back(self, P: np.ndarray) -> int | None:
        """The later of the two steps to take back (``_walling_step``, ``_backtrack_point``), its
        ban or deferral recorded; None when neither has one."""
        walling = self._walling_step(P)
        parking = self._backtrack_point(self.remaining(P))
        if walling is not None and (parking is None or walling[0] > parking[0]):
            t, p, i = walling
            self.defer.add((p, i))
            return t
        if parking is None:
            return None
        t, part, spot = parking
        self.bans.append((part, spot))
        return t

    def _backtrack_point(self, left: list[int]) -> tuple[int, int, np.ndarray] | None:
        """The parking to take back: (the last step that parked a part still left, else any
        part, on a spot not yet banned for it; that part; that spot), for ``_take_back`` to ban.
        None when every parking is banned."""
        for pool in (set(left), set(range(self.n))):
            for t in range(len(self.history) - 1, -1, -1):
                for mv in self.history[t][4]:
                    if mv.buffer and mv.part in pool:
                        spot = mv.tow[-1]
                        if all(i != mv.part or np.linalg.norm(sp - spot) >= 2 * self.R[i] for i, sp in self.bans):
                            return t, mv.part, spot.copy()
        return None

    def _attempt(self, P: np.ndarray, r: np.ndarray,
                 moves: list[Move]) -> tuple[list[Move], _End, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The greedy loop from state (P, r) after ``moves``: (moves, how it ended, the final
        state (P, r, buffer counts)). Time running out ends it with ``budget: time``."""
        budget = (SEARCH_MOVES_PER_PART if self.relaxed else MOVES_PER_PART) * self.n
        after: tuple[Grid, _Field] | None = None  # the robot's field after the last move
        grids = self.grids
        f = None
        try:
            while True:
                rem = self.remaining(P)
                if not rem and self.home is not None and not any(self._on(g, self._reach_home, r[None])[0]
                                                                  for g in self.grids):
                    # a last move that did not come from plan_move (a re-grasp, the towing graph)
                    return moves, _End(Reason.FIXED_POINT, Cause.CRITICAL, "stuck: the robot cannot get home"), \
                        (P, r, self.buffered)
                if not rem:
                    return moves, _End(Reason.ASSEMBLED), (P, r, self.buffered)
                if len(moves) >= budget:
                    return moves, _End(Reason.SWITCH_BUDGET, Cause.NONE,
                                       f"budget: moves ({budget} spent, parts {_listed(rem)} off goal)"), \
                        (P, r, self.buffered)
                self._tick()
                order = self.order(P, r, rem)
                if self.defer:
                    waiting = set(rem)
                    order = [m for m in order if not any(p == m and i in waiting for p, i in self.defer)]
                step = None
                if self.relaxed:
                    self.step_stop = self.evaluations + SEARCH_STEP_WORK * self.grids[-1].n
                try:
                    # a placement on the coarse grid, then on the fine one; only then buffer moves
                    # (coarse, then fine): the fine grid is for narrow passages, it costs 4x
                    for phase in ("place", "unblock"):
                        for g in grids:
                            self.grid = g
                            f = after[1] if after is not None and after[0] is g else self.robot_field(P, r)
                            if phase == "place":
                                step = self._place(P, order, f)
                            else:
                                step = (self.unblock(P, order, f) or self.regrasp(P, f, order)
                                        or (self.relaxed and self.towing_graph(P, f, order) or None)
                                        or self.relocate(P, f, rem) or self.unblock(P, order, f, depth=2))
                            if step is not None:
                                break
                        if step is not None:
                            break
                except _StepTooLong:
                    self.strict = True
                    return moves, _End(Reason.FIXED_POINT, Cause.CRITICAL, "stuck: step too long"), \
                        (P, r, self.buffered)
                finally:
                    self.step_stop = None
                after = None
                if step is None and self.relaxed:  # the search needs no survey
                    return moves, _End(Reason.FIXED_POINT, Cause.CRITICAL, "stuck"), (P, r, self.buffered)
                if step is None:
                    # the survey is cheap and must finish
                    (deadline, work), (self.deadline, self.work_stop) = (self.deadline, self.work_stop), (math.inf,) * 2
                    assert f is not None
                    end = self.diagnose(P, f)
                    self.deadline, self.work_stop = deadline, work
                    return moves, end, (P, r, self.buffered)
                self.history.append((P.copy(), r.copy(), self.buffered.copy(), len(moves), step))
                for mv in step[: budget - len(moves)]:
                    if mv.buffer:
                        self.buffered[mv.part] += 1
                    P[mv.part] = mv.tow[-1]
                    r = mv.tow[-1] + mv.offset
                    moves.append(mv)
                    after = None if mv.after is None else (self.grid, mv.after)
                    mv.after = None  # the next step's field only: kept in the history it holds ~16 MB a move
                if self.relaxed and self._circles(step, P):
                    return moves, _End(Reason.FIXED_POINT, Cause.CRITICAL, "stuck: cycle"), (P, r, self.buffered)
        except _OutOfTime:
            left = _listed(self.remaining(P))
            if self.spent == "work":
                why = f"budget: work ({self.work_limit:g} s of work spent, parts {left} off goal)"
            else:
                why = f"budget: time ({self.time_limit:g} s spent, parts {left} off goal)"
            return moves, _End(Reason.STEP_BUDGET, Cause.NONE, why), (P, r, self.buffered)


def _backwards(moves: list[Move], walk: np.ndarray, goals: np.ndarray) -> list[Move]:
    """``moves`` played from their end: each tow run backwards, each walk the next move's walk
    backwards, the first ``walk`` (to where ``moves`` leave the robot). ``goals`` tell a parking."""
    out = []
    for j in range(len(moves) - 1, -1, -1):
        mv = moves[j]
        travel = walk if j == len(moves) - 1 else moves[j + 1].travel[::-1]
        tow = mv.tow[::-1].copy()
        out.append(Move(mv.part, np.array(travel, dtype=np.float64), tow, mv.offset.copy(),
                        buffer=not np.array_equal(tow[-1], goals[mv.part])))
    return out


def _meet(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two arrays of component labels share one above 0 (a few dozen labels each: a
    set is several times cheaper than ``np.intersect1d`` here)."""
    return not {v for v in a.tolist() if v > 0}.isdisjoint(b.tolist())


def _listed(parts: list[int]) -> str:
    return ", ".join(map(str, parts))


# ---------------------------------------------------------------------------- entry point


def plan(problem: Problem, params: Params | None = None, *, resolution: float | None = None,
         time_limit_s: float | None = None, work_s: float | None = None, n_angles: int = 36) -> RunResult:
    """Plan the assembly of ``problem`` one part at a time; the result reads like a reactive run.

    ``resolution`` is the grid spacing of the configuration-space searches (default: coarse
    enough for at most GRID_NODES nodes, never finer than FINE_RESOLUTION, and
    FINE_RESOLUTION from the first state where the coarse grid finds no placement), ``n_angles`` the
    number of contact directions tried per move (plus pushing and pulling along the
    straight line to the destination). ``params`` supplies ``mate_tol`` (the robot attaches
    at half of it, and every planned motion keeps at least that clearance unless it starts
    or ends closer), ``pi_budget_switches_per_part`` and the two limits, which the keywords
    override. ``work_s`` (``planner_work_s``) is work counted in seconds of a reference machine
    (:mod:`pipeline.baseline.work`): it ends a run at the same point on every machine, so the
    plan is replayed bit for bit anywhere. ``time_limit_s`` (``planner_time_s``) is CPU time
    (of this process, so other load does not count), a guard: a run it ends depends on the
    machine. Both are the whole call's: the feasibility check, the planning and the layout.
    """
    started = time.process_time()
    p = params or Params()
    time_limit_s = p.planner_time_s if time_limit_s is None else time_limit_s
    work_s = p.planner_work_s if work_s is None else work_s
    with work.metered() as meter:
        return _plan(problem, p, resolution, n_angles, time_limit_s, work_s, started, meter)


def _plan(problem: Problem, p: Params, resolution: float | None, n_angles: int, time_limit_s: float, work_s: float,
          started: float, meter: work.Meter) -> RunResult:
    verdict = feasibility(problem, p.goal_tol, p.mate_tol)
    if verdict.infeasible:  # proved: no plan exists, do not search for one
        end = _End(Reason.FIXED_POINT, Cause.CLEARANCE,
                   f"infeasible: {verdict.check} (parts {_listed(list(verdict.parts))}): {verdict.detail}")
        return assemble_result(problem, p, [], end, 0)
    planner = _Planner(problem, p, resolution, n_angles, time_limit_s, started, work_s, meter)
    moves, end = planner.solve()
    return assemble_result(problem, p, moves, end, planner.evaluations)


def _densify(poly: np.ndarray) -> np.ndarray:
    """The points of a polyline after its first, at most ROW_SPACING apart, corners kept exactly."""
    out = []
    for a, b in zip(poly[:-1], poly[1:]):
        k = max(1, math.ceil(float(np.linalg.norm(b - a)) / ROW_SPACING))
        s = np.arange(1, k + 1)[:, None] / k
        seg = a + s * (b - a)
        seg[-1] = b
        out.append(seg)
    return np.vstack(out) if out else np.empty((0, 2))


def assemble_result(problem: Problem, params: Params, moves: list[Move], end: _End, evaluations: int) -> RunResult:
    """Lay the moves out as trace rows and switch events, with the engine's codes and metrics;
    a plan that did not assemble ends with its survey of the parts left (``_End.blocked``) and
    a final event whose reason and cause say how it ended."""
    n = problem.n_parts
    P = np.array(problem.starts, dtype=np.float64)
    r = np.array(problem.robot_start, dtype=np.float64)
    G = np.asarray(problem.goals)
    robot, parts = [r[None]], [P[None].copy()]
    mode: list[int] = [Mode.NEXT]
    active: list[int] = [-1]
    events: list[tuple[int, int, int, int, int, int]] = [(0, Mode.NEXT, Mode.NEXT, -1, Reason.START, Cause.NONE)]
    rows = 1
    budget = params.pi_budget_switches_per_part * n
    pi_budget = float(np.linalg.norm(P - G)) if budget == 0 else -1.0
    last = -1

    def add(rob: np.ndarray, prt: np.ndarray, md: int, m: int) -> None:
        nonlocal rows
        robot.append(rob)
        parts.append(prt)
        mode.extend([md] * len(rob))
        active.extend([m] * len(rob))
        rows += len(rob)

    for k, mv in enumerate(moves, start=1):
        m, last = mv.part, mv.part
        events.append((rows - 1, Mode.NEXT, Mode.MATE, m, Reason.SELECTED, Cause.NONE))
        pts = _densify(mv.travel)
        add(pts, np.repeat(P[None], len(pts), axis=0), Mode.MATE, m)
        events.append((rows - 1, Mode.MATE, Mode.MOVE, m, Reason.MATED, Cause.CONTACT))
        pts = _densify(mv.tow)
        tow_parts = np.repeat(P[None], len(pts), axis=0)
        tow_parts[:, m] = pts
        add(pts + mv.offset, tow_parts, Mode.MOVE, m)
        events.append((rows - 1, Mode.MOVE, Mode.NEXT, m, Reason.MOVE_BLOCKED, Cause.NONE))
        P[m] = mv.tow[-1]
        if k == budget:
            pi_budget = float(np.linalg.norm(P - G))
    for m, why, cause in end.blocked:
        events.append((rows - 1, Mode.NEXT, Mode.NEXT, m, why, cause))
    # the terminal state, once more, in mode done (the state is unchanged)
    add(robot[-1][-1:], parts[-1][-1:], Mode.DONE, -1)
    if end.blocked:
        last = end.blocked[0][0]
    events.append((rows - 1, Mode.NEXT, Mode.DONE, last, end.reason, end.cause))

    rob = np.vstack(robot)
    prt = np.concatenate(parts, axis=0)
    md = np.asarray(mode, dtype=np.float64)
    act = np.asarray(active)
    dr = np.r_[0.0, np.linalg.norm(np.diff(rob, axis=0), axis=1)]
    db = np.r_[0.0, np.linalg.norm(np.diff(prt.reshape(rows, -1), axis=0), axis=1)]
    t = np.cumsum(dr)
    prt = prt.reshape(rows, n, 2)
    # trajectory.clearance, compiled (a plan of 10 000 rows and 20 parts: 0.6 s in NumPy)
    clear = kernels.trace_clearance(np.asarray(problem.box, dtype=np.float64),
                                    np.asarray(problem.radii, dtype=np.float64), float(problem.robot_radius),
                                    np.ascontiguousarray(rob), np.ascontiguousarray(prt),
                                    np.where(md == Mode.MOVE, act, -1).astype(np.int64))
    potential = np.linalg.norm((prt - G[None]).reshape(rows, -1), axis=1)
    trace = Trace.build(np.arange(rows, dtype=np.float64), t, md, act, rob, prt, potential, clear)
    ev = np.array([(s, t[s], a, b, m, why, c) for s, a, b, m, why, c in events], dtype=np.float64)
    robot_path, part_path = float(dr.sum()), float(db.sum())
    pi = float(potential[-1])
    return RunResult.from_paths(
        problem,
        termination=REASONS[end.reason],
        steps=rows - 1,
        switches=len(moves),
        robot_path=robot_path,
        part_path=part_path,
        t_final=float(t[-1]),
        pi_budget=pi if pi_budget < 0 else pi_budget,
        evaluations=int(evaluations),
        trace=trace,
        events=ev,
        failure=end.failure,
    )
