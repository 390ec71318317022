"""The compiled per-round dual algebra against the numpy statement of (27), (28) and (24)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.dual_round import DualRound
from controllers.duals import los_linear_cost, update_consensus_dual, update_los_dual
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario


def reference(name, problem, cameras, edges, own, heard_data, lam, mu, update):
    """Algorithm 1 lines 4-5 in numpy: new duals and the next cost terms (the pre-compilation agent)."""
    mpc = problem.mpc
    own_eta, own_theta = own
    new_lam, new_mu = dict(lam), dict(mu)
    c_pos = np.zeros((mpc.N, 2))
    for cam in cameras:
        observing = cam.vehicle == name
        other = heard_data.get(cam.target if observing else cam.vehicle)
        if observing:
            observer, target = own_eta, (None if other is None else other[0])
        elif other is None:
            continue
        else:
            observer, target = other[0], own_eta
        if update and target is not None:
            new_lam[cam.name] = update_los_dual(lam[cam.name], mpc.kappa, observer[:, 2], observer[:, :2], target[:, :2],
                                                cam.phi_rad, cam.alpha_rad)
        sign = -1.0 if observing else 1.0
        c_pos += sign * los_linear_cost(new_lam[cam.name], observer[:, 2], cam.phi_rad, cam.alpha_rad)
    c_theta = np.zeros((mpc.N, 3))
    for edge in edges:
        i, j = edge
        other = heard_data.get(j if i == name else i)
        if update and other is not None:
            ti, tj = (own_theta, other[1]) if i == name else (other[1], own_theta)
            new_mu[edge] = update_consensus_dual(mu[edge], mpc.gamma, ti, tj)
        c_theta += new_mu[edge] if i == name else -new_mu[edge]
    return new_lam, new_mu, c_pos, c_theta


@pytest.mark.parametrize("name", ["v1", "v2"])
@pytest.mark.parametrize("heard, update", [(True, True), (False, True), (True, False)])
def test_compiled_dual_round_equals_the_numpy_reference(name, heard, update):
    problem = build_problem(load_scenario("docking"))
    mpc, N = problem.mpc, problem.mpc.N
    neighbours = problem.neighbours(name)
    cameras = tuple(c for c in problem.inter_vehicle_cameras() if name in (c.vehicle, c.target))
    edges = tuple(e for e in problem.edges if name in e)
    assert {c.vehicle == name for c in cameras} == {True, False}  # both roles are exercised
    rounds = DualRound(name, N, (mpc.kappa, mpc.gamma), neighbours, cameras, edges)
    rng = np.random.default_rng(7)
    own = (rng.normal(0, 2, (N, 3)), rng.normal(0, 2, (N, 3)))
    data = {j: (rng.normal(0, 2, (N, 3)), rng.normal(0, 2, (N, 3))) for j in neighbours}
    lam = {c.name: np.abs(rng.normal(0, 1, (N, 2))) for c in cameras}
    mu = {e: rng.normal(0, 1, (N, 3)) for e in edges}
    rounds.own_eta[...], rounds.own_theta[...] = own
    for j in neighbours:
        rounds.neighbour_eta[j][...], rounds.neighbour_theta[j][...] = data[j]
        rounds.heard[j][0] = 1.0 if heard else 0.0
    for k, v in lam.items():
        rounds.lam[k][...] = v
    for k, v in mu.items():
        rounds.mu[k][...] = v
    c_pos, c_theta = rounds(update=update)
    want_lam, want_mu, want_c_pos, want_c_theta = reference(name, problem, cameras, edges, own, data if heard else {},
                                                            lam, mu, update)
    for k in lam:
        np.testing.assert_allclose(rounds.lam[k], want_lam[k], rtol=1e-13, atol=1e-13)
    for k in mu:
        np.testing.assert_allclose(rounds.mu[k], want_mu[k], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(c_pos, want_c_pos, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(c_theta, want_c_theta, rtol=1e-13, atol=1e-13)
    if update and heard:  # the step really moved something
        assert any(not np.array_equal(rounds.lam[k], lam[k]) for k in lam)
        assert any(not np.array_equal(rounds.mu[k], mu[k]) for k in mu)


def test_agent_without_cameras_gets_its_consensus_price():
    """No camera on an agent's edges: c_pos is identically zero and c_theta must still come through."""
    problem = build_problem(load_scenario("docking"))
    mpc, N = problem.mpc, problem.mpc.N
    edges = (("v1", "v2"),)
    rounds = DualRound("v1", N, (mpc.kappa, mpc.gamma), ("v2",), (), edges)
    rng = np.random.default_rng(3)
    own = (rng.normal(0, 2, (N, 3)), rng.normal(0, 2, (N, 3)))
    data = {"v2": (rng.normal(0, 2, (N, 3)), rng.normal(0, 2, (N, 3)))}
    mu = {edges[0]: rng.normal(0, 1, (N, 3))}
    rounds.own_eta[...], rounds.own_theta[...] = own
    rounds.neighbour_eta["v2"][...], rounds.neighbour_theta["v2"][...] = data["v2"]
    rounds.heard["v2"][0] = 1.0
    rounds.mu[edges[0]][...] = mu[edges[0]]
    c_pos, c_theta = rounds(update=True)
    _, want_mu, _, want_c_theta = reference("v1", problem, (), edges, own, data, {}, mu, True)
    np.testing.assert_array_equal(c_pos, 0.0)
    np.testing.assert_allclose(rounds.mu[edges[0]], want_mu[edges[0]], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(c_theta, want_c_theta, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("scale", [0.5, 2.0, 6.4])
def test_a_scaled_step_is_the_step_of_scaled_kappa_and_gamma(scale):
    """The delay-tolerant negotiation's steps: kappa * s and gamma * s, the cost terms from the stepped duals."""
    problem = build_problem(load_scenario("docking"))
    mpc, N, name = problem.mpc, problem.mpc.N, "v2"
    neighbours = problem.neighbours(name)
    cameras = tuple(c for c in problem.inter_vehicle_cameras() if name in (c.vehicle, c.target))
    edges = tuple(e for e in problem.edges if name in e)
    scaled = DualRound(name, N, (mpc.kappa, mpc.gamma), neighbours, cameras, edges, scaled_steps=True)
    plain = DualRound(name, N, (mpc.kappa * scale, mpc.gamma * scale), neighbours, cameras, edges)
    rng = np.random.default_rng(11)
    own, theta = rng.normal(0, 2, (N, 6)), rng.normal(0, 2, (N, 3))
    data = {j: (rng.normal(0, 2, (N, 3)), rng.normal(0, 2, (N, 3))) for j in neighbours}
    lam = {c.name: np.abs(rng.normal(0, 1, (N, 2))) for c in cameras}
    mu = {e: rng.normal(0, 1, (N, 3)) for e in edges}
    for rounds in (scaled, plain):
        rounds.own_states[...], rounds.own_theta[...] = own, theta
        for j in neighbours:
            rounds.neighbour_eta[j][...], rounds.neighbour_theta[j][...] = data[j]
            rounds.heard[j][0] = 1.0
        for k, v in lam.items():
            rounds.lam[k][...] = v
        for k, v in mu.items():
            rounds.mu[k][...] = v
    c_scaled = [c.copy() for c in scaled(update=True, scales={j: scale for j in neighbours})]
    c_plain = plain(update=True)
    for k in lam:
        np.testing.assert_allclose(scaled.lam[k], plain.lam[k], rtol=1e-13, atol=1e-13)
    for k in mu:
        np.testing.assert_allclose(scaled.mu[k], plain.mu[k], rtol=1e-13, atol=1e-13)
    for a, b in zip(c_scaled, c_plain):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    assert any(not np.array_equal(scaled.lam[k], lam[k]) for k in lam)
    # a neighbour left out of the scales does not step
    before = {k: v.copy() for k, v in scaled.mu.items()}
    scaled(update=True, scales={})
    assert all(np.array_equal(before[k], scaled.mu[k]) for k in before)
