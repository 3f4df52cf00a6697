"""Exact clearance of straight motions of disks: the test every planned segment must pass.

The grid only proposes paths; a segment is accepted only if the swept disk stays clear of
every other disk and of the walls, computed in closed form (distance from a centre to a
segment), never sampled. Vectorised over many segments at once, because the shortcut
smoother asks "which later vertex is visible from here?" for a whole path in one call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pipeline.baseline import kernels, work


def point_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point c (K, 2) to each segment a->b (L, 2 each): shape (K, L)."""
    c, a, b = np.atleast_2d(c), np.atleast_2d(a), np.atleast_2d(b)
    d = b - a
    ll = np.einsum("li,li->l", d, d)
    w = c[:, None, :] - a[None, :, :]
    s = np.clip(np.einsum("kli,li->kl", w, d) / np.maximum(ll, 1e-300), 0.0, 1.0)
    return np.linalg.norm(w - s[..., None] * d[None], axis=2)


def wall_gaps(points: np.ndarray, box: np.ndarray, radius: float) -> np.ndarray:
    """Gap between a disk of ``radius`` centred at each point (M, 2) and the nearest wall."""
    x, y = points[:, 0], points[:, 1]
    return np.minimum(np.minimum(x - box[0], box[1] - x), np.minimum(y - box[2], box[3] - y)) - radius


def segments_clear(a: np.ndarray, b: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray,
                   box: np.ndarray, eps: float) -> np.ndarray:
    """Which segments a->b (M, 2) a disk of ``radius`` can sweep without touching anything
    (``segments_clear_numpy``, compiled: the planner's innermost test)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = np.ascontiguousarray(np.broadcast_to(a, shape)), np.ascontiguousarray(np.broadcast_to(b, shape))
    return kernels.segments_clear(a, b, float(radius), np.asarray(centres, dtype=np.float64).reshape(-1, 2),
                                  np.asarray(radii, dtype=np.float64), np.asarray(box, dtype=np.float64), float(eps))


def segments_clear_numpy(a: np.ndarray, b: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray,
                         box: np.ndarray, eps: float) -> np.ndarray:
    """Which segments a->b (M, 2) a disk of ``radius`` can sweep without touching anything.

    A segment passes if both ends are strictly clear and the swept disk keeps a gap above
    ``min(eps, half the smaller end gap)`` to every obstacle: a motion may start or end
    closer than ``eps`` (the robot at its contact point, a part in a tight goal slot) but
    never dips below half of where it started or ended. The box is convex, so the walls
    need checking at the ends only.
    """
    ok = (wall_gaps(a, box, radius) > 0) & (wall_gaps(b, box, radius) > 0)
    if centres.shape[0] == 0:
        return ok
    reach = (radii + radius)[None, :]
    # plain arithmetic on (M, K) arrays: this is the planner's innermost test
    wx = centres[None, :, 0] - a[:, 0:1]
    wy = centres[None, :, 1] - a[:, 1:2]
    dx = b[:, 0:1] - a[:, 0:1]
    dy = b[:, 1:2] - a[:, 1:2]
    ga = np.sqrt(wx * wx + wy * wy) - reach
    gb = np.sqrt((wx - dx) ** 2 + (wy - dy) ** 2) - reach
    ll = dx * dx + dy * dy
    s = np.clip((wx * dx + wy * dy) / np.maximum(ll, 1e-300), 0.0, 1.0)
    seg = np.sqrt((wx - s * dx) ** 2 + (wy - s * dy) ** 2) - reach
    th = np.minimum(eps, 0.5 * np.minimum(ga, gb))
    return ok & np.all((ga > 0) & (gb > 0) & (seg > th), axis=1)


def point_gaps(p: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Smallest gap of a disk at each point (M, 2) to the walls and the given disks."""
    g = wall_gaps(p, box, radius)
    if centres.shape[0]:
        d = np.sqrt((p[:, None, 0] - centres[None, :, 0]) ** 2 + (p[:, None, 1] - centres[None, :, 1]) ** 2)
        g = np.minimum(g, (d - radii[None, :] - radius).min(axis=1))
    return g


def polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


class Body:
    """A rigid set of disks that translates as one: the robot alone (travel) or the robot
    and the part it tows (offsets relative to the reference point, the part's centre).
    """

    def __init__(self, offsets: ArrayLike, radii: ArrayLike) -> None:
        self.offsets = np.atleast_2d(np.asarray(offsets, dtype=np.float64))
        self.radii = np.atleast_1d(np.asarray(radii, dtype=np.float64))

    def clear(self, a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray,
              box: np.ndarray, eps: float) -> np.ndarray:
        """``segments_clear`` for every disk of the body; a, b are reference points (M, 2)
        (compiled: ``clear_numpy``)."""
        a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
        b = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 2)
        if a.shape[0] != b.shape[0] and 1 not in (a.shape[0], b.shape[0]):
            raise ValueError(f"segments: {a.shape[0]} starts and {b.shape[0]} ends")
        work.charge(work.CLEAR)
        return kernels.body_clear(a, b, self.offsets, self.radii, np.asarray(centres, dtype=np.float64).reshape(-1, 2),
                                  np.asarray(radii, dtype=np.float64), np.asarray(box, dtype=np.float64), float(eps))

    def clear_numpy(self, a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                    box: np.ndarray, eps: float) -> np.ndarray:
        """``clear`` in NumPy, disk by disk: its definition."""
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        ok = np.ones(np.broadcast_shapes(a.shape, b.shape)[0], dtype=bool)
        for off, rad in zip(self.offsets, self.radii):
            ok &= segments_clear_numpy(a + off, b + off, float(rad), centres, radii, box, eps)
        return ok

    def gaps(self, p: np.ndarray, centres: np.ndarray, radii: np.ndarray, box: np.ndarray) -> np.ndarray:
        """Smallest gap of the body at each reference point (M, 2) (compiled: ``gaps_numpy``)."""
        work.charge(work.GAPS)
        return kernels.body_gaps(np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 2), self.offsets, self.radii,
                                 np.asarray(centres, dtype=np.float64).reshape(-1, 2),
                                 np.asarray(radii, dtype=np.float64), np.asarray(box, dtype=np.float64))

    def gaps_numpy(self, p: np.ndarray, centres: np.ndarray, radii: np.ndarray, box: np.ndarray) -> np.ndarray:
        """``gaps`` in NumPy, disk by disk: its definition."""
        p = np.atleast_2d(p)
        return np.minimum.reduce([point_gaps(p + off, float(rad), centres, radii, box)
                                  for off, rad in zip(self.offsets, self.radii)])

    def gap(self, p: np.ndarray, centres: np.ndarray, radii: np.ndarray, box: np.ndarray) -> float:
        return float(self.gaps(p, centres, radii, box)[0])
