"""Shared fixtures: small random problems and tiny studies."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model.paper import random_configuration
from pipeline.model.problem import Problem

BOX = np.array([0.0, 40.0, 0.0, 40.0])


def random_problem(seed: int, n: int = 4, box: np.ndarray = BOX, rho_r: float = 2.0) -> Problem:
    """A random feasible problem: radii 1-3, starts and goals non-overlapping."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(1.0, 3.0, n)
    r0 = np.array([box[0] + rho_r + 0.5, box[3] - rho_r - 0.5])
    starts = random_configuration(rng, radii, box, r0, rho_r, margin=0.3)
    goals = random_configuration(rng, radii, box, r0, rho_r, margin=0.3)
    return Problem(box, rho_r, r0, radii, starts, goals, name=f"random-{seed}")


@pytest.fixture(scope="session")
def warm():
    """Compile the kernels once per session."""
    from pipeline.run.runner import warm_up

    warm_up()
