"""The compiled navigation functions against their printed definitions and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.engine import kernels as K
from pipeline.engine import potentials as ref

from .conftest import BOX, random_problem

SEEDS = range(12)


def robot_pose(p, seed):
    """A robot position clear of every part (for mate-part) and a mated pose (for move-part)."""
    rng = np.random.default_rng(1000 + seed)
    while True:
        r = rng.uniform(BOX[[0, 2]] + p.robot_radius + 0.2, BOX[[1, 3]] - p.robot_radius - 0.2)
        gaps = np.hypot(*(p.starts - r).T) - p.radii - p.robot_radius
        if gaps.min() > 0.2:
            return r


def mated_pose(p, seed):
    """(r, theta, c_g, m) with the robot touching part m and clear of everything else."""
    rng = np.random.default_rng(2000 + seed)
    for _ in range(10_000):
        m = int(rng.integers(p.n_parts))
        th = rng.uniform(-math.pi, math.pi)
        cg = p.robot_radius + p.radii[m] + 0.01
        r = p.starts[m] - cg * np.array([math.cos(th), math.sin(th)])
        gaps = np.hypot(*(p.starts - r).T) - p.radii - p.robot_radius
        gaps[m] = 1.0
        walls = min(r[0] - BOX[0], BOX[1] - r[0], r[1] - BOX[2], BOX[3] - r[1]) - p.robot_radius
        if gaps.min() > 0.1 and walls > 0.1:
            return r, th, cg, m
    pytest.skip("no mated pose found")


@pytest.mark.parametrize("seed", SEEDS)
def test_selection_scores_match_finite_differences(seed):
    p = random_problem(seed)
    b, d, rho, k1 = p.starts.copy(), p.goals, p.radii, 3.0
    scores = np.zeros(p.n_parts)
    logphi = K.selection_scores(b, d, rho, k1, scores)
    assert logphi == pytest.approx(math.log(ref.phi(b, d, rho, k1)), rel=1e-10, abs=1e-9)
    eps = 1e-6
    for m in range(p.n_parts):
        g = np.zeros(2)
        for k in range(2):
            bp, bm = b.copy(), b.copy()
            bp[m, k] += eps
            bm[m, k] -= eps
            g[k] = (math.log(ref.phi(bp, d, rho, k1)) - math.log(ref.phi(bm, d, rho, k1))) / (2 * eps)
        assert scores[m] == pytest.approx(np.linalg.norm(g), rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("seed", SEEDS)
def test_mate_potential_value_and_gradient(seed):
    p = random_problem(seed)
    r = robot_pose(p, seed)
    m, k2 = seed % p.n_parts, 4.0
    grad = np.zeros(3)
    F = K.mate_potential(r[0], r[1], m, p.starts, p.radii, p.robot_radius, k2, BOX, grad)
    assert F == pytest.approx(math.log(ref.phi_m(r, m, p.starts, p.radii, p.robot_radius, k2, BOX)), abs=1e-9)
    eps = 1e-6
    g2 = np.zeros(3)
    for k in range(2):
        rp, rm = r.copy(), r.copy()
        rp[k] += eps
        rm[k] -= eps
        fp = K.mate_potential(rp[0], rp[1], m, p.starts, p.radii, p.robot_radius, k2, BOX, g2)
        fm = K.mate_potential(rm[0], rm[1], m, p.starts, p.radii, p.robot_radius, k2, BOX, g2)
        assert grad[k] == pytest.approx((fp - fm) / (2 * eps), rel=1e-5, abs=1e-6)
    # the gradient-only evaluation the integrator uses gives the same gradient
    g3 = np.zeros(3)
    assert K.mate_potential(r[0], r[1], m, p.starts, p.radii, p.robot_radius, k2, BOX, g3, False) == 0.0
    np.testing.assert_array_equal(g3[:2], grad[:2])


@pytest.mark.parametrize("printed", [False, True])
@pytest.mark.parametrize("seed", SEEDS)
def test_move_potential_value_and_gradient(seed, printed):
    p = random_problem(seed)
    r, th, cg, m = mated_pose(p, seed)
    k3 = 6.0
    args = (cg, m, p.starts, p.goals, p.radii, p.robot_radius, k3, BOX, printed)
    grad = np.zeros(3)
    F = K.move_potential(r[0], r[1], th, *args, grad)
    psi = ref.psi_m(r, th, cg, m, p.starts, p.goals, p.radii, p.robot_radius, k3, BOX, printed)
    # printed: the i = m factors are the constants (-4 rho_m^2)(-rho_rm^2) > 0, which the kernel
    # leaves out: log psi_ref = F - log(that constant)
    const = math.log(4 * p.radii[m] ** 2 * (p.robot_radius + p.radii[m]) ** 2) if printed else 0.0
    assert F == pytest.approx(math.log(abs(psi)) + const, abs=1e-8)
    sign = math.copysign(1.0, psi)

    def f(x, y, t):
        return K.move_potential(x, y, t, *args, np.zeros(3))

    eps = 1e-6
    dx = (f(r[0] + eps, r[1], th) - f(r[0] - eps, r[1], th)) / (2 * eps)
    dy = (f(r[0], r[1] + eps, th) - f(r[0], r[1] - eps, th)) / (2 * eps)
    dth = (f(r[0], r[1], th + eps) - f(r[0], r[1], th - eps)) / (2 * eps)
    # grad is sign(psi) * (dF/dr_x, dF/dr_y, dF/ds) in the metric (r, s = c_g theta)
    np.testing.assert_allclose(grad, sign * np.array([dx, dy, dth / cg]), rtol=1e-5, atol=1e-6)


def test_infeasible_points_are_infinite():
    p = random_problem(0)
    g = np.zeros(3)
    inside = p.starts[0]  # the robot's centre on a part's centre
    assert K.mate_potential(inside[0], inside[1], 1, p.starts, p.radii, p.robot_radius, 4.0, BOX, g) == math.inf
    assert K.mate_potential(-1.0, 5.0, 1, p.starts, p.radii, p.robot_radius, 4.0, BOX, g) == math.inf
    assert K.wall_barrier(0.5, 5.0, 1.0, BOX, True)[0] == math.inf


def test_clearance_matches_geometry():
    p = random_problem(3)
    r = robot_pose(p, 3)
    c = K.min_clearance(r[0], r[1], p.robot_radius, p.starts, p.radii, -1, BOX)
    bodies = np.vstack([p.starts, r])
    rad = np.r_[p.radii, p.robot_radius]
    gaps = [np.hypot(*(bodies[i] - bodies[j])) - rad[i] - rad[j]
            for i in range(len(rad)) for j in range(i + 1, len(rad))]
    walls = [min(x - BOX[0], BOX[1] - x, y - BOX[2], BOX[3] - y) - q for (x, y), q in zip(bodies, rad)]
    assert c == pytest.approx(min(gaps + walls), abs=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_point_potential_value_and_gradient(seed):
    """Goto (the robot driven to a point): k log|r - q|^2 - sum log c_i + walls, against its
    definition and finite differences."""
    p = random_problem(seed)
    r = robot_pose(p, seed)
    q = robot_pose(p, seed + 100)
    k = 3.0
    grad = np.zeros(3)
    F = K.point_potential(r[0], r[1], q[0], q[1], p.starts, p.radii, p.robot_radius, k, BOX, grad)
    c = np.hypot(*(p.starts - r).T) ** 2 - (p.radii + p.robot_radius) ** 2
    walls = [r[0] - BOX[0] - p.robot_radius, BOX[1] - r[0] - p.robot_radius,
             r[1] - BOX[2] - p.robot_radius, BOX[3] - r[1] - p.robot_radius]
    expect = k * math.log(float((r - q) @ (r - q))) - np.log(c).sum() - np.log(walls).sum()
    assert F == pytest.approx(expect, abs=1e-9)
    eps = 1e-6
    g2 = np.zeros(3)
    for j in range(2):
        rp, rm = r.copy(), r.copy()
        rp[j] += eps
        rm[j] -= eps
        fp = K.point_potential(rp[0], rp[1], q[0], q[1], p.starts, p.radii, p.robot_radius, k, BOX, g2)
        fm = K.point_potential(rm[0], rm[1], q[0], q[1], p.starts, p.radii, p.robot_radius, k, BOX, g2)
        assert grad[j] == pytest.approx((fp - fm) / (2 * eps), rel=1e-5, abs=1e-6)
    g3 = np.zeros(3)
    assert K.point_potential(r[0], r[1], q[0], q[1], p.starts, p.radii, p.robot_radius, k, BOX, g3, False) == 0.0
    np.testing.assert_array_equal(g3[:2], grad[:2])
    inside = p.starts[0]
    assert K.point_potential(inside[0], inside[1], q[0], q[1], p.starts, p.radii, p.robot_radius, k, BOX, g3) \
        == math.inf
