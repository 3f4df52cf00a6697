"""The paper's simulation study (section 3.1): six parts, six goals of graded difficulty.

Difficulty is the destination beta (ordered pairs, as printed). One compact packing of the
six parts is scaled about its centroid until each target log10 beta is hit, so the six
goals differ only in how tightly they are packed: a clean difficulty axis. The initial
configurations are shared by all goals (common random numbers), so the difficulty trend is
not drowned in seed noise.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from pipeline.errors import InputError
from pipeline.model.problem import log10_beta

# Fig. 4: beta = 1.3e57, 7.5e55, 3.0e54, 7.6e52, 9.3e50, 8.8e48
PAPER_LOG10_BETA = {"a": 57.11, "b": 55.88, "c": 54.48, "d": 52.88, "e": 50.97, "f": 48.94}
PAPER_RADII = (2.5, 3.0, 3.5, 4.0, 4.5, 5.0)


def _touching(p1: np.ndarray, r1: float, p2: np.ndarray, r2: float, r: float, side: float) -> np.ndarray:
    """Centre of a disk of radius r touching disks (p1, r1) and (p2, r2), on one side of p1->p2."""
    a, b = r1 + r, r2 + r
    d = float(np.linalg.norm(p2 - p1))
    x = (a * a - b * b + d * d) / (2 * d)
    y = math.sqrt(max(a * a - x * x, 0.0))
    e = (p2 - p1) / d
    n = np.array([-e[1], e[0]])
    return p1 + x * e + side * y * n


def base_packing(radii: np.ndarray, layout: str = "rows") -> np.ndarray:
    """A touching packing of the parts, centred on the origin.

    ``rows``: two rows of three, largest first, every part on the outside of the cluster
    (reachable by the robot from some side). ``ring``: the largest part in the middle with
    the others around it, the middle part enclosed once the ring is in place.
    """
    order = np.argsort(radii)[::-1]
    sorted_radii = radii[order]
    pos = np.zeros((len(radii), 2))
    if layout == "ring":
        c = sorted_radii[0]
        widths = [2 * math.asin(sorted_radii[k] / (c + sorted_radii[k])) for k in range(1, len(sorted_radii))]
        spare = (2 * math.pi - sum(widths)) / len(widths)
        if spare < 0:
            raise InputError("ring packing: the parts do not fit around the largest one")
        ang = 0.0
        for k in range(1, len(sorted_radii)):
            a0 = ang + widths[k - 1] / 2
            pos[k] = (c + sorted_radii[k]) * np.array([math.cos(a0), math.sin(a0)])
            ang += widths[k - 1] + spare
    elif layout == "rows":
        # first row left to right, touching; then each disk of the second row nestles
        # below two neighbours of the first row (or below the last placed disk)
        n = len(sorted_radii)
        top = (n + 1) // 2
        for k in range(1, top):
            pos[k] = pos[k - 1] + np.array([sorted_radii[k - 1] + sorted_radii[k], 0.0])
        for j, k in enumerate(range(top, n)):
            if k - 1 == j:  # two parts: the second below the first
                pos[k] = pos[j] - np.array([0.0, sorted_radii[j] + sorted_radii[k]])
            elif j + 1 < top:
                pos[k] = _touching(pos[j], sorted_radii[j], pos[j + 1], sorted_radii[j + 1], sorted_radii[k], side=-1.0)
            else:
                pos[k] = _touching(pos[k - 1], sorted_radii[k - 1], pos[j], sorted_radii[j], sorted_radii[k], side=-1.0)
        # the nestled disks may overlap their row neighbours; push them apart along the row
        for k in range(top + 1, n):
            prev = pos[k - 1]
            need = sorted_radii[k - 1] + sorted_radii[k]
            if np.linalg.norm(pos[k] - prev) < need:
                pos[k, 0] = prev[0] + math.sqrt(max(need**2 - (pos[k, 1] - prev[1]) ** 2, 0.0))
    else:
        raise InputError(f"layout: unknown packing {layout!r} (rows, ring)")
    out = np.empty_like(pos)
    out[order] = pos
    return out - out.mean(axis=0)


def scaled_goal(base: np.ndarray, radii: np.ndarray, target: float, centre: np.ndarray) -> np.ndarray:
    """Scale ``base`` about its centroid until log10 beta equals ``target``."""
    def f(s: float) -> float:
        return log10_beta(s * base, radii) - target

    lo = 1.0 + 1e-12  # the base packing touches: log10 beta = -inf at s = 1
    while not math.isfinite(log10_beta(lo * base, radii)):
        lo = 1.0 + (lo - 1.0) * 10
        if lo >= 2.0:  # NaN at every scale: the packing is degenerate (coincident disks)
            raise InputError("goals: this packing of the radii gives no finite log10 beta at any scale; "
                             "give the goals as points instead")
    hi = 2.0
    while not f(hi) >= 0:  # NaN too: doubled until out of reach
        hi *= 2
        if hi > 1e6:
            raise InputError(f"log10 beta {target} is out of reach of this packing")
    key = _scale_key(base, radii, target, lo, hi)
    if key in KNOWN_SCALES:
        s = float.fromhex(KNOWN_SCALES[key])
    else:
        from scipy.optimize import brentq  # here, not at import: scipy.optimize costs ~0.3 s to load

        s = brentq(f, lo, hi, xtol=1e-14, rtol=1e-14, maxiter=200)
    return centre + s * base


def _scale_key(base: np.ndarray, radii: np.ndarray, target: float, lo: float, hi: float) -> str:
    h = hashlib.sha256(np.ascontiguousarray(base, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(radii, dtype=np.float64).tobytes())
    h.update(f"{float(target).hex()} {lo.hex()} {hi.hex()}".encode())
    return h.hexdigest()[:20]


# brentq's root for the paper study's six goals, keyed by everything it depends on: loading
# scipy.optimize for them cost 0.3 s, a fifth of every paper command's start. Any other input
# misses and is solved; tests/test_study.py checks that these are exactly brentq's roots.
KNOWN_SCALES: dict[str, str] = {
    "990311b4111bfcdee28b": "0x1.3aebadae3d0b3p+0",
    "449a60d298f3fbc52a53": "0x1.344e2c10d7ad9p+0",
    "8f2537a9a0e2d42fdca9": "0x1.2d79e1e803c55p+0",
    "98e95437fb19d184f9b3": "0x1.268867eb1f11cp+0",
    "491ab92242d5caaf1b39": "0x1.1f5cd87d7e2bbp+0",
    "64b0c332a6401e88f378": "0x1.18f5707bc2e53p+0",
}


def random_configuration(
    rng: np.random.Generator,
    radii: np.ndarray,
    box: np.ndarray,
    robot_start: np.ndarray,
    robot_radius: float,
    margin: float = 1.0,
    max_tries: int = 100_000,
) -> np.ndarray:
    """Uniform random non-overlapping placement of the parts (rejection sampling).

    Every gap (part-part, part-robot, part-wall) is at least ``margin``, so no run starts at
    contact.
    """
    n = len(radii)
    pos = np.zeros((n, 2))
    for i in range(n):
        for _ in range(max_tries):
            lo = box[[0, 2]] + radii[i] + margin
            hi = box[[1, 3]] - radii[i] - margin
            p = rng.uniform(lo, hi)
            if np.linalg.norm(p - robot_start) < robot_radius + radii[i] + margin:
                continue
            if all(np.linalg.norm(p - pos[j]) >= radii[i] + radii[j] + margin for j in range(i)):
                pos[i] = p
                break
        else:
            raise InputError("cannot place the parts without overlap: the workspace is too full")
    return pos
