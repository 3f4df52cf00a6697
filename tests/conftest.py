"""Shared fixtures: small random problems and tiny studies."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from pipeline.model.paper import random_configuration
from pipeline.model.problem import Problem

BOX = np.array([0.0, 40.0, 0.0, 40.0])

# A shell that starts the suite in the background without job control (`cmd &` in a script,
# `nohup`) makes it ignore SIGINT, and an ignored signal stays ignored through exec: every
# subprocess the Ctrl-C tests interrupt (studies, viewers, the rerun server) would ignore it
# and they would fail at their timeouts. Take Ctrl-C back; children then inherit the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


# A developer's running daemon (`disk-assembly daemon start`) must not run the suite's commands:
# they are the cold path under test. tests/test_daemon.py turns it back on for its own daemons.
os.environ["DISK_ASSEMBLY_DAEMON"] = "off"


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
