"""Plain-NumPy definitions of the paper's navigation functions, in their printed (non-log) form.

These are the specification the compiled kernels in :mod:`pipeline.engine.kernels` are
tested against: ``log`` of each function here must equal the kernel's log-space value.
They form beta as a product, so keep the configurations small when calling them.

Symbols (Bozma & Koditschek 1995): b_i part centres, d_i goals, rho_i radii, r the robot,
rho_r its radius, c_ij = |b_i - b_j|^2 - (rho_i + rho_j)^2 a clearance factor.
"""

from __future__ import annotations

import numpy as np


def gamma(b: np.ndarray, d: np.ndarray) -> float:
    """Eq. 5: sum_m |b_m - d_m|^2."""
    return float(((b - d) ** 2).sum())


def beta(b: np.ndarray, rho: np.ndarray) -> float:
    """The obstacle function: the product over ordered pairs i != j of c_ij."""
    n = len(rho)
    out = 1.0
    for i in range(n):
        for j in range(n):
            if i != j:
                out *= ((b[i] - b[j]) ** 2).sum() - (rho[i] + rho[j]) ** 2
    return out


def phi(b: np.ndarray, d: np.ndarray, rho: np.ndarray, k1: float) -> float:
    """Next-part selection function phi = gamma^k1 / beta."""
    return gamma(b, d) ** k1 / beta(b, rho)


def wall_factor(x: np.ndarray, rad: float, box: np.ndarray) -> float:
    """Prod of the four distances to the walls (the barrier is -log of this)."""
    return float((x[0] - box[0] - rad) * (box[1] - x[0] - rad) * (x[1] - box[2] - rad) * (box[3] - x[1] - rad))


def phi_m(r: np.ndarray, m: int, b: np.ndarray, rho: np.ndarray, rho_r: float, k2: float,
          box: np.ndarray) -> float:
    """Mate-part function gamma_m^k2 / beta_r, with the workspace barrier (robot)."""
    gam_m = (((r - b[m]) ** 2).sum() - (rho_r + rho[m]) ** 2) ** 2
    beta_r = np.prod([((r - b[i]) ** 2).sum() - (rho_r + rho[i]) ** 2 for i in range(len(rho))])
    return gam_m**k2 / beta_r / wall_factor(r, rho_r, box)


def psi_m(r: np.ndarray, theta: float, c_g: float, m: int, b: np.ndarray, d: np.ndarray,
          rho: np.ndarray, rho_r: float, k3: float, box: np.ndarray, printed: bool = False) -> float:
    """Move-part function gamma^k3 / beta_m at the mated pose b_m = r + c_g (cos, sin) theta.

    Corrected (default): beta_m = prod_{i != m} c^pp_mi * (|r - b_i|^2 - rho_ri^2).
    Printed: beta_m = prod_{all i} c^pp_mi * ((r - b_i).(b_m - b_i) - rho_ri^2).
    Both with the workspace barrier for the robot and the carried part.
    """
    b = b.copy()
    b[m] = r + c_g * np.array([np.cos(theta), np.sin(theta)])
    bm = b[m]
    out = 1.0
    for i in range(len(rho)):
        if i == m and not printed:
            continue
        pp = ((bm - b[i]) ** 2).sum() - (rho[m] + rho[i]) ** 2
        if printed:
            rp = (r - b[i]) @ (bm - b[i]) - (rho_r + rho[i]) ** 2
        else:
            rp = ((r - b[i]) ** 2).sum() - (rho_r + rho[i]) ** 2
        out *= pp * rp
    walls = wall_factor(r, rho_r, box) * wall_factor(bm, rho[m], box)
    return gamma(b, d) ** k3 / out / walls
