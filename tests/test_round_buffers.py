"""The agent's and the fast backend's per-round buffers: what they hold after a round, not copies of it.

A round moves the own plan into the dual round's input in one copy, reads the
inputs of the last solution only when asked for them, and keeps the
continuation's origin parameters in the sensitivity step's own buffer: these
tests check that each of them still holds what the copies held.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.agent import DmpcAgent
from controllers.backends.newton_kkt import NewtonKktSolver
from controllers.ocp import local_problem, shift_knots
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario


@pytest.fixture(scope="module")
def problem():
    return build_problem(load_scenario("docking", [], duration_s=2))


def _case(nlp, problem, rng):
    """A local problem's parameters and a cold warm start for v1 (random prices, as in ``test_fast_backend``)."""
    N = problem.mpc.N
    x0 = problem.initial_state("v1") + np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.02, 3)])
    p = nlp.pack({"x0": x0, "c_pos": rng.normal(0, 20, (N, 2)), "c_theta": rng.normal(0, 20, (N, 3))}, params=True)
    w0 = nlp.pack({"U": np.zeros((N, 3)), "X": np.tile(x0, (N, 1)), "Theta": np.tile(x0[:3], (N, 1))})
    return p, w0


def test_a_continuation_after_a_sensitivity_step_starts_from_that_steps_parameters(problem):
    """A Newton round, a sensitivity round, then a jump Newton misses: the continuation starts at the second round's p.

    The caller writes every round's parameters into one vector (as the agent
    does); the solver must not hold on to that vector, and the origin it keeps
    (the sensitivity step's p_prev, no copy) must be the sensitivity round's
    parameters. The same rounds from fresh vectors give the same solves, to the bit.
    """
    nlp = local_problem(problem, "v1")
    shared, fresh = (NewtonKktSolver(nlp, rti=True, sensitivity=True, line_search=False) for _ in range(2))
    followed = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        p0, w0 = _case(nlp, problem, rng)
        p1 = p0.copy()
        p1[6:] += rng.normal(0, 0.002, p0.size - 6)
        p2 = p1.copy()
        p2[6:] += rng.normal(0, 60.0, p0.size - 6)
        vector = p0.copy()
        first = shared.solve(vector, w0, None, True)
        vector[:] = p1
        second = shared.solve(vector, first.w, first.lam_g, True)
        if second.status != "Sensitivity_Step":
            continue
        np.testing.assert_array_equal(shared._origin_p_held, p1)
        continuations = shared.stats["continuations"]
        vector[:] = p2
        third = shared.solve(vector, second.w, second.lam_g)
        followed += shared.stats["continuations"] > continuations
        a = fresh.solve(p0.copy(), w0, None, True)
        b = fresh.solve(p1.copy(), a.w, a.lam_g, True)
        c = fresh.solve(p2.copy(), b.w, b.lam_g)
        assert b.status == second.status and c.status == third.status
        np.testing.assert_array_equal(c.w, third.w)
    assert followed >= 1, "no seed took the continuation after a sensitivity step"


def test_the_dual_round_sees_the_agents_plan_and_control_is_its_first_input(problem):
    """After a round the dual round's own inputs are the agent's plan; control() the first input of the last solve."""
    agent = DmpcAgent(problem, "v1", backend="fast")
    nlp = agent.nlp
    su = nlp.layout["U"][0]
    x = problem.initial_state("v1")
    for step in range(3):
        agent.begin_step(step, x)
        for r in range(problem.mpc.L):
            agent.solve_round(r)
            agent.update_duals()
            d = agent._duals
            np.testing.assert_array_equal(d.own_states, agent.predicted_states)
            np.testing.assert_array_equal(d.own_theta, agent.consensus)
        u_planned = agent._w0[su].reshape(-1, 3)
        np.testing.assert_array_equal(agent.control(), u_planned[0])
        x = agent.predicted_states[0]
    # A new step shifts the planned inputs: the first input is the second of the last plan.
    agent.begin_step(3, x)
    np.testing.assert_array_equal(agent.control(), shift_knots(u_planned, 1)[0])


def test_the_scaling_table_counts_the_positive_los_multipliers_of_each_camera_once(built_fmus):
    """Active camera constraints: the observer's positive LOS multipliers (knots x cone sides), the target's copy not again."""
    from cosim.bench.dmpc import SteppedLoop, active_camera_constraints, bench_scaling, scaling_config
    from cosim.config.scenario import validate_scenario
    from cosim.plant.shipped import locate_fmus

    data = scaling_config(3, "line", cameras=True)
    data["controller"] = dict(data["controller"], backend="fast")
    data["duration_s"] = 2 * float(data["controller"]["dt"])
    cfg = validate_scenario(data, "<scaling test>")
    loop = SteppedLoop(cfg, locate_fmus(cfg.plant.fmi_version), "")
    try:
        loop.advance(1)
        agents = loop.loop.controller.agents
        observers = {c.name: a for a in agents.values() for c in a.cameras if c.vehicle == a.name}
        assert len(observers) == 2  # v1 looks at v2, v2 at v3
        for k, (cam, agent) in enumerate(sorted(observers.items())):
            lam = np.zeros_like(agent.lam[cam])
            lam[: 3 + k, 0] = 0.5  # 3 and 4 active knots on the n+ side
            lam[0, 1] = 1e-9
            agent.lam = {cam: lam}
        for agent in agents.values():  # the targets' copies: not counted
            for c in agent.cameras:
                if c.vehicle != agent.name:
                    agent.lam = {c.name: np.ones_like(agent.lam[c.name])}
        assert active_camera_constraints(loop) == (3 + 1) + (4 + 1)
    finally:
        loop.close()
    rows = bench_scaling(ns=(2,), topologies=("line",), steps=2)["line"]["rows"]
    assert rows[0]["cameras"] == 1 and rows[0]["active_camera_constraints_max"] >= 0
    assert rows[0]["active_camera_constraints_per_step"] <= 2 * 2 * data["controller"]["N"]
