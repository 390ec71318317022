"""The fast backend's peers (``controllers.backends.peers``): forms, solutions, warm starts, safety net, registry.

Most tests run on the docking problem with a horizon of 6 knots
(``controller.N=6``), so that each generated peer compiles in a second or
two; the forms are checked on the full horizon. No timing assertions: speed
is what ``cosim.bench.dmpc`` measures.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from test_fast_backend import assert_kkt_point, next_round, random_case, run_closed_loop

from controllers.backends import BACKENDS, PEERS, check_backend, make_solver
from controllers.backends.newton_kkt.description import reduced_problem
from controllers.backends.peers import PeerSolver
from controllers.backends.peers.forms import condensed_form, stage_form
from controllers.backends.peers.solver import nlp_kkt_function
from controllers.errors import ControllerConfigError
from controllers.ocp import centralized_problem, local_problem
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario

SHORT = ["controller.N=6"]


@pytest.fixture(scope="module")
def short_problem():
    return build_problem(load_scenario("docking", SHORT, duration_s=1))


@pytest.fixture(scope="module")
def full_problem():
    return build_problem(load_scenario("docking", [], duration_s=1))


@pytest.mark.parametrize("name", ["v1", "v2"])
def test_both_forms_state_the_local_problem_at_any_point(full_problem, name):
    """Objective and rows of each form at a random point are the Nlp's at the same point, in the Nlp's layout."""
    nlp = local_problem(full_problem, name)
    problem = reduced_problem(nlp)
    rng = np.random.default_rng(0)
    p = rng.normal(0, 5, nlp.p.shape[0])
    f_nlp = ca.Function("f", [nlp.w, nlp.p], [nlp.f, nlp.g])
    # stage form: x = (x0, y), the initial state a variable fixed by its rows
    stage = stage_form(problem)
    x = rng.normal(0, 1, stage.nx)
    x[:6] = p[:6]
    w, _ = (np.asarray(v).ravel() for v in stage.nlp_solution(x, np.zeros(stage.ng), p))
    f_ref, g_ref = (np.asarray(v).ravel() for v in f_nlp(w, p))
    f_st, g_st = (np.asarray(v).ravel() for v in ca.Function("s", [stage.x, stage.p], [stage.f, stage.g])(x, p))
    assert f_st.item() == pytest.approx(f_ref.item(), rel=1e-12)
    mapped = stage.row_of >= 0
    np.testing.assert_allclose(g_st[mapped], stage.row_sign[mapped] * g_ref[stage.row_of[mapped]], atol=1e-12)
    np.testing.assert_allclose(g_st[~mapped], 0.0, atol=1e-15)  # x0 - p_x0
    assert sorted(stage.row_of[mapped].tolist()) == list(range(nlp.g.shape[0]))  # every Nlp row once
    # condensed form: the inputs only, the states simulated, so the dynamics rows vanish
    cond = condensed_form(problem)
    u = rng.normal(0, 1, cond.nx)
    w, _ = (np.asarray(v).ravel() for v in cond.nlp_solution(u, np.zeros(cond.ng), p))
    f_ref, g_ref = (np.asarray(v).ravel() for v in f_nlp(w, p))
    f_c, g_c = (np.asarray(v).ravel() for v in ca.Function("c", [cond.x, cond.p], [cond.f, cond.g])(u, p))
    assert f_c.item() == pytest.approx(f_ref.item(), rel=1e-12)
    np.testing.assert_allclose(g_ref[:problem.nd], 0.0, atol=1e-10)
    np.testing.assert_allclose(g_c, g_ref[cond.row_of], atol=1e-12)


def test_the_kkt_error_vanishes_at_the_reference_solution_only(short_problem):
    nlp = local_problem(short_problem, "v1")
    ipopt = make_solver(nlp, "ipopt")
    p, w0 = random_case(nlp, short_problem, "v1", np.random.default_rng(3))
    ref = ipopt.solve(p, w0)
    kkt = nlp_kkt_function(nlp)
    assert float(kkt(ref.w, ref.lam_g, p)) < 1e-7
    moved = ref.w.copy()
    moved[nlp.layout["X"][0]] += 1e-3  # off the dynamics
    assert float(kkt(moved, ref.lam_g, p)) > 1e-4
    assert float(kkt(ref.w, 2 * ref.lam_g, p)) > 1e-4  # off stationarity


@pytest.mark.parametrize("peer", sorted(PEERS))
@pytest.mark.parametrize("name", ["v1", "v2"])
def test_every_peer_returns_the_reference_optimum(short_problem, peer, name):
    """From a foreign warm start (IPOPT's previous round) and then from its own: the KKT point IPOPT finds."""
    nlp = local_problem(short_problem, name)
    ipopt = make_solver(nlp, "ipopt")
    solver = make_solver(nlp, peer)
    solver.ready()
    assert isinstance(solver, PeerSolver)
    for seed in range(3):
        p, prev, ref = next_round(nlp, ipopt, short_problem, name, np.random.default_rng(seed))
        res = solver.solve(p, prev.w, prev.lam_g)
        assert res.success and res.status == "Solve_Succeeded", (peer, res.status)
        assert_kkt_point(nlp, res, p, f"{peer} {name} seed {seed}")
        np.testing.assert_allclose(res.w, ref.w, atol=1e-6)
        again = solver.solve(p + 0.01, res.w, res.lam_g)  # own warm start: its multipliers carried over
        assert again.success
        assert_kkt_point(nlp, again, p + 0.01, f"{peer} {name} seed {seed}, own warm start")
    assert solver.fallbacks == 0


def test_own_warm_start_hands_the_solver_all_its_multipliers_and_a_foreign_one_the_rows(short_problem):
    nlp = local_problem(short_problem, "v1")
    ipopt = make_solver(nlp, "ipopt")
    solver = make_solver(nlp, "sqp_qrqp")
    p, prev, _ = next_round(nlp, ipopt, short_problem, "v1", np.random.default_rng(0))
    res = solver.solve(p, prev.w, prev.lam_g)
    form = solver.form
    duals = solver._last_duals.copy()
    solver.solve(p, res.w, res.lam_g)  # own: lam_x, lam_g and the initial-state rows of the last solve
    np.testing.assert_array_equal(solver._in_lam_x, duals[:form.nx])
    np.testing.assert_array_equal(solver._in_lam_g, duals[form.nx:])
    solver.solve(p, res.w, res.lam_g.copy())  # foreign: the rows' multipliers, signed; the rest zero
    expected = np.zeros(form.ng)
    form.dual_start(res.lam_g, expected)
    np.testing.assert_array_equal(solver._in_lam_g, expected)
    np.testing.assert_array_equal(solver._in_lam_x, 0.0)
    assert np.count_nonzero(expected) > 0 and np.all(expected[form.row_of < 0] == 0.0)


def test_the_real_time_peer_takes_one_sqp_iteration_in_intermediate_rounds_only(short_problem):
    nlp = local_problem(short_problem, "v2")
    ipopt = make_solver(nlp, "ipopt")
    rti = make_solver(nlp, "sqp_qrqp_rti")
    p, prev, ref = next_round(nlp, ipopt, short_problem, "v2", np.random.default_rng(1))
    first = rti.solve(p, prev.w, prev.lam_g, intermediate=True)  # foreign warm start: solved to tolerance
    assert first.status == "Solve_Succeeded" and rti.stats == {"full_solves": 1, "rti_steps": 0}
    near = p + np.concatenate([np.zeros(6), np.full(p.size - 6, 0.05)])
    step = rti.solve(near, first.w, first.lam_g, intermediate=True)
    assert step.status == "Real_Time_Iteration" and rti.stats["rti_steps"] == 1
    assert step.kkt_error is not None and step.kkt_error <= rti.rti_max_error
    last = rti.solve(near, step.w, step.lam_g, intermediate=False)  # the last round of a step: to tolerance
    assert last.status == "Solve_Succeeded" and rti.stats["full_solves"] == 2
    assert_kkt_point(nlp, last, near, "rti, last round")


def test_a_peer_that_does_not_reach_the_tolerance_hands_the_solve_to_ipopt(short_problem):
    nlp = local_problem(short_problem, "v1")
    ipopt = make_solver(nlp, "ipopt")
    spec = PEERS["sqp_qrqp"]
    one_iteration = PeerSolver(nlp, replace(spec, options={**spec.options, "max_iter": 1}), "one_iteration")
    p, w0 = random_case(nlp, short_problem, "v1", np.random.default_rng(5))  # a cold start: far from the optimum
    res = one_iteration.solve(p, w0)
    assert res.status.startswith("fallback_ipopt:") and res.success and one_iteration.fallbacks == 1
    np.testing.assert_allclose(res.w, ipopt.solve(p, w0).w, atol=1e-8)


def test_peers_are_backends_by_name_for_local_problems_only(short_problem):
    for peer in PEERS:
        check_backend(peer)
        assert peer in BACKENDS
    with pytest.raises(ControllerConfigError, match="fatrop solves the distributed local problem"):
        make_solver(centralized_problem(short_problem), "fatrop")


def test_a_missing_casadi_plugin_is_a_config_error(short_problem, monkeypatch):
    monkeypatch.setattr(ca, "has_nlpsol", lambda name: False)
    with pytest.raises(ControllerConfigError, match="needs CasADi's 'fatrop' plugin"):
        make_solver(local_problem(short_problem, "v2"), "fatrop")


@pytest.mark.slow
@pytest.mark.parametrize("peer", ["fatrop", "sqp_qrqp_rti"])
def test_a_peer_closes_the_loop_as_the_reference_does(fmu_paths, peer):
    """``controller.backend: <peer>`` in a scenario: the same closed loop as IPOPT's, to a micrometre."""
    ref, _ = run_closed_loop(fmu_paths, "ipopt", 1.0, SHORT)
    got, _ = run_closed_loop(fmu_paths, peer, 1.0, SHORT)  # (it asserts no failed solve)
    assert np.linalg.norm(got - ref, axis=2).max() < 1e-6
