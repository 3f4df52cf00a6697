"""Free-space roadmaps for the sequenced executive's waypoints (issue 10).

A grid over the box, the clearance of every cell to the bodies that stand still, and the
cheapest 8-connected path (Dijkstra, scipy) through the cells where the moving body fits,
shortened to straight legs that stay in free cells. Nothing here moves a body: the
waypoints are handed to the same navigation-function controllers and clearance-bounded
integrator as every other motion (:func:`pipeline.engine.kernels._segment`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

_OFFSETS = ((1, 0), (0, 1), (1, 1), (1, -1))


class Grid:
    """Cell centres of the box at spacing ``res``."""

    def __init__(self, box: np.ndarray, res: float) -> None:
        self.box = box
        self.res = res
        self.xs = np.arange(box[0] + res / 2, box[1], res)
        self.ys = np.arange(box[2] + res / 2, box[3], res)
        X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
        self.C = np.stack([X.ravel(), Y.ravel()], axis=1)
        self.shape = X.shape
        self.wall = np.minimum.reduce([X - box[0], box[1] - X, Y - box[2], box[3] - Y])

    def clearance(self, pos: np.ndarray, radii: np.ndarray, skip: list[int], rad: float) -> np.ndarray:
        """Gap between a disk of radius ``rad`` centred in each cell and the parts (but
        ``skip``) and walls."""
        c = self.wall - rad
        X = self.C[:, 0].reshape(self.shape)
        Y = self.C[:, 1].reshape(self.shape)
        for k in range(pos.shape[0]):
            if k in skip:
                continue
            c = np.minimum(c, np.hypot(X - pos[k, 0], Y - pos[k, 1]) - radii[k] - rad)
        return c

    def cell(self, pt: np.ndarray) -> tuple[int, int]:
        i = int(np.clip(round((pt[0] - self.xs[0]) / self.res), 0, self.shape[0] - 1))
        j = int(np.clip(round((pt[1] - self.ys[0]) / self.res), 0, self.shape[1] - 1))
        return i, j

    def point(self, ij: tuple[int, int]) -> np.ndarray:
        return np.array([self.xs[ij[0]], self.ys[ij[1]]])

    def nearest_free(self, pt: np.ndarray, free: np.ndarray, within: float,
                     reach: Callable[[np.ndarray], bool] | None = None) -> tuple[int, int] | None:
        """The free cell nearest to ``pt`` (within ``within``) that ``reach`` accepts (a body
        at pt can move straight to it), or None."""
        i, j = self.cell(pt)
        if free[i, j] and (reach is None or reach(self.point((i, j)))):
            return i, j
        w = int(math.ceil(within / self.res))
        i0, i1 = max(0, i - w), min(self.shape[0], i + w + 1)
        j0, j1 = max(0, j - w), min(self.shape[1], j + w + 1)
        sub = free[i0:i1, j0:j1]
        if not sub.any():
            return None
        ii, jj = np.nonzero(sub)
        d = (ii + i0 - i) ** 2 + (jj + j0 - j) ** 2
        for k in np.argsort(d, kind="stable")[:200]:
            c = int(ii[k] + i0), int(jj[k] + j0)
            if reach is None or reach(self.point(c)):
                return c
        return None


def shortest_path(grid: Grid, free: np.ndarray, cost: np.ndarray, a: tuple[int, int],
                  b: tuple[int, int]) -> list[tuple[int, int]] | None:
    """Cheapest 8-connected path of free cells from a to b (edge weight: length times the
    mean cost of its cells), or None."""
    nx, ny = grid.shape
    idx = -np.ones(grid.shape, dtype=np.int64)
    idx[free] = np.arange(int(free.sum()))
    rows, cols, w = [], [], []
    for di, dj in _OFFSETS:
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        A = idx[i0:i1, j0:j1]
        B = idx[i0 + di:i1 + di, j0 + dj:j1 + dj]
        ok = (A >= 0) & (B >= 0)
        ca = cost[i0:i1, j0:j1][ok]
        cb = cost[i0 + di:i1 + di, j0 + dj:j1 + dj][ok]
        L = math.hypot(di, dj) * grid.res
        rows.append(A[ok])
        cols.append(B[ok])
        w.append(0.5 * L * (ca + cb))
    n = int(free.sum())
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    ww = np.concatenate(w)
    g = csr_matrix((np.r_[ww, ww], (np.r_[r, c], np.r_[c, r])), shape=(n, n))
    src, dst = int(idx[a]), int(idx[b])
    if src < 0 or dst < 0:
        return None
    dist, pred = dijkstra(g, indices=src, return_predecessors=True)
    if not math.isfinite(dist[dst]):
        return None
    cells = np.argwhere(free)
    out = [dst]
    while out[-1] != src:
        out.append(int(pred[out[-1]]))
    return [tuple(int(v) for v in cells[k]) for k in reversed(out)]  # type: ignore[misc]


def shortcut(grid: Grid, free: np.ndarray, path: list[tuple[int, int]], max_leg: float) -> list[np.ndarray]:
    """Waypoints along a cell path: from each kept point, the farthest later cell reached by
    a straight leg (at most ``max_leg`` long) through free cells only."""
    pts = [grid.point(c) for c in path]
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        best = i + 1
        for j in range(i + 2, len(pts)):
            if np.linalg.norm(pts[j] - pts[i]) > max_leg:
                break
            if _visible(grid, free, pts[i], pts[j]):
                best = j
        out.append(pts[best])
        i = best
    return out


def _visible(grid: Grid, free: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    k = max(2, int(math.ceil(float(np.linalg.norm(b - a)) / (0.5 * grid.res))))
    t = np.linspace(0.0, 1.0, k + 1)[:, None]
    q = a + t * (b - a)
    i = np.clip(np.rint((q[:, 0] - grid.xs[0]) / grid.res).astype(np.int64), 0, grid.shape[0] - 1)
    j = np.clip(np.rint((q[:, 1] - grid.ys[0]) / grid.res).astype(np.int64), 0, grid.shape[1] - 1)
    return bool(free[i, j].all())
