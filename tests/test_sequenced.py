"""The sequenced method (issue 10): safe on every step of random hard instances, and it
assembles what it should; new parameters leave the default runs alone."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.engine.sequencer import connected_peel_order, parking_spot
from pipeline.model.generator import generate_problem
from pipeline.model.params import Params
from pipeline.model.policies import POLICIES
from pipeline.solve import solve as simulate
from pipeline.trajectory import event_columns

from .safety import assert_safe

NEW = [name for name, pol in POLICIES.items() if pol.overrides.get("method") == "sequenced"]


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([8, 12, 16, 20]), fill=st.sampled_from([0.044, 0.10, 0.20]),
       layout=st.sampled_from(["compact", "scattered"]), policy=st.sampled_from(NEW))
def test_every_step_is_safe_on_hard_instances(warm, seed, n, fill, layout, policy):
    p = generate_problem(np.random.default_rng(seed), n, (2.5, 5.0), 0.35, fill=fill, layout=layout)
    params = Params.from_mapping({"policy": policy, "log_all": True, "switch_budget": 25, "max_steps": 40_000})
    res = simulate(p, params)
    assert res.trace.shape[0] >= 2
    assert_safe(p, res.trace)
    assert res.states.clearance.min() > 0
    assert res.termination in ("assembled", "fixed_point", "switch_budget", "step_budget")
    # events sit on logged steps, in order
    assert np.all(np.diff(event_columns(res.events)["step"]) >= 0)
    assert set(event_columns(res.events)["step"].astype(int)) <= set(res.states.step.astype(int))


def test_sequenced_assembles_a_sparse_instance(warm):
    p = generate_problem(np.random.default_rng(3), 8, (2.5, 5.0), 0.35, fill=0.044, layout="scattered")
    res = simulate(p, Params.from_mapping({"policy": "sequenced"}))
    assert res.success, res.message
    assert res.pi < 0.05


def test_peel_order_and_parking():
    p = generate_problem(np.random.default_rng(4), 12, (2.5, 5.0), 0.35, fill=0.10, layout="compact")
    order = connected_peel_order(p, 0.05, 0.02)
    assert sorted(order) == list(range(12))
    P, G, R = p.starts.copy(), p.goals, p.radii
    spot = parking_spot(0, P, G, R, p.robot_radius, p.box, np.ones(12, dtype=bool), [])
    assert spot is not None
    others = np.delete(np.arange(12), 0)
    assert (np.linalg.norm(P[others] - spot, axis=1) > R[others] + R[0]).all()


def test_new_parameters_default_off():
    d = Params()
    assert d.own_error is False and d.method == "reactive"


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([8, 12, 16, 20]), fill=st.sampled_from([0.044, 0.10, 0.20]),
       layout=st.sampled_from(["compact", "scattered"]))
def test_routed_every_step_is_safe(warm, seed, n, fill, layout):
    """The routed policy (goto and tow segments through roadmap waypoints) on random hard
    instances: every integration step logged and checked."""
    p = generate_problem(np.random.default_rng(seed), n, (2.5, 5.0), 0.35, fill=fill, layout=layout)
    params = Params.from_mapping({"policy": "routed", "log_all": True, "switch_budget": 3 * n,
                                  "max_steps": 60_000})
    res = simulate(p, params)
    assert_safe(p, res.trace)
    assert res.trace[:, -1].min() > 0
    assert set(np.unique(res.trace[:, 2]).astype(int)) <= {0, 1, 2, 3}  # goto/tow rows logged as mate/move
    assert set(res.events[:, 0].astype(int)) <= set(res.trace[:, 0].astype(int))


def test_routed_assembles_compact_instances(warm):
    for seed in (1, 2):
        p = generate_problem(np.random.default_rng(seed), 12, (2.5, 5.0), 0.35, fill=0.044, layout="compact")
        res = simulate(p, Params.from_mapping({"policy": "routed"}))
        assert res.success, (seed, res.message)


def test_roadmap_path_avoids_the_parts():
    from pipeline.engine.routes import Grid, shortcut, shortest_path

    box = np.array([0.0, 40.0, 0.0, 40.0])
    P = np.array([[20.0, 20.0], [20.0, 8.0]])
    R = np.array([6.0, 4.0])
    g = Grid(box, 0.5)
    clear = g.clearance(P, R, [], 3.0)
    free = clear >= 0.3
    a, b = g.cell(np.array([5.0, 20.0])), g.cell(np.array([35.0, 20.0]))
    path = shortest_path(g, free, np.ones(g.shape), a, b)
    assert path is not None and path[0] == a and path[-1] == b
    wps = shortcut(g, free, path, 15.0)
    assert all(np.linalg.norm(w - q) <= 15.0 + 1e-9 for w, q in zip(wps, wps[1:]))
    for w, q in zip(wps, wps[1:]):
        for t in np.linspace(0, 1, 50):
            x = w + t * (q - w)
            assert (np.hypot(*(P - x).T) - R - 3.0).min() > -g.res  # within a cell of free space
