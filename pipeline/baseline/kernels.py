"""Compiled loops of the planner's grid: free nodes, the search graph, exact segment tests.

The planner spends most of its time in three small functions called thousands of times a
run: which grid nodes a body fits on, the graph of the free nodes a search runs on, and the
exact clearance of straight motions. As NumPy they cost mostly array set-up (a few hundred
microseconds a call); compiled they cost a tenth of that. Each computes exactly what the
NumPy definition it replaces does, operation for operation in float64 (no fastmath), so
plans do not change: ``tests/test_baseline.py`` holds them against those definitions. The
searches (one grid, and the towing graph's stack of grids) give SciPy's Dijkstra bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _span(lo: float, hi: float, origin: float, res: float, count: int) -> tuple[int, int]:
    return max(int(math.floor((lo - origin) / res)), 0), min(int(math.ceil((hi - origin) / res)) + 1, count)


@njit(cache=True, nogil=True)
def free_nodes(xs: np.ndarray, ys: np.ndarray, box: np.ndarray, res: float, offsets: np.ndarray,
               body_radii: np.ndarray, centres: np.ndarray, radii: np.ndarray, margin: float,
               squares: np.ndarray) -> np.ndarray:
    """(ny, nx) mask: the body, its reference point on a node, keeps more than ``margin`` to
    the walls and to every disk (``Grid.free``'s loop). ``squares[b, c]`` is the squared reach
    of body disk b and disk c, computed by the caller as the NumPy definition does."""
    nx, ny = xs.size, ys.size
    ok = np.ones((ny, nx), dtype=np.bool_)
    for b in range(body_radii.size):
        ox, oy = offsets[b, 0], offsets[b, 1]
        inset = body_radii[b] + margin
        # the walls' test, a row's and a column's, each evaluated once: xs and ys increase (and
        # rounding keeps order), so the columns that pass are one run [i0, i1)
        i0, i1 = nx, nx
        for i in range(nx):
            x = xs[i] + ox
            if (x > box[0] + inset) and (x < box[1] - inset):
                if i0 == nx:
                    i0 = i
                i1 = i + 1
        for j in range(ny):
            y = ys[j] + oy
            if (y > box[2] + inset) and (y < box[3] - inset):
                ok[j, :i0] = False
                ok[j, i1:] = False
            else:
                ok[j, :] = False
        for c in range(radii.size):
            reach = body_radii[b] + radii[c] + margin
            cx, cy = centres[c, 0] - ox, centres[c, 1] - oy
            i0, i1 = _span(cx - reach, cx + reach, box[0], res, nx)
            j0, j1 = _span(cy - reach, cy + reach, box[2], res, ny)
            if i0 >= i1:
                continue
            r2 = squares[b, c]
            # a row's blocked nodes (the test below, node by node in the definition) are one run
            # round the column nearest the centre, since (xs[i] - cx)**2 falls then rises, in
            # floats too (rounding keeps order): find its ends from a guess, by the same test
            m = min(max(int(math.floor((cx - box[0]) / res)), i0), i1 - 1)
            while m + 1 < i1 and _sq(xs[m + 1] - cx) < _sq(xs[m] - cx):
                m += 1
            while m > i0 and _sq(xs[m - 1] - cx) < _sq(xs[m] - cx):
                m -= 1
            for j in range(j0, j1):
                dy = ys[j] - cy
                dy2 = dy * dy
                if not _blocked(xs[m] - cx, dy2, r2):
                    continue
                w = math.sqrt(max(r2 - dy2, 0.0))
                a = min(max(int(math.ceil((cx - w - box[0]) / res)), i0), m)
                while a > i0 and _blocked(xs[a - 1] - cx, dy2, r2):
                    a -= 1
                while not _blocked(xs[a] - cx, dy2, r2):
                    a += 1
                e = min(max(int(math.floor((cx + w - box[0]) / res)) + 1, m + 1), i1)
                while e < i1 and _blocked(xs[e] - cx, dy2, r2):
                    e += 1
                while not _blocked(xs[e - 1] - cx, dy2, r2):
                    e -= 1
                ok[j, a:e] = False
    return ok


@njit(cache=True, nogil=True, inline="always")
def _sq(d: float) -> float:
    return d * d


@njit(cache=True, nogil=True, inline="always")
def _blocked(dx: float, dy2: float, r2: float) -> bool:
    """``free_nodes``' test of one node against one disk, as the NumPy definition makes it."""
    return not (dx * dx + dy2 > r2)


@njit(cache=True, nogil=True)
def near_nodes(xs: np.ndarray, ys: np.ndarray, box: np.ndarray, res: float, px: float, py: float,
               radius: float) -> np.ndarray:
    """``Grid.near``: indices of the nodes within ``radius`` of (px, py), row by row."""
    nx, ny = xs.size, ys.size
    i0, i1 = _span(px - radius, px + radius, box[0], res, nx)
    j0, j1 = _span(py - radius, py + radius, box[2], res, ny)
    out = np.empty(max(i1 - i0, 0) * max(j1 - j0, 0), dtype=np.int64)
    k = 0
    for j in range(j0, j1):
        dy = ys[j] - py
        for i in range(i0, i1):
            dx = xs[i] - px
            if math.sqrt(dx * dx + dy * dy) <= radius:
                out[k] = j * nx + i
                k += 1
    return out[:k]


@njit(cache=True, nogil=True)
def near_nodes_many(xs: np.ndarray, ys: np.ndarray, box: np.ndarray, res: float, points: np.ndarray,
                    radius: float) -> tuple[np.ndarray, np.ndarray]:
    """``near_nodes`` for each point (M, 2) in one call: the indices one after the other, and
    the point each came from."""
    parts = [near_nodes(xs, ys, box, res, points[m, 0], points[m, 1], radius) for m in range(points.shape[0])]
    total = 0
    for p in parts:
        total += p.size
    idx = np.empty(total, dtype=np.int64)
    owner = np.empty(total, dtype=np.int64)
    k = 0
    for m in range(len(parts)):
        p = parts[m]
        idx[k:k + p.size] = p
        owner[k:k + p.size] = m
        k += p.size
    return idx, owner


@njit(cache=True, nogil=True)
def _root(parent: np.ndarray, v: int) -> int:
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@njit(cache=True, nogil=True)
def _join(parent: np.ndarray, a: int, b: int) -> None:
    a, b = _root(parent, a), _root(parent, b)
    if a != b:
        parent[max(a, b)] = min(a, b)


@njit(cache=True, nogil=True)
def label8(free: np.ndarray, ny: int, nx: int) -> tuple[np.ndarray, int]:
    """8-connected component labels of each (ny, nx) layer of ``free`` (K, ny * nx), 1..count
    numbered across layers in raster order of each component's first node, 0 where not free:
    ``scipy.ndimage.label`` of the stacked layers with 8-neighbours within a layer, bit for bit,
    at a quarter of its cost. Runs of free nodes along rows, joined to the runs of the row
    below that touch them (union-find, the earliest run the root)."""
    K, n = free.shape
    lab = np.zeros((K, n), dtype=np.int32)
    cap = ny * ((nx + 1) // 2) + 1  # a row of nx nodes holds at most (nx + 1) // 2 runs
    start = np.empty(cap, dtype=np.int64)
    stop = np.empty(cap, dtype=np.int64)  # one past the run's last node
    row = np.empty(cap, dtype=np.int64)
    parent = np.empty(cap, dtype=np.int64)
    name = np.empty(cap, dtype=np.int32)
    count = 0
    for k in range(K):
        f = free[k]
        runs = 0
        below0 = below1 = 0  # the runs of the row below: below0 <= q < below1
        for j in range(ny):
            here = runs
            base = j * nx
            q = below0
            i = 0
            while i < nx:
                if not f[base + i]:
                    i += 1
                    continue
                a = i
                while i < nx and f[base + i]:
                    i += 1
                start[runs], stop[runs], row[runs], parent[runs] = a, i, j, runs
                # runs below touching [a - 1, i]: their span [s, e) meets it when e >= a and s <= i
                while q < below1 and stop[q] < a:
                    q += 1
                t = q
                while t < below1 and start[t] <= i:
                    _join(parent, runs, t)
                    t += 1
                if t > q:
                    q = t - 1  # the last run touched may touch the next run here too
                runs += 1
            below0, below1 = here, runs
        for r in range(runs):
            root = _root(parent, r)
            if root == r:
                count += 1
                name[r] = count
            else:
                name[r] = name[root]
            base = row[r] * nx
            for v in range(base + start[r], base + stop[r]):
                lab[k, v] = name[r]
    return lab, count


@njit(cache=True, nogil=True)
def main_class(labels: np.ndarray, count: int, links: np.ndarray, near: np.ndarray, share: float) -> bool:
    """Whether a labelled node of ``near``, in some layer, lies in a class of at least ``share``
    of the largest class's nodes. ``labels`` (K, n) are the layers' 8-connected components
    (1..count, 0 where not free, numbered across layers); a class joins the components of node
    v in layers k and k + 1 (mod K) wherever ``links[k, v]`` (the planner's pair peel)."""
    K, n = labels.shape
    parent = np.arange(count + 1)
    nodes = np.zeros(count + 1, dtype=np.int64)
    for k in range(K):
        k2 = (k + 1) % K
        for v in range(n):
            a = labels[k, v]
            if a:
                nodes[a] += 1
                if links[k, v]:
                    _join(parent, a, labels[k2, v])
    size = np.zeros(count + 1, dtype=np.int64)
    for c in range(1, count + 1):
        size[_root(parent, c)] += nodes[c]
    largest = size.max()
    best = 0
    for k in range(K):
        for v in near:
            a = labels[k, v]
            if a:
                best = max(best, size[_root(parent, a)])
    return best > 0 and best >= share * largest


@njit(cache=True, nogil=True)
def graph(free: np.ndarray, nx: int, ny: int, dy: np.ndarray, dx: np.ndarray, w: np.ndarray,
          src: np.ndarray, src_w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR arrays (data, indices, indptr) of the 8-connected graph over the free nodes plus a
    virtual source (row ``nx * ny``) joined to ``src``: edges by the node they leave, in the
    neighbour order given, as ``Grid.search`` built them with NumPy."""
    n = nx * ny
    cap = 8 * int(free.sum()) + src.size
    data = np.empty(cap, dtype=np.float64)
    indices = np.empty(cap, dtype=np.int64)
    indptr = np.zeros(n + 2, dtype=np.int64)
    e = 0
    for v in range(n):
        if free[v]:
            y, x = v // nx, v % nx
            for k in range(dy.size):
                yy, xx = y + dy[k], x + dx[k]
                if 0 <= yy < ny and 0 <= xx < nx:
                    u = yy * nx + xx
                    if free[u]:
                        data[e] = w[k]
                        indices[e] = u
                        e += 1
        indptr[v + 1] = e
    for s in range(src.size):
        data[e] = src_w[s]
        indices[e] = src[s]
        e += 1
    indptr[n + 1] = e
    return data[:e], indices[:e], indptr


@njit(cache=True, nogil=True)
def _before(d1: float, i1: int, d2: float, i2: int) -> bool:
    """Heap order: nearer first, and of two as near, the higher index (SciPy's queue of
    (-distance, index) pairs, a max-heap)."""
    return d1 < d2 or (d1 == d2 and i1 > i2)


@njit(cache=True, nogil=True)
def dijkstra_grid(free: np.ndarray, nx: int, ny: int, dy: np.ndarray, dx: np.ndarray, w: np.ndarray,
                  src: np.ndarray, src_w: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, int]:
    """``dijkstra(csr_matrix(graph(...)), indices=nx * ny, return_predecessors=True, limit=limit)``
    without building the graph: distances (inf where unreached) and predecessors (int32, -9999
    where none), bit for bit, and how many distances are finite. SciPy (>= 1.15) settles nodes
    from a lazy priority queue in a total order, (distance, -index), so the same order gives the
    same predecessors where paths tie, whatever the queue's inner layout."""
    n = nx * ny
    dist = np.full(n + 1, np.inf)
    pred = np.full(n + 1, -9999, dtype=np.int32)
    cap = 8 * n + src.size + 1
    hd = np.empty(cap)
    hi = np.empty(cap, dtype=np.int64)
    size = 1
    hd[0], hi[0] = 0.0, n
    dist[n] = 0.0
    reached = 1
    while size:
        d, v = hd[0], hi[0]
        size -= 1
        if size:  # the last entry to the root, sifted down
            ld, li = hd[size], hi[size]
            j = 0
            while True:
                c = 2 * j + 1
                if c >= size:
                    break
                if c + 1 < size and _before(hd[c + 1], hi[c + 1], hd[c], hi[c]):
                    c += 1
                if not _before(hd[c], hi[c], ld, li):
                    break
                hd[j], hi[j] = hd[c], hi[c]
                j = c
            hd[j], hi[j] = ld, li
        if dist[v] < d:  # stale: v was settled nearer
            continue
        if v == n:
            count = src.size
        elif free[v]:
            count = dy.size
        else:
            count = 0
        y, x = v // nx, v % nx
        for k in range(count):
            if v == n:
                u, wk = src[k], src_w[k]
            else:
                yy, xx = y + dy[k], x + dx[k]
                if not (0 <= yy < ny and 0 <= xx < nx):
                    continue
                u = yy * nx + xx
                if not free[u]:
                    continue
                wk = w[k]
            nv = d + wk
            if nv <= limit and dist[u] > nv:
                if dist[u] == np.inf:
                    reached += 1
                dist[u] = nv
                pred[u] = v
                j = size  # push, sifted up
                size += 1
                while j:
                    p = (j - 1) // 2
                    if not _before(nv, u, hd[p], hi[p]):
                        break
                    hd[j], hi[j] = hd[p], hi[p]
                    j = p
                hd[j], hi[j] = nv, u
    return dist, pred, reached


@njit(cache=True, nogil=True)
def dijkstra_layers(layers: np.ndarray, nx: int, ny: int, dy: np.ndarray, dx: np.ndarray, w: np.ndarray,
                    link_a: np.ndarray, link_b: np.ndarray, link_mask: np.ndarray, link_cost: np.ndarray,
                    src: np.ndarray, src_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Grid.search_layers_scipy``'s Dijkstra without building its graph, bit for bit, as
    ``dijkstra_grid`` does for one layer: node ``a * n + v`` has the grid's edges within layer a
    (both ends free there) and, for each link l joining layers (a, b) or (b, a) at v, an edge of
    ``link_cost[l]`` to v's node in the other layer; the virtual source ``K * n`` has ``src``.
    Links must join distinct layer pairs (the graph would sum duplicate edges)."""
    n = nx * ny
    kk = layers.shape[0]
    total = kk * n
    dist = np.full(total + 1, np.inf)
    pred = np.full(total + 1, -9999, dtype=np.int32)
    cap = kk * 8 * n + 2 * link_a.size * n + src.size + 1
    hd = np.empty(cap)
    hi = np.empty(cap, dtype=np.int64)
    size = 1
    hd[0], hi[0] = 0.0, total
    dist[total] = 0.0
    nl = link_a.size
    layer = node = y = x = 0
    while size:
        d, v = hd[0], hi[0]
        size -= 1
        if size:  # the last entry to the root, sifted down
            ld, li = hd[size], hi[size]
            j = 0
            while True:
                c = 2 * j + 1
                if c >= size:
                    break
                if c + 1 < size and _before(hd[c + 1], hi[c + 1], hd[c], hi[c]):
                    c += 1
                if not _before(hd[c], hi[c], ld, li):
                    break
                hd[j], hi[j] = hd[c], hi[c]
                j = c
            hd[j], hi[j] = ld, li
        if dist[v] < d:  # stale: v was settled nearer
            continue
        if v == total:
            count = src.size
        else:
            layer, node = v // n, v % n
            count = dy.size + 2 * nl if layers[layer, node] else 2 * nl
            y, x = node // nx, node % nx
        for k in range(count):
            if v == total:
                u, wk = src[k], src_w[k]
            elif k < 2 * nl:  # the links first (any order gives the same result)
                ell = k // 2
                if k % 2 == 0:
                    if link_a[ell] != layer or not link_mask[ell, node]:
                        continue
                    u = link_b[ell] * n + node
                else:
                    if link_b[ell] != layer or not link_mask[ell, node]:
                        continue
                    u = link_a[ell] * n + node
                wk = link_cost[ell]
            else:
                kd = k - 2 * nl
                yy, xx = y + dy[kd], x + dx[kd]
                if not (0 <= yy < ny and 0 <= xx < nx):
                    continue
                u = layer * n + yy * nx + xx
                if not layers[layer, yy * nx + xx]:
                    continue
                wk = w[kd]
            nv = d + wk
            if dist[u] > nv:
                dist[u] = nv
                pred[u] = v
                j = size  # push, sifted up
                size += 1
                while j:
                    p = (j - 1) // 2
                    if not _before(nv, u, hd[p], hi[p]):
                        break
                    hd[j], hi[j] = hd[p], hi[p]
                    j = p
                hd[j], hi[j] = nv, u
    return dist, pred


@njit(cache=True, nogil=True)
def _segment_clear(ax: float, ay: float, bx: float, by: float, radius: float, centres: np.ndarray,
                   radii: np.ndarray, box: np.ndarray, eps: float) -> bool:
    wa = min(min(ax - box[0], box[1] - ax), min(ay - box[2], box[3] - ay)) - radius
    wb = min(min(bx - box[0], box[1] - bx), min(by - box[2], box[3] - by)) - radius
    ok = wa > 0 and wb > 0
    ddx, ddy = bx - ax, by - ay
    ll = ddx * ddx + ddy * ddy
    for k in range(radii.size):
        if not ok:
            break
        reach = radii[k] + radius
        wx, wy = centres[k, 0] - ax, centres[k, 1] - ay
        ga = math.sqrt(wx * wx + wy * wy) - reach
        ex, ey = wx - ddx, wy - ddy
        gb = math.sqrt(ex * ex + ey * ey) - reach
        t = (wx * ddx + wy * ddy) / max(ll, 1e-300)
        t = min(max(t, 0.0), 1.0)
        px, py = wx - t * ddx, wy - t * ddy
        seg = math.sqrt(px * px + py * py) - reach
        th = min(eps, 0.5 * min(ga, gb))
        ok = ga > 0 and gb > 0 and seg > th
    return ok


@njit(cache=True, nogil=True)
def segments_clear(a: np.ndarray, b: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray,
                   box: np.ndarray, eps: float) -> np.ndarray:
    """``geometry.segments_clear``, a loop over segments and disks instead of (M, K) arrays."""
    m = a.shape[0]
    out = np.empty(m, dtype=np.bool_)
    for s in range(m):
        out[s] = _segment_clear(a[s, 0], a[s, 1], b[s, 0], b[s, 1], radius, centres, radii, box, eps)
    return out


@njit(cache=True, nogil=True)
def body_clear(a: np.ndarray, b: np.ndarray, offsets: np.ndarray, body_radii: np.ndarray, centres: np.ndarray,
               radii: np.ndarray, box: np.ndarray, eps: float) -> np.ndarray:
    """``Body.clear``: ``segments_clear`` for each disk of a body (its ends shifted by the disk's
    offset, as ``a + off`` does), all in one call; a or b may be one row, broadcast."""
    m = 0 if min(a.shape[0], b.shape[0]) == 0 else max(a.shape[0], b.shape[0])
    out = np.empty(m, dtype=np.bool_)
    for s in range(m):
        sa = s if a.shape[0] > 1 else 0
        sb = s if b.shape[0] > 1 else 0
        ok = True
        for d in range(body_radii.size):
            ox, oy = offsets[d, 0], offsets[d, 1]
            if not _segment_clear(a[sa, 0] + ox, a[sa, 1] + oy, b[sb, 0] + ox, b[sb, 1] + oy, body_radii[d],
                                  centres, radii, box, eps):
                ok = False
                break
        out[s] = ok
    return out


@njit(cache=True, nogil=True)
def trace_clearance(box: np.ndarray, radii: np.ndarray, rho: float, robot: np.ndarray, parts: np.ndarray,
                    mated: np.ndarray) -> np.ndarray:
    """``trajectory.clearance`` row by row: the smallest part-part, robot-part (the towed part
    excepted) and body-wall gap of each state, without the (rows, pairs) temporaries."""
    rows, n = parts.shape[0], parts.shape[1]
    out = np.empty(rows)
    for t in range(rows):
        x, y = robot[t, 0], robot[t, 1]
        g = min(min(min(x - box[0], box[1] - x), y - box[2]), box[3] - y) - rho
        for k in range(n):
            if k == mated[t]:
                continue
            dx, dy = robot[t, 0] - parts[t, k, 0], robot[t, 1] - parts[t, k, 1]
            g = min(g, math.sqrt(dx * dx + dy * dy) - rho - radii[k])
        for k in range(n):
            px, py = parts[t, k, 0], parts[t, k, 1]
            g = min(g, min(min(min(px - box[0], box[1] - px), py - box[2]), box[3] - py) - radii[k])
        for i in range(n):
            for j in range(i + 1, n):
                dx, dy = parts[t, i, 0] - parts[t, j, 0], parts[t, i, 1] - parts[t, j, 1]
                g = min(g, math.sqrt(dx * dx + dy * dy) - radii[i] - radii[j])
        out[t] = g
    return out


@njit(cache=True, nogil=True)
def masked_argmin(dist: np.ndarray, idx: np.ndarray) -> int:
    """``int(np.argmin(np.where(mask, dist[:mask.size], np.inf)))`` for ``idx = np.flatnonzero(mask)``:
    the first index of the smallest masked distance (0 when none is finite, as argmin of all-inf
    gives)."""
    best, at = np.inf, 0
    for i in idx:
        if dist[i] < best:
            best, at = dist[i], i
    return at


@njit(cache=True, nogil=True)
def disk_gaps(points: np.ndarray, box: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The gap of a disk of ``radius`` at each point (M, 2) to the walls and to every disk:
    ``wall_gaps`` folded with ``np.minimum`` over ``np.linalg.norm(points - c, axis=1) - r - radius``,
    the same operations in the same order, one point at a time."""
    m = points.shape[0]
    out = np.empty(m)
    for i in range(m):
        x, y = points[i, 0], points[i, 1]
        g = min(min(x - box[0], box[1] - x), min(y - box[2], box[3] - y)) - radius
        for k in range(centres.shape[0]):
            dx, dy = x - centres[k, 0], y - centres[k, 1]
            g = min(g, math.sqrt(dx * dx + dy * dy) - radii[k] - radius)
        out[i] = g
    return out


@njit(cache=True, nogil=True)
def body_gaps(p: np.ndarray, offsets: np.ndarray, body_radii: np.ndarray, centres: np.ndarray, radii: np.ndarray,
              box: np.ndarray) -> np.ndarray:
    """``Body.gaps``: the smallest gap of any disk of a body at each reference point (M, 2) to the
    walls and the disks, as ``point_gaps`` computes it for each disk (``(p + off)``, then the
    same subtractions; minima are exact in any order)."""
    m = p.shape[0]
    out = np.empty(m)
    for i in range(m):
        g = np.inf
        for d in range(body_radii.size):
            x, y, rad = p[i, 0] + offsets[d, 0], p[i, 1] + offsets[d, 1], body_radii[d]
            g = min(g, min(min(x - box[0], box[1] - x), min(y - box[2], box[3] - y)) - rad)
            for k in range(radii.size):
                dx, dy = x - centres[k, 0], y - centres[k, 1]
                g = min(g, math.sqrt(dx * dx + dy * dy) - radii[k] - rad)
        out[i] = g
    return out
