"""The configuration-space occupancy grid, shortest paths on it, and shortcut smoothing.

Nodes sit at ``box[0] + i * resolution`` (and likewise in y). A node is free for a body
(the robot, or the robot-part pair) if every disk of the body, placed there, keeps a gap of
at least ``margin`` to the walls and to every obstacle disk. The margin is the clearance
``eps`` plus the most a straight edge between two free nodes can sag towards an obstacle
(``L^2 / 4R`` for an edge of length ``L`` and a combined radius ``R``), so every grid edge
is collision-free exactly, not just at its ends. Off-grid points (the robot's position, a
contact point, a goal) join the graph through edges checked exactly: the start through a
virtual source node, the ends by adding the last leg to the distance of a nearby node.
Shortest paths are SciPy's Dijkstra on the 8-connected graph; the result is then shortcut
with exact segment tests so the path length is not grid-inflated.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from pipeline.baseline import kernels, work
from pipeline.baseline.geometry import Body

Visible = Callable[[np.ndarray, np.ndarray], np.ndarray]  # exact test of segments a->b, (M, 2) or one point each
_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1), (0, -1), (-1, 0), (-1, -1), (-1, 1))  # (dy, dx)


def _squares(body_radii: np.ndarray, radii: np.ndarray, margin: float) -> np.ndarray:
    """(body disk, obstacle) squared reach, as ``free_numpy`` computes it (NumPy scalars' power)."""
    return np.array([[(rad + rc + margin) ** 2 for rc in radii] for rad in body_radii], dtype=np.float64).reshape(
        len(body_radii), len(radii))


MEMO_BYTES = 192 * 2**20  # a grid's memo of free masks and searches, at most (least recently used go first)


class _Memo:
    """A least-recently-used map bounded in bytes."""

    def __init__(self, budget: int) -> None:
        self.budget, self.used = budget, 0
        self.items: OrderedDict[tuple, tuple[tuple, int]] = OrderedDict()

    def get(self, key: tuple) -> tuple | None:
        item = self.items.get(key)
        if item is None:
            return None
        self.items.move_to_end(key)
        return item[0]

    def put(self, key: tuple, value: tuple, nbytes: int) -> None:
        self.items[key] = (value, nbytes)
        self.used += nbytes
        while self.used > self.budget and len(self.items) > 1:
            _, (_, b) = self.items.popitem(last=False)
            self.used -= b


@dataclass
class Search:
    """One Dijkstra from the virtual source (index ``n``): distances and predecessors."""

    dist: np.ndarray
    pred: np.ndarray
    source: int


class Grid:
    """An occupancy grid over the box; counts the nodes its searches settle (``evaluations``)."""

    def __init__(self, box: np.ndarray, resolution: float) -> None:
        self.box = np.asarray(box, dtype=np.float64)
        self.res = float(resolution)
        self.nx = int(np.floor((self.box[1] - self.box[0]) / self.res + 1e-9)) + 1
        self.ny = int(np.floor((self.box[3] - self.box[2]) / self.res + 1e-9)) + 1
        self.n = self.nx * self.ny
        self.xs = self.box[0] + self.res * np.arange(self.nx)
        self.ys = self.box[2] + self.res * np.arange(self.ny)
        gx, gy = np.meshgrid(self.xs, self.ys)
        self.nodes = np.column_stack([gx.ravel(), gy.ravel()])
        # both directions of every edge, sorted by the node they leave: a CSR layout that
        # survives dropping blocked edges, so a graph is built without sorting
        idx = np.arange(self.n).reshape(self.ny, self.nx)
        pad = np.full((self.ny + 2, self.nx + 2), -1)
        pad[1:-1, 1:-1] = idx
        to = np.stack([pad[1 + dy: self.ny + 1 + dy, 1 + dx: self.nx + 1 + dx].ravel() for dy, dx in _NEIGHBOURS], 1)
        w = np.broadcast_to(self.res * np.hypot(*np.array(_NEIGHBOURS).T), to.shape)
        has = to >= 0
        self._i = np.broadcast_to(np.arange(self.n)[:, None], to.shape)[has]
        self._j = to[has]
        self._w = w[has]
        self._dy, self._dx = (np.array(v, dtype=np.int64) for v in zip(*_NEIGHBOURS))
        self._w8 = np.ascontiguousarray(w[0])
        self.evaluations = 0
        self._memo = _Memo(MEMO_BYTES)
        self._square_memo: dict[tuple[bytes, bytes, float], np.ndarray] = {}

    def free(self, body: Body, centres: np.ndarray, radii: np.ndarray, eps: float) -> np.ndarray:
        """Nodes where ``body`` keeps a gap above the sag-corrected margin to everything
        (``free_numpy``). The planner's search revisits states, so masks are memoized: the
        answer is read-only."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(radii, dtype=np.float64)
        key = (b"f", body.offsets.tobytes(), body.radii.tobytes(), centres.tobytes(), radii.tobytes(), float(eps))
        hit = self._memo.get(key)
        if hit is not None:
            return hit[0]
        ok = self._free(body, centres, radii, eps)
        work.charge(work.MASK_PAIR * len(body.radii) * len(radii))
        ok.flags.writeable = False
        self._memo.put(key, (ok, 0), ok.nbytes)
        return ok

    def components(self, free: np.ndarray) -> np.ndarray:
        """8-connected component labels of the free nodes (0 where blocked), flat and read-only:
        memoized like ``free``, since the planner labels the same masks again and again."""
        free = np.asarray(free, dtype=bool)
        key = (b"l", free.tobytes())
        hit = self._memo.get(key)
        if hit is None:
            lab = kernels.label8(free.reshape(1, self.n), self.ny, self.nx)[0][0]
            work.charge(work.LABEL)
            lab.flags.writeable = False
            hit = (lab,)
            self._memo.put(key, hit, lab.nbytes + len(key[1]))
        return hit[0]

    def _free(self, body: Body, centres: np.ndarray, radii: np.ndarray, eps: float) -> np.ndarray:
        rmin = float(body.radii.min() + (radii.min() if radii.size else body.radii.min()))
        margin = eps + (2 * self.res**2) / (4 * rmin)
        return kernels.free_nodes(self.xs, self.ys, self.box, self.res, body.offsets, body.radii,
                                  np.asarray(centres, dtype=np.float64).reshape(-1, 2),
                                  np.asarray(radii, dtype=np.float64), margin,
                                  self._squares(body.radii, radii, margin)).ravel()

    def _squares(self, body_radii: np.ndarray, radii: np.ndarray, margin: float) -> np.ndarray:
        """``_squares``, cached: a run asks for the same few radius sets thousands of times."""
        key = (body_radii.tobytes(), np.asarray(radii, dtype=np.float64).tobytes(), margin)
        hit = self._square_memo.get(key)
        if hit is None:
            if len(self._square_memo) > 4096:
                self._square_memo.clear()
            hit = self._square_memo[key] = _squares(body_radii, radii, margin)
        return hit

    def free_numpy(self, body: Body, centres: np.ndarray, radii: np.ndarray, eps: float) -> np.ndarray:
        """``free`` in NumPy: the definition the compiled loop is tested against."""
        rmin = float(body.radii.min() + (radii.min() if radii.size else body.radii.min()))
        margin = eps + (2 * self.res**2) / (4 * rmin)
        ok = np.ones((self.ny, self.nx), dtype=bool)
        for off, rad in zip(body.offsets, body.radii):
            inset = rad + margin
            x, y = self.xs + off[0], self.ys + off[1]
            ok &= (((y > self.box[2] + inset) & (y < self.box[3] - inset))[:, None]
                   & ((x > self.box[0] + inset) & (x < self.box[1] - inset))[None, :])
            for c, rc in zip(centres, radii):
                reach = rad + rc + margin
                cx, cy = c[0] - off[0], c[1] - off[1]  # the obstacle in node coordinates
                i0, i1 = self._span(cx - reach, cx + reach, self.box[0], self.nx)
                j0, j1 = self._span(cy - reach, cy + reach, self.box[2], self.ny)
                if i0 < i1 and j0 < j1:
                    ok[j0:j1, i0:i1] &= ((self.xs[i0:i1] - cx) ** 2)[None, :] + ((self.ys[j0:j1] - cy) ** 2)[:, None] \
                        > reach**2
        return ok.ravel()

    def _span(self, lo: float, hi: float, origin: float, count: int) -> tuple[int, int]:
        return max(int(np.floor((lo - origin) / self.res)), 0), min(int(np.ceil((hi - origin) / self.res)) + 1, count)

    def near(self, p: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the nodes within ``radius`` of ``p`` (compiled: ``near_numpy``)."""
        work.charge(work.NEAR)
        return kernels.near_nodes(self.xs, self.ys, self.box, self.res, float(p[0]), float(p[1]), float(radius))

    def near_numpy(self, p: np.ndarray, radius: float) -> np.ndarray:
        """``near`` in NumPy: its definition."""
        i0, i1 = self._span(p[0] - radius, p[0] + radius, self.box[0], self.nx)
        j0, j1 = self._span(p[1] - radius, p[1] + radius, self.box[2], self.ny)
        idx = (np.arange(j0, j1)[:, None] * self.nx + np.arange(i0, i1)[None, :]).ravel()
        return idx[np.linalg.norm(self.nodes[idx] - p, axis=1) <= radius]

    def connect(self, p: np.ndarray, free: np.ndarray, visible: Visible,
                radius: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Free nodes near ``p`` joined to it by an exactly clear segment, and their distances."""
        idx = self.near(p, radius if radius is not None else 3.0 * self.res)
        idx = idx[free[idx]]
        if idx.size:
            idx = idx[visible(p, self.nodes[idx])]
        # a zero-length edge would read as "no edge" in a sparse matrix
        return idx, np.maximum(np.linalg.norm(self.nodes[idx] - p, axis=1), 1e-12)

    def search(self, free: np.ndarray, sources: tuple[np.ndarray, np.ndarray], limit: float = np.inf) -> Search:
        """Dijkstra over the free nodes from a virtual source joined to ``sources``: SciPy's
        (``search_scipy``), compiled on the implicit grid, with no graph built.

        Memoized like ``free`` (read-only answers). A repeat counts its settled nodes again,
        so ``evaluations``, and with it the search's work limits, do not depend on the memo."""
        src = np.asarray(sources[0], dtype=np.int64)
        src_w = np.asarray(sources[1], dtype=np.float64)
        free = np.asarray(free, dtype=bool)
        key = (b"s", free.tobytes(), src.tobytes(), src_w.tobytes(), float(limit))
        hit = self._memo.get(key)
        if hit is None:
            dist, pred, reached = kernels.dijkstra_grid(free, self.nx, self.ny, self._dy, self._dx, self._w8,
                                                        src, src_w, float(limit))
            work.charge(work.SEARCH_NODE * reached)
            dist.flags.writeable = pred.flags.writeable = False
            hit = (Search(dist, pred, self.n), int(reached))
            self._memo.put(key, hit, dist.nbytes + pred.nbytes + len(key[1]))
        self.evaluations += hit[1]
        return hit[0]

    def search_scipy(self, free: np.ndarray, sources: tuple[np.ndarray, np.ndarray], limit: float = np.inf) -> Search:
        """``search`` as SciPy's Dijkstra on the graph ``kernels.graph`` builds: its definition."""
        data, indices, indptr = kernels.graph(free, self.nx, self.ny, self._dy, self._dx, self._w8,
                                              np.asarray(sources[0], dtype=np.int64),
                                              np.asarray(sources[1], dtype=np.float64))
        g = csr_matrix((data, indices, indptr), shape=(self.n + 1, self.n + 1))
        dist, pred = dijkstra(g, directed=True, indices=self.n, return_predecessors=True, limit=limit)
        return Search(dist, pred, self.n)

    def graph_numpy(self, free: np.ndarray, sources: tuple[np.ndarray, np.ndarray]) -> csr_matrix:
        """The search graph built in NumPy: the definition ``kernels.graph`` is tested against."""
        keep = free[self._i] & free[self._j]
        counts = np.bincount(self._i[keep], minlength=self.n + 1)
        counts[self.n] = sources[0].size
        indptr = np.zeros(self.n + 2, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        return csr_matrix((np.concatenate([self._w[keep], sources[1]]), np.concatenate([self._j[keep], sources[0]]),
                           indptr), shape=(self.n + 1, self.n + 1))

    def search_layers(self, layers: np.ndarray, links: list[tuple[int, int, np.ndarray, float]],
                      sources: tuple[np.ndarray, np.ndarray]) -> Search:
        """``search_layers_scipy``, compiled on the implicit stack of grids (no graph built)."""
        layers = np.ascontiguousarray(layers, dtype=bool)
        k = len(layers)
        mask = np.array([m for _, _, m, _ in links], dtype=bool).reshape(len(links), self.n)
        ends = np.array([(a, b) for a, b, _, _ in links], dtype=np.int64).reshape(len(links), 2)
        dist, pred = kernels.dijkstra_layers(
            layers, self.nx, self.ny, self._dy, self._dx, self._w8, ends[:, 0].copy(), ends[:, 1].copy(),
            mask, np.array([c for _, _, _, c in links], dtype=np.float64),
            np.asarray(sources[0], dtype=np.int64), np.asarray(sources[1], dtype=np.float64))
        reached = int(np.isfinite(dist).sum())
        work.charge(work.LAYER_NODE * reached)
        self.evaluations += reached
        return Search(dist, pred, k * self.n)

    def search_layers_scipy(self, layers: np.ndarray, links: list[tuple[int, int, np.ndarray, float]],
                            sources: tuple[np.ndarray, np.ndarray]) -> Search:
        """Dijkstra over a stack of grids, one a layer (``layers``: (K, n) free masks), from a
        virtual source (index ``K * n``) joined to ``sources`` (stacked indices, distances).

        Within a layer the edges are the grid's; ``links`` adds, for each (a, b, mask, cost),
        an edge both ways between node v of layer a and node v of layer b wherever mask[v].
        (The planner's towing graph: a layer per grasp, a link where the robot can walk round
        the part from one grasp to the next.) Indices in the result are ``layer * n + node``.
        """
        n, k = self.n, len(layers)
        rows, cols, ws = [], [], []
        for a, free in enumerate(layers):
            keep = free[self._i] & free[self._j]
            rows.append(self._i[keep] + a * n)
            cols.append(self._j[keep] + a * n)
            ws.append(self._w[keep])
        for a, b, mask, cost in links:
            v = np.flatnonzero(mask)
            rows += [v + a * n, v + b * n]
            cols += [v + b * n, v + a * n]
            ws += [np.full(v.size, cost), np.full(v.size, cost)]
        rows.append(np.full(sources[0].size, k * n))
        cols.append(sources[0])
        ws.append(sources[1])
        g = csr_matrix((np.concatenate(ws), (np.concatenate(rows), np.concatenate(cols))), shape=(k * n + 1, k * n + 1))
        dist, pred = dijkstra(g, directed=True, indices=k * n, return_predecessors=True)
        self.evaluations += int(np.isfinite(dist).sum())
        return Search(dist, pred, k * n)

    def reach(self, search: Search, points: np.ndarray, free: np.ndarray, visible: Visible,
              radius: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distance from the source to each off-grid point (M, 2) through a nearby reached
        node and an exactly clear last leg, and that node (inf and -1 where none).
        """
        radius = radius if radius is not None else 3.0 * self.res
        work.charge(work.NEAR_POINT * len(points))
        idx, owner = kernels.near_nodes_many(self.xs, self.ys, self.box, self.res,
                                             np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2),
                                             float(radius))
        dist = search.dist[idx] if idx.size else np.empty(0)
        sel = free[idx] & np.isfinite(dist)
        owner, idx, dist = owner[sel], idx[sel], dist[sel]
        if idx.size:
            sel = visible(self.nodes[idx], points[owner])
            owner, idx = owner[sel], idx[sel]
            dist = dist[sel] + np.linalg.norm(self.nodes[idx] - points[owner], axis=1)
        best = np.full(len(points), np.inf)
        node = np.full(len(points), -1)
        if idx.size:
            order = np.lexsort((dist, owner))
            first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
            best[owner[first]] = dist[first]
            node[owner[first]] = idx[first]
        return best, node

    def path(self, search: Search, end: int) -> np.ndarray:
        """Grid nodes from the source's first node to ``end``."""
        out = []
        k = end
        while k >= 0 and k != search.source:
            out.append(k)
            k = int(search.pred[k])
        return self.nodes[out[::-1]]


def shortcut(points: np.ndarray, visible: Visible) -> np.ndarray | None:
    """Greedy any-angle smoothing: from each kept vertex jump to the farthest visible one.

    Every kept segment has passed ``visible`` (the exact test), so the result is safe even
    where the input came from the grid. None if some consecutive pair is not visible.
    """
    keep = [0]
    i, last = 0, len(points) - 1
    while i < last:
        cand = np.arange(i + 1, last + 1)
        ok = visible(points[i], points[cand])
        if not ok.any():
            return None
        i = int(cand[np.flatnonzero(ok)[-1]])
        keep.append(i)
    return points[keep]
