"""The DMPC pieces: LOS normals (13), dual updates (27)-(28), the agent, the baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.agent import DmpcAgent, NegotiationMessage
from controllers.centralized import CentralizedMpc
from controllers.duals import los_linear_cost, update_consensus_dual, update_los_dual
from controllers.los import bearing, cone_normals, constraint_matrices
from controllers.model import VehicleParameters, rk4_step
from controllers.ocp import local_problem, shift_knots
from controllers.problem import (
    Camera,
    DockingProblem,
    FixedObject,
    MpcSettings,
    Vehicle,
)

DEG = math.pi / 180


def paper_problem(**mpc) -> DockingProblem:
    """Table I geometry with the DESIGN section 2 camera mounts."""
    return DockingProblem(
        vehicles=(Vehicle("v1", (4, 3, -0.2, 0, 0, 0)), Vehicle("v2", (1, -2, -0.58, 0, 0, 0))),
        edges=(("v1", "v2"),),
        cameras=(
            Camera("v1.A", "v1", 0.0, 25 * DEG, "O_A"),
            Camera("v1.B", "v1", -90 * DEG, 25 * DEG, "v2"),
            Camera("v2.A", "v2", 90 * DEG, 25 * DEG, "v1"),
        ),
        objects=(FixedObject("O_A", (6.1, 3.0), {"v1": 3.0}),),
        mpc=MpcSettings(**mpc),
    )


# -- (13): normals -----------------------------------------------------------------


def test_normals_hand_computed_heading_zero():
    n_plus, n_minus = cone_normals(0.0, 0.0, 25 * DEG)
    s, c = math.sin(25 * DEG), math.cos(25 * DEG)
    np.testing.assert_allclose(n_plus, [-s, c], atol=1e-15)
    np.testing.assert_allclose(n_minus, [-s, -c], atol=1e-15)


def test_normals_hand_computed_rotated_camera():
    # Heading 90 deg (facing East), camera at -90 deg: the camera looks North.
    n_plus, n_minus = cone_normals(90 * DEG, -90 * DEG, 30 * DEG)
    np.testing.assert_allclose(n_plus, [-0.5, math.sqrt(3) / 2], atol=1e-15)
    np.testing.assert_allclose(n_minus, [-0.5, -math.sqrt(3) / 2], atol=1e-15)


@pytest.mark.parametrize("offset_deg, inside", [(0, True), (24, True), (-24, True), (26, False), (-26, False), (180, False)])
def test_cone_membership_matches_bearing(offset_deg, inside):
    heading, phi, alpha = 0.4, -90 * DEG, 25 * DEG
    direction = heading + phi + offset_deg * DEG
    e = np.array([math.cos(direction), math.sin(direction)]) * 2.5
    A = constraint_matrices(np.array([heading]), phi, alpha)[0]
    assert bool(np.all(A @ e <= 0)) is inside
    b = bearing(np.array([0.0, 0.0, heading]), e, phi)
    assert math.isclose(abs(b), abs(math.radians(offset_deg)) if offset_deg != 180 else math.pi, abs_tol=1e-12)


def test_initial_bearings_match_design_section_2():
    p = paper_problem()
    x1, x2 = p.initial_state("v1"), p.initial_state("v2")
    assert math.degrees(bearing(x1[:3], np.array([6.1, 3.0]), 0.0)) == pytest.approx(11.46, abs=0.05)
    # Vehicle 2 is 109.4 deg to port of vehicle 1's bow: 19.4 deg off camera B's axis.
    assert math.degrees(bearing(x1[:3], x2[:2], 0.0)) == pytest.approx(-109.4, abs=0.2)
    assert math.degrees(bearing(x1[:3], x2[:2], -90 * DEG)) == pytest.approx(-19.4, abs=0.2)
    assert math.degrees(bearing(x2[:3], x1[:2], 90 * DEG)) == pytest.approx(2.3, abs=0.2)


# -- (27), (28): dual updates -----------------------------------------------------


def test_violated_los_constraint_raises_its_lambda():
    K = 4
    lam = np.zeros((K, 2))
    headings = np.zeros(K)
    observer = np.zeros((K, 2))
    target = np.tile([1.0, 1.0], (K, 1))  # 45 deg to starboard: outside a 25 deg cone on the + side
    new = update_los_dual(lam, 30.0, headings, observer, target, 0.0, 25 * DEG)
    assert np.all(new[:, 0] > 0)  # n+ side violated
    assert np.all(new[:, 1] == 0)  # n- side satisfied: projected to zero


def test_satisfied_los_constraint_shrinks_lambda_to_zero():
    K = 3
    lam = np.full((K, 2), 0.5)
    target = np.tile([2.0, 0.0], (K, 1))  # dead ahead
    new = update_los_dual(lam, 30.0, np.zeros(K), np.zeros((K, 2)), target, 0.0, 25 * DEG)
    assert np.all(new < lam)
    assert np.all(new >= 0)


def test_consensus_mismatch_moves_mu_and_pulls_theta():
    mu = np.zeros((2, 3))
    theta_i = np.array([[1.0, 0.0, 0.0]] * 2)
    theta_j = np.zeros((2, 3))
    new = update_consensus_dual(mu, 2.0, theta_i, theta_j)
    np.testing.assert_allclose(new[:, 0], 2.0)
    np.testing.assert_allclose(new[:, 1:], 0.0)
    # A positive price on theta_i (predecessor's cost gets +mu^T theta_i) lowers theta_i.
    p = paper_problem(N=5)
    agent = DmpcAgent(p, "v1")  # v1 -> v2 is an edge; with v2 unheard only the price acts
    agent.begin_step(0, p.initial_state("v1"))
    base = agent.solve_round(0).theta
    agent.mu = {("v1", "v2"): np.tile([5.0, 0.0, 0.0], (5, 1))}
    priced = agent.solve_round(1).theta
    assert np.all(priced[:, 0] < base[:, 0] - 0.1)
    with pytest.raises(KeyError, match="mu of edge .*not on this agent"):
        agent.mu = {("v2", "v3"): np.zeros((5, 3))}


def test_los_dual_term_sign_pushes_observer_and_target_apart_from_violation():
    # lambda^T A for a violated + side: the target's cost gets +c.p (moving along -c lowers it).
    lam = np.array([[1.0, 0.0]])
    c = los_linear_cost(lam, np.zeros(1), 0.0, 25 * DEG)
    n_plus, _ = cone_normals(0.0, 0.0, 25 * DEG)
    np.testing.assert_allclose(c[0], n_plus)


def test_dual_decomposition_toy_converges_to_consensus():
    # min (x1 - 3)^2 + (x2 + 1)^2  s.t.  x1 = x2, by the subgradient step (28).
    mu = np.zeros((1, 1))
    for _ in range(200):
        x1 = 3.0 - mu[0, 0] / 2
        x2 = -1.0 + mu[0, 0] / 2
        mu = update_consensus_dual(mu, 0.5, np.array([[x1]]), np.array([[x2]]))
    assert x1 == pytest.approx(1.0, abs=1e-9) and x2 == pytest.approx(1.0, abs=1e-9)


# -- the agent ----------------------------------------------------------------------


def negotiate(agents: dict[str, DmpcAgent], steps: int, L: int, plant) -> list[dict[str, np.ndarray]]:
    """Algorithm 1 over an ideal in-memory exchange, the RK4 model as plant; the states per step."""
    x = {n: a._x0.copy() for n, a in agents.items()}
    history = [x]
    for s in range(steps):
        for n, a in agents.items():
            a.begin_step(s, x[n])
        for r in range(L):
            msgs = [a.solve_round(r) for a in agents.values()]
            for m in msgs:
                for a in agents.values():
                    a.receive(m)
            for a in agents.values():
                a.update_duals()
        x = {n: np.asarray(plant(x[n], a.control())).ravel() for n, a in agents.items()}
        history.append(x)
    return history


def test_two_agent_consensus_without_cameras_converges():
    p = DockingProblem(
        vehicles=(Vehicle("a", (0, 0, 0, 0, 0, 0)), Vehicle("b", (2, 1, 0.2, 0, 0, 0))),
        edges=(("a", "b"),),
        mpc=MpcSettings(N=20, L=10, R=(0.1, 0.1, 0.1)),
    )
    agents = {n: DmpcAgent(p, n) for n in p.names}
    plant = rk4_step(VehicleParameters(), p.mpc.dt)
    history = negotiate(agents, 60, p.mpc.L, plant)
    gap = np.array([np.linalg.norm(x["a"][:2] - x["b"][:2]) for x in history])
    assert np.all(np.diff(gap[5:]) < 0)  # closes steadily once the prices have built up
    assert gap[-1] < 0.8 * gap[0]  # 3 s simulated: about a quarter of the gap
    assert all(a.counters.fallbacks == 0 for a in agents.values())
    mismatch = np.abs(agents["a"].consensus - agents["b"].consensus).max()
    assert mismatch < 0.2
    # Both ends of the edge hold the same dual (ideal exchange).
    np.testing.assert_allclose(agents["a"].mu[("a", "b")], agents["b"].mu[("a", "b")], atol=1e-12)


def test_agent_ignores_older_and_foreign_messages():
    p = paper_problem(N=3)
    agent = DmpcAgent(p, "v1")
    new = NegotiationMessage("v2", 2, 3, np.zeros((3, 3)), np.zeros((3, 3)))
    old = NegotiationMessage("v2", 2, 1, np.ones((3, 3)), np.ones((3, 3)))
    agent.receive(new)
    agent.receive(old)
    agent.receive(NegotiationMessage("v9", 5, 0, np.ones((3, 3)), np.ones((3, 3))))
    assert agent.inbox["v2"] is new and "v9" not in agent.inbox


def test_stale_round_counted_and_neighbour_data_shifted():
    msg = NegotiationMessage("v2", 4, 14, np.arange(9.0).reshape(3, 3), np.zeros((3, 3)))
    eta, _ = msg.aligned(5)
    np.testing.assert_array_equal(eta, shift_knots(msg.eta, 1))
    np.testing.assert_array_equal(eta[-1], msg.eta[-1])
    p = paper_problem(N=3)
    agent = DmpcAgent(p, "v1")
    agent.begin_step(5, p.initial_state("v1"))
    agent.solve_round(0)
    agent.receive(msg)
    assert agent.update_duals() == 1
    assert agent.counters.stale_rounds == 1


def test_solver_failure_falls_back_to_shifted_plan_and_is_counted():
    # v1 starts 4 m from O_A with d_max 3 m: the hard constraint (29) cannot be met within N steps.
    p = paper_problem(N=5)
    bad = DockingProblem(
        vehicles=(Vehicle("v1", (10.0, 3.0, 3.0, 0, 0, 0)), p.vehicles[1]),
        edges=p.edges, cameras=p.cameras, objects=p.objects, mpc=p.mpc,
    )
    agent = DmpcAgent(bad, "v1")
    agent.begin_step(0, bad.initial_state("v1"))
    msg = agent.solve_round(0)
    assert agent.counters.fallbacks == 1
    assert np.all(np.isfinite(agent.control()))
    assert msg.eta.shape == (5, 3)


def test_local_problem_layout_and_hard_object_constraints():
    p = paper_problem(N=4)
    nlp = local_problem(p, "v1")
    assert nlp.unpack(np.arange(nlp.w.shape[0]), "U").shape == (4, 3)
    assert nlp.unpack(np.arange(nlp.w.shape[0]), "Theta").shape == (4, 3)
    # 4 knots x (6 dynamics + 1 distance + 2 cone rows).
    assert nlp.g.shape[0] == 4 * (6 + 1 + 2)
    v2 = local_problem(p, "v2")
    assert v2.g.shape[0] == 4 * 6  # no object constraints on vehicle 2


def test_centralized_first_move_reduces_laplacian_cost_direction():
    p = paper_problem(N=10, R=(0.1, 0.1, 0.1))
    mpc = CentralizedMpc(p)
    states = {n: p.initial_state(n) for n in p.names}
    taus = mpc.control(0, states)
    assert mpc.counters.fallbacks == 0
    # Vehicle 2 is south-west of vehicle 1: it is pushed north (towards v1), within bounds.
    gap = states["v1"][:2] - states["v2"][:2]
    psi = states["v2"][2]
    force_ne = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]) @ taus["v2"][:2]
    assert force_ne @ gap > 0
    for tau in taus.values():
        assert np.all(np.abs(tau) <= np.array([5, 5, 1.5]) + 1e-6)
