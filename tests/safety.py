"""An independent check of the safety property on logged states (NumPy, not the kernels)."""

from __future__ import annotations

import numpy as np

from pipeline.engine.kernels import MODE_MOVE
from pipeline.trajectory import Trace


def safety_margins(problem, trace: np.ndarray) -> dict[str, float]:
    """Smallest part-part gap, robot-part gap (mated part excluded while towing) and wall gap
    over every row of ``trace``; all must be positive."""
    n = problem.n_parts
    rho, rr, box = problem.radii, problem.robot_radius, problem.box
    tr = Trace(trace)
    robot, parts = tr.robot, tr.parts
    mode, active = tr.mode.astype(int), tr.active.astype(int)
    pp = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            pp = min(pp, float((np.linalg.norm(parts[:, i] - parts[:, j], axis=1) - rho[i] - rho[j]).min()))
    gaps = np.linalg.norm(parts - robot[:, None, :], axis=2) - rho[None, :] - rr
    mated = mode == MODE_MOVE
    gaps[np.flatnonzero(mated), active[mated]] = np.inf
    rp = float(gaps.min())
    walls = min(
        float((robot[:, 0] - box[0] - rr).min()), float((box[1] - robot[:, 0] - rr).min()),
        float((robot[:, 1] - box[2] - rr).min()), float((box[3] - robot[:, 1] - rr).min()),
        float((parts[..., 0] - box[0] - rho).min()), float((box[1] - parts[..., 0] - rho).min()),
        float((parts[..., 1] - box[2] - rho).min()), float((box[3] - parts[..., 1] - rho).min()),
    )
    return {"part_part": pp, "robot_part": rp, "walls": walls}


def assert_safe(problem, trace: np.ndarray) -> None:
    m = safety_margins(problem, trace)
    assert min(m.values()) > 0, f"safety violated: {m}"
