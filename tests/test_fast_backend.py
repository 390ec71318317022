"""The fast DMPC backends (``newton_kkt``; ``newton_rti``; ``newton_sens``, alias ``fast``) against the IPOPT reference.

* the same KKT conditions at the returned point (stationarity of the Lagrangian
  from CasADi derivatives, primal feasibility, complementarity, multiplier signs);
* the same first control move on random duals and warm starts, for v1 (with the
  hard object constraints, also when they are active) and v2;
* the same short closed loop on the FMU plant, to 1 cm.

No timing assertions: speed is what ``cosim.bench.dmpc`` measures.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from controllers.backends import BACKENDS, SAFETY_NET, make_solver
from controllers.backends.newton_kkt import NewtonKktSolver
from controllers.errors import ControllerConfigError
from controllers.ocp import local_problem
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario
from cosim.loop.session import scenario_loop
from cosim.plant.local import open_local_plant
from cosim.results.metrics import positions

FAST = "fast"


@pytest.fixture(scope="module")
def problem():
    return build_problem(load_scenario("docking", [], duration_s=2))


@pytest.fixture(scope="module")
def solvers(problem):
    out = {}
    for name in ("v1", "v2"):
        nlp = local_problem(problem, name)
        out[name] = (nlp, make_solver(nlp, "ipopt"), make_solver(nlp, FAST))
    return out


def kkt_residuals(nlp, w: np.ndarray, lam_g: np.ndarray, p: np.ndarray) -> dict[str, float]:
    """KKT residuals of ``min f s.t. lbg <= g <= ubg, lbw <= w <= ubw`` at (w, lam_g).

    The bound multipliers are the ones stationarity implies,
    ``lam_x = -(grad f + J^T lam_g)``; they must vanish off the bounds and have
    the sign of the bound they sit on. Multipliers of g: >= 0 at an upper
    bound, <= 0 at a lower bound, 0 where the row is strictly inside.
    """
    fun = ca.Function("kkt", [nlp.w, nlp.p], [nlp.g, ca.gradient(nlp.f, nlp.w), ca.jacobian(nlp.g, nlp.w)])
    g, grad, J = (np.asarray(v) for v in fun(w, p))
    g, grad = g.ravel(), grad.ravel()
    lam_x = -(grad + J.T @ lam_g)
    eq = nlp.lbg == nlp.ubg
    big = 1e300  # finite stand-in for "no bound" so that 0 * slack stays 0
    slack_up_w = np.where(np.isfinite(nlp.ubw), nlp.ubw - w, np.inf)
    slack_lo_w = np.where(np.isfinite(nlp.lbw), w - nlp.lbw, np.inf)
    slack_up_g = np.where(np.isfinite(nlp.ubg), nlp.ubg - g, big)
    slack_lo_g = np.where(np.isfinite(nlp.lbg), g - nlp.lbg, big)
    scale = max(1.0, float(np.mean(np.abs(lam_g))) / 100.0)
    return {
        # stationarity: lam_x only where a bound is (nearly) reached, with its sign
        "stationarity": float(np.max(np.maximum(np.minimum(np.maximum(lam_x, 0), slack_up_w),
                                                np.minimum(np.maximum(-lam_x, 0), slack_lo_w)))) / scale,
        "primal_g": float(np.max(np.maximum(np.maximum(nlp.lbg - g, g - nlp.ubg), 0.0))),
        "primal_w": float(np.max(np.maximum(np.maximum(nlp.lbw - w, w - nlp.ubw), 0.0))),
        # |lambda * slack| on each side (an interior point leaves ~mu there, an active-set method 0)
        "complementarity": float(np.max(np.where(eq, 0.0, np.maximum(np.where(np.isfinite(nlp.ubg), np.maximum(lam_g, 0) * slack_up_g, 0.0),
                                                                       np.where(np.isfinite(nlp.lbg), np.maximum(-lam_g, 0) * slack_lo_g, 0.0))), initial=0.0)),
        "dual_sign": float(np.max(np.where(eq, 0.0, np.maximum(np.where(np.isfinite(nlp.ubg), 0.0, np.maximum(lam_g, 0)),
                                                                 np.where(np.isfinite(nlp.lbg), 0.0, np.maximum(-lam_g, 0)))), initial=0.0)),
    }


def random_case(nlp, problem, name: str, rng: np.random.Generator, push: float = 0.0, push_psi: float = 0.0):
    N = problem.mpc.N
    x0 = problem.initial_state(name) + np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.02, 3)])
    c_pos = rng.normal(0, 20, (N, 2))
    c_pos[:, 0] += push
    c_theta = rng.normal(0, 20, (N, 3))
    c_theta[:, 2] += push_psi  # a price on the heading turns v1 until its camera cone on O_A binds
    p = nlp.pack({"x0": x0, "c_pos": c_pos, "c_theta": c_theta}, params=True)
    w0 = nlp.pack({"U": np.zeros((N, 3)), "X": np.tile(x0, (N, 1)), "Theta": np.tile(x0[:3], (N, 1))})
    return p, w0


def next_round(nlp, ipopt, problem, name: str, rng: np.random.Generator, push: float = 0.0, push_psi: float = 0.0,
               sigma: float = 2.0):
    """A negotiation round's problem: the duals moved (by ``sigma`` on every dual term) from a solved round,
    whose solution is the warm start.

    Returns ``(p, prev, ref)``: the new parameters, IPOPT's solution of the previous round
    and IPOPT's solution of the new one from there.
    """
    p_prev, w0 = random_case(nlp, problem, name, rng, push, push_psi)
    prev = ipopt.solve(p_prev, w0, None)
    p = p_prev.copy()
    p[6:] += rng.normal(0, sigma, p.size - 6)
    return p, prev, ipopt.solve(p, prev.w, prev.lam_g)


def assert_kkt_point(nlp, result, p: np.ndarray, label: str) -> None:
    """``result`` satisfies the KKT conditions of the local problem at ``p`` (the tolerances of every backend test)."""
    kkt = kkt_residuals(nlp, result.w, result.lam_g, p)
    assert kkt["stationarity"] < 1e-6, (label, kkt)
    assert kkt["primal_g"] < 1e-7 and kkt["primal_w"] < 1e-7, (label, kkt)
    assert kkt["complementarity"] < 1e-8 and kkt["dual_sign"] < 1e-9, (label, kkt)


def test_fast_alias_picks_newton_sens_for_local_problems_and_ipopt_for_the_centralized_one():
    from controllers.backends.ipopt import IpoptSolver
    from controllers.ocp import centralized_problem

    cfg = load_scenario("docking")  # the shapes the other tests compile (cached)
    problem = build_problem(cfg)
    assert isinstance(make_solver(local_problem(problem, "v2"), FAST), NewtonKktSolver)
    assert isinstance(make_solver(centralized_problem(problem), FAST), IpoptSolver)
    assert {"newton_kkt", "newton_rti", "newton_sens"} <= BACKENDS.keys()
    fast = make_solver(local_problem(problem, "v2"), FAST)
    assert fast.rti and fast.sensitivity and not make_solver(local_problem(problem, "v2"), "newton_kkt").rti
    assert not make_solver(local_problem(problem, "v2"), "newton_rti").sensitivity
    with pytest.raises(ControllerConfigError, match="controller.backend: newton_kkt"):
        make_solver(centralized_problem(problem), "newton_kkt")


@pytest.mark.parametrize("name, push, push_psi, seed", [
    ("v1", 0.0, 0.0, 1), ("v1", -60.0, 0.0, 0), ("v1", 0.0, 40.0, 5), ("v1", 0.0, 20.0, 6), ("v2", 0.0, 0.0, 3), ("v2", 30.0, 20.0, 4),
])
def test_same_kkt_point_and_first_move_as_ipopt(solvers, problem, name, push, push_psi, seed):
    nlp, ipopt, fast = solvers[name]
    rng = np.random.default_rng(seed)
    active_obj = 0
    for _ in range(3):
        p, prev, ref = next_round(nlp, ipopt, problem, name, rng, push, push_psi)
        assert prev.success and ref.success
        active_obj += int(np.sum(np.abs(ref.lam_g[6 * problem.mpc.N:]) > 1e-6))
        res = fast.solve(p, prev.w, prev.lam_g)
        assert res.success and res.status == "Solve_Succeeded", res.status  # the Newton path, not the IPOPT fallback
        for label, r in (("ipopt", ref), ("fast", res)):
            assert_kkt_point(nlp, r, p, label)
        u0_ref, u0 = nlp.unpack(ref.w, "U")[0], nlp.unpack(res.w, "U")[0]
        np.testing.assert_allclose(u0, u0_ref, atol=1e-6, rtol=0)
        np.testing.assert_allclose(res.w, ref.w, atol=1e-5, rtol=0)
        np.testing.assert_allclose(res.objective, ref.objective, rtol=1e-8, atol=1e-8)
        # Its own solution as the next warm start (the round-to-round case) converges at once.
        again = fast.solve(p, res.w, res.lam_g)
        assert again.status == "Solve_Succeeded" and again.iterations <= 2
        np.testing.assert_allclose(again.w, res.w, atol=1e-9, rtol=0)
    if name == "v1" and push_psi:
        assert active_obj > 0, "the pushed v1 cases must make the object constraints active"


def run_closed_loop(fmu_paths, backend: str, duration_s: float, overrides=()) -> tuple[np.ndarray, dict]:
    """`docking` on the FMI 2.0 plant: the vehicles' positions (T, n, 2) and the loop's counters.

    The run must end without an FMU error and without a solver fallback.
    """

    cfg = load_scenario("docking", [f"controller.backend={backend}", *overrides], duration_s=duration_s)
    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        outcome = loop.run(cfg.control_steps())
    assert outcome.error is None
    assert loop.controller.counters()["solver_fallbacks"] == 0
    return positions(loop.recorder.arrays(), loop.controller.problem.names), loop.controller.counters()


@pytest.mark.parametrize("name, push, push_psi, seed", [("v1", 0.0, 40.0, 5), ("v2", 30.0, 20.0, 4)])
def test_general_kkt_path_gives_the_same_point_as_ipopt(solvers, problem, name, push, push_psi, seed):
    """The full-KKT sparse-QR path (problems without the stage structure) on the local problems, forced.

    Evaluated by CasADi's virtual machine (no gcc): the same KKT conditions and
    the same solution as IPOPT, with active object constraints in the v1 case.
    """
    nlp, ipopt, _ = solvers[name]
    general = NewtonKktSolver(nlp, compile=False, riccati=False)
    rng = np.random.default_rng(seed)
    active = 0
    for _ in range(2):
        p, prev, ref = next_round(nlp, ipopt, problem, name, rng, push, push_psi)
        res = general.solve(p, prev.w, prev.lam_g)
        assert res.success and res.status == "Solve_Succeeded", res.status
        assert_kkt_point(nlp, res, p, "general")
        np.testing.assert_allclose(res.w, ref.w, atol=1e-5, rtol=0)
        active += int(np.sum(np.abs(res.lam_g[6 * problem.mpc.N:]) > 1e-6))
    assert general.stats["general_iters"] > 0 and general.stats["fast_iters"] == 0  # really the general path
    if name == "v1":
        assert active > 0, "the pushed v1 cases must make the object constraints active"


def test_general_kkt_path_hands_a_singular_kkt_system_to_ipopt(solvers, problem):
    """A cold start whose active-set guess has more active constraints than free inputs (no LICQ).

    The sparse QR cannot solve that KKT system; the solve goes to IPOPT (counted)
    instead of raising out of the controller (it used to raise CasADi's error).
    """
    nlp, ipopt, _ = solvers["v1"]
    general = NewtonKktSolver(nlp, compile=False, riccati=False)
    p, w0 = random_case(nlp, problem, "v1", np.random.default_rng(5), 0.0, 40.0)
    res = general.solve(p, w0, None)
    assert res.status.startswith("fallback_ipopt:") and res.success and general.fallbacks == 1, res.status
    np.testing.assert_allclose(res.w, ipopt.solve(p, w0, None).w, atol=1e-9, rtol=0)


def test_short_closed_loop_matches_ipopt(fmu_paths):
    runs = {backend: run_closed_loop(fmu_paths, backend, 2)[0] for backend in ("ipopt", FAST)}
    diff = np.linalg.norm(runs[FAST] - runs["ipopt"], axis=2)
    assert runs[FAST].shape == runs["ipopt"].shape and runs[FAST].shape[0] == 40
    assert diff.max() < 0.01, diff.max()


def test_real_time_iteration_takes_one_newton_step_in_intermediate_rounds(solvers, problem):
    """``newton_rti``: one step per intermediate round, exact final rounds and cold starts."""
    nlp, ipopt, _ = solvers["v1"]
    fast = make_solver(nlp, "newton_rti")  # (the same shape as FAST's: its compiled code is cached)
    assert fast.rti and not fast.sensitivity
    rng = np.random.default_rng(11)
    p_prev, w0 = random_case(nlp, problem, "v1", rng)
    cold = fast.solve(p_prev, w0, None, intermediate=True)  # a cold start is never left inexact
    assert cold.status == "Solve_Succeeded" and cold.kkt_error <= fast.tol
    p = p_prev.copy()
    p[6:] += rng.normal(0, 0.2, p.size - 6)  # a round's dual step is small; a large one trips rti_max_error
    exact = ipopt.solve(p, cold.w, cold.lam_g)
    step = fast.solve(p, cold.w, cold.lam_g, intermediate=True)
    assert step.iterations == 1 and step.success
    assert step.status in ("Real_Time_Iteration", "Solve_Succeeded")
    assert step.kkt_error <= fast.rti_max_error
    # One Newton step from the previous round's point lands next to the new optimum...
    np.testing.assert_allclose(step.w, exact.w, atol=1e-3, rtol=0)
    # ...and the final round, warm-started there, converges to it.
    final = fast.solve(p, step.w, step.lam_g)
    assert final.status == "Solve_Succeeded" and final.kkt_error <= fast.tol
    np.testing.assert_allclose(final.w, exact.w, atol=1e-5, rtol=0)
    kkt = kkt_residuals(nlp, final.w, final.lam_g, p)
    assert kkt["stationarity"] < 1e-6 and kkt["primal_g"] < 1e-7, kkt
    # A large change of the duals leaves the one step too far off: it iterates on until an iterate is
    # within rti_max_error (rti_converge_fully False, the default), or on to tol.
    p_far = p.copy()
    p_far[6:] += rng.normal(0, 20.0, p.size - 6)
    far = fast.solve(p_far, final.w, final.lam_g, intermediate=True)
    assert far.iterations > 1 and far.status == "Real_Time_Iteration" and far.kkt_error <= fast.rti_max_error
    fully = NewtonKktSolver(nlp, rti=True, rti_converge_fully=True)
    own = fully.solve(p, final.w, final.lam_g)  # (its own solution: the next solve is a real-time step)
    to_tol = fully.solve(p_far, own.w, own.lam_g, intermediate=True)
    assert to_tol.iterations > far.iterations and to_tol.status == "Solve_Succeeded"
    np.testing.assert_allclose(far.w, to_tol.w, atol=1e-3, rtol=0)


@pytest.mark.parametrize("seed", [0, 4, 7])
def test_line_search_keeps_on_the_newton_path_where_full_steps_lose_it(solvers, problem, seed):
    """A large dual jump (sigma 60 on every dual term) from a solved round, for v1 (with its object constraints).

    Full Newton steps overshoot there (the KKT error grows, the active set
    jumps) and the solve ends in the IPOPT fallback; with the line search on
    the same problem converges on the Newton path to the point IPOPT finds.
    (Of seeds 0-39 of this construction, 33 converge with the line search and
    24 without; none is lost by it. Seeds 0, 4 and 7 are three of the nine it rescues.)
    """
    nlp, ipopt, _ = solvers["v1"]
    with_search, full_steps = NewtonKktSolver(nlp), NewtonKktSolver(nlp, line_search=False)
    p, prev, ref = next_round(nlp, ipopt, problem, "v1", np.random.default_rng(seed), sigma=60.0)
    lost = full_steps.solve(p, prev.w, prev.lam_g)
    assert lost.status.startswith("fallback_ipopt:") and full_steps.fallbacks == 1, lost.status
    res = with_search.solve(p, prev.w, prev.lam_g)
    assert res.status == "Solve_Succeeded" and with_search.fallbacks == 0, res.status
    assert with_search.stats["line_search_trials"] > 0
    assert_kkt_point(nlp, res, p, "line search")
    np.testing.assert_allclose(res.w, ref.w, atol=1e-5, rtol=0)


def test_the_line_search_backtracks_only_from_iterates_within_its_error_bound(solvers, problem):
    """``line_search_max_error``: from an iterate whose KKT error is above it the full step is taken.

    With the bound at 0 no iterate is within it: the solve of the large dual
    jump the line search rescues (seed 0 above) takes the full steps, the same
    iterations as without the line search, and no trial; with the default
    bound (100) it is still rescued (the test above).
    """
    nlp, ipopt, _ = solvers["v1"]
    unbounded, full_steps = NewtonKktSolver(nlp, line_search_max_error=0.0), NewtonKktSolver(nlp, line_search=False)
    p, prev, _ = next_round(nlp, ipopt, problem, "v1", np.random.default_rng(0), sigma=60.0)
    res, lost = unbounded.solve(p, prev.w, prev.lam_g), full_steps.solve(p, prev.w, prev.lam_g)
    assert unbounded.stats["line_search_trials"] == 0
    assert res.status == lost.status and res.status.startswith("fallback_ipopt:")
    assert unbounded.stats["fast_iters"] == full_steps.stats["fast_iters"]


def test_a_solve_newton_misses_is_finished_on_the_path_from_the_solvers_last_solution(solvers, problem):
    """The continuation: a large dual jump (sigma 60) from a round the solver itself solved, full Newton steps.

    Without the line search the jump loses the Newton path on many seeds; the
    continuation follows the solution from the last round's parameters to the
    new ones and finishes most of those solves, at the KKT point, without the
    safety net (the continuation switched off: a minimum step above the whole way).
    """
    nlp, _, _ = solvers["v1"]
    follows, gives_up = NewtonKktSolver(nlp, line_search=False), NewtonKktSolver(nlp, line_search=False)
    gives_up.CONTINUATION_MIN_STEP = 2.0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        p_prev, w0 = random_case(nlp, problem, "v1", rng)
        p = p_prev.copy()
        p[6:] += rng.normal(0, 60.0, p.size - 6)
        for solver in (follows, gives_up):
            first = solver.solve(p_prev, w0, None)
            res = solver.solve(p, first.w, first.lam_g)
            assert res.success
            if solver is follows and not res.status.startswith("fallback"):
                assert_kkt_point(nlp, res, p, f"continuation, seed {seed}")
    assert gives_up.stats["continuations"] == 0 and follows.stats["continuations"] > 0
    assert gives_up.safety_net_solves >= 3, gives_up.safety_net_solves
    assert follows.safety_net_solves <= gives_up.safety_net_solves - 3, (follows.safety_net_solves, gives_up.safety_net_solves)


def test_the_registry_gives_the_newton_backends_fatrop_as_their_safety_net(solvers, problem):
    """A solve neither Newton nor the continuation finishes goes to FATROP, which solves it: no IPOPT solve."""
    nlp, ipopt, _ = solvers["v2"]
    one_iteration = NewtonKktSolver(nlp, max_iter=1, safety_net=SAFETY_NET)  # (a fresh solver: no continuation)
    p, prev, ref = next_round(nlp, ipopt, problem, "v2", np.random.default_rng(0), sigma=60.0)
    res = one_iteration.solve(p, prev.w, prev.lam_g)
    assert res.status == "fallback_fatrop:Solve_Succeeded", res.status
    assert one_iteration.safety_net_solves == 1 and one_iteration.fallbacks == 0
    assert_kkt_point(nlp, res, p, "fatrop safety net")
    np.testing.assert_allclose(res.w, ref.w, atol=1e-5, rtol=0)
    for backend in ("newton_kkt", "newton_rti", "newton_sens", FAST):
        assert make_solver(nlp, backend)._fallback.name == "fatrop"


def test_sensitivity_step_is_the_first_order_move_of_the_optimum(solvers, problem):
    """``newton_sens``: after a Newton solve in a round of a step, the next intermediate round is its sensitivity step.

    The step solves the last Newton system with the change of the gradient as
    its right-hand side: its error against the exact optimum of the moved
    problem is second order in the dual step (a tenth of the step, about a
    hundredth of the error), which a wrong factor or sign would spoil. The
    optimum is newton_kkt's at a tolerance far below IPOPT's (which would be
    the noise floor here).
    """
    nlp = solvers["v2"][0]
    fast = make_solver(nlp, "newton_sens")
    exact_solver = NewtonKktSolver(nlp, tol=1e-12)
    rng = np.random.default_rng(21)
    p0, w0 = random_case(nlp, problem, "v2", rng)
    direction = np.zeros_like(p0)
    direction[6:] = rng.normal(0, 1.0, p0.size - 6)
    errors = []
    for scale in (0.05, 0.005):
        base = fast.solve(p0, w0, None, intermediate=True)  # a Newton solve: its factorization seeds the next round
        assert base.status == "Solve_Succeeded"
        p = p0 + scale * direction
        exact = exact_solver.solve(p, base.w, base.lam_g)
        assert exact.status == "Solve_Succeeded"
        step = fast.solve(p, base.w, base.lam_g, intermediate=True)
        assert step.success and step.status == "Sensitivity_Step" and step.kkt_error is None
        errors.append(float(np.max(np.abs(step.w - exact.w))))
        # The final round, warm-started there, converges to the exact optimum.
        final = fast.solve(p, step.w, step.lam_g)
        assert final.status == "Solve_Succeeded" and final.kkt_error <= fast.tol
        np.testing.assert_allclose(final.w, exact.w, atol=1e-5, rtol=0)
    assert errors[0] > 0 and errors[1] < errors[0] / 30, errors
    # A dual step that moves the solution further than sensitivity_max_step takes a Newton step.
    base = fast.solve(p0, w0, None, intermediate=True)
    far = fast.solve(p0 + 2.0 * direction, base.w, base.lam_g, intermediate=True)
    assert far.success and far.status != "Sensitivity_Step"
    # A new control step (x0 moved) or a foreign warm start takes Newton steps instead.
    base = fast.solve(p0, w0, None, intermediate=True)
    p_new_step = p0.copy()
    p_new_step[:6] += 0.01
    assert fast.solve(p_new_step, base.w, base.lam_g, intermediate=True).status != "Sensitivity_Step"
    base = fast.solve(p0, w0, None, intermediate=True)
    assert fast.solve(p0 + 0.1 * direction, base.w, base.lam_g.copy(), intermediate=True).status != "Sensitivity_Step"


def test_a_newton_solve_replacing_a_long_sensitivity_step_starts_at_its_point(solvers, problem):
    """A dual step whose sensitivity step is too long, and crosses a thrust bound, costs one Newton iteration.

    The sensitivity step is thrown away (longer than ``sensitivity_max_step``),
    but its point is the tangential predictor: the Newton solve that replaces
    it starts there, with the active set predicted there, and one step lands
    within ``rti_max_error``. From the previous round's point (before
    ``start_at_predictor``) the same solve missed it: two iterations (three
    when it iterated on to ``tol``, before ``rti_converge_fully`` False). The
    final round converges to the same optimum either way.
    """
    nlp = solvers["v2"][0]
    rng = np.random.default_rng(0)
    p0, w0 = random_case(nlp, problem, "v2", rng)
    direction = np.zeros_like(p0)
    direction[6:] = rng.normal(0, 1.0, p0.size - 6)
    p = p0 + 5.0 * direction
    su, _ = nlp.layout["U"]
    at_bound = lambda w: np.abs(np.abs(w[su]) - nlp.ubw[su]) < 1e-7  # noqa: E731
    iterations, finals = {}, {}
    for at_predictor in (True, False):
        fast = NewtonKktSolver(nlp, rti=True, sensitivity=True, start_at_predictor=at_predictor)
        base = fast.solve(p0, w0, None, intermediate=True)
        step = fast.solve(p, base.w, base.lam_g, intermediate=True)
        assert step.success and step.status != "Sensitivity_Step" and fast.stats["sensitivity_steps"] == 0
        assert step.kkt_error <= fast.rti_max_error
        iterations[at_predictor] = step.iterations
        finals[at_predictor] = final = fast.solve(p, step.w, step.lam_g)
        assert final.status == "Solve_Succeeded"
        assert np.any(at_bound(base.w) != at_bound(final.w))  # the active set of the thrust bounds changed
    assert iterations == {True: 1, False: 2}, iterations
    np.testing.assert_allclose(finals[True].w, finals[False].w, atol=1e-8, rtol=0)


@pytest.fixture(scope="module")
def degraded_link_run(fmu_paths):
    """``(backend, preset) -> (positions, counters)`` of 3 s of `docking` at 20 % loss, each loop run once."""
    runs: dict = {}

    def run(backend: str, preset: str):
        if (backend, preset) not in runs:
            runs[backend, preset] = run_closed_loop(
                fmu_paths, backend, 3, [f"network.preset={preset}", "network.loss={kind: bernoulli, p: 0.2}"])
        return runs[backend, preset]

    return run


@pytest.mark.parametrize("preset", ["acoustic_paper_60m", "optical_bluecomm200"])
@pytest.mark.parametrize("inexact", ["newton_rti", "newton_sens"])
def test_inexact_rounds_follow_the_exact_rounds_over_a_degraded_link(degraded_link_run, preset, inexact):
    """Stale and lost messages make the duals jump between rounds: the one-step rounds must still follow."""
    runs, stale = {}, {}
    for backend in ("newton_kkt", inexact):  # (the exact rounds' loop is shared by both inexact backends)
        runs[backend], counters = degraded_link_run(backend, preset)
        stale[backend] = counters["stale_rounds"]
    assert stale[inexact] == stale["newton_kkt"] > 0  # the same messages went missing
    diff = np.linalg.norm(runs[inexact] - runs["newton_kkt"], axis=2)
    assert diff.max() < 1e-4, diff.max()


def _line_of_vehicles(built_fmus, n: int, duration_s: float):
    """``cosim bench scaling``'s line of ``n`` vehicles (LOS cameras), run for ``duration_s``: the finished loop."""
    from cosim.bench.dmpc import scaling_config
    from cosim.config.scenario import validate_scenario

    data = scaling_config(n, "line", cameras=True)
    data["controller"] = dict(data["controller"], backend=FAST)
    data["duration_s"] = duration_s
    cfg = validate_scenario(data, f"<line of {n}>")
    fmus = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    with open_local_plant(cfg, fmus) as plant:
        loop = scenario_loop(cfg, plant)
        outcome = loop.run(cfg.control_steps())
    assert outcome.error is None
    solves = sum(a.counters.solves for a in loop.controller.agents.values())
    assert solves == n * round(duration_s / cfg.controller.dt) * cfg.controller.L
    return loop, solves


def test_a_long_saturated_manoeuvre_stays_on_the_newton_path(built_fmus):
    """Eight vehicles 3 m apart on a line graph (21 m end to end, LOS cameras), 3 s: ``cosim bench``'s scaling case, run longer.

    The vehicles saturate their thrust for seconds while the consensus duals
    wind up (max |dual| ~700); far from the solution the Lagrangian Hessian is
    indefinite (large dynamics multipliers) and full steps overshoot. Without
    the convexified Riccati step and the line search (and with 20 iterations)
    149 of the 7 200 solves went to IPOPT (2.1 %); with them none leaves the
    Newton path and its continuation.
    """
    loop, solves = _line_of_vehicles(built_fmus, 8, 3.0)
    fallbacks = sum(a.solver.fallbacks for a in loop.controller.agents.values())
    safety_net = sum(a.solver.safety_net_solves for a in loop.controller.agents.values())
    assert fallbacks == 0 and safety_net == 0, f"{safety_net} of {solves} solves went to the safety net, {fallbacks} to IPOPT"


@pytest.mark.slow
def test_sixteen_vehicles_on_a_line_need_no_ipopt(built_fmus):
    """The issue's case: 16 vehicles (45 m end to end), 60 steps, 14 400 solves; before the continuation 63-66 went to IPOPT."""
    loop, solves = _line_of_vehicles(built_fmus, 16, 3.0)
    agents = loop.controller.agents.values()
    assert sum(a.solver.fallbacks for a in agents) == 0
    assert sum(a.solver.safety_net_solves for a in agents) <= 0.001 * solves
    assert sum(a.solver.stats["continuations"] for a in agents) > 0  # (the case still needs the continuation)


def test_convexified_block_is_the_block_itself_when_positive_definite_and_positive_definite_otherwise():
    """The Riccati stage's input block: untouched where Sylvester's test passes, shifted by Gershgorin's bound where not.

    The shift mirrors the negative curvature: the smallest eigenvalue of the
    shifted block is at least the floor plus the block's most negative eigenvalue's magnitude.
    """
    from controllers.backends.newton_kkt.riccati import convexified

    M = ca.SX.sym("M", 3, 3)
    fun = ca.Function("convexified", [M], [convexified(M, floor=1e-4)])
    rng = np.random.default_rng(0)
    shifted = 0
    for _ in range(200):
        A = rng.normal(0, 1, (3, 3))
        S = (A + A.T) / 2 + rng.uniform(-1.5, 1.5) * np.eye(3)
        out = np.asarray(fun(S))
        if np.linalg.eigvalsh(S).min() > 0:
            np.testing.assert_array_equal(out, S)  # the exact Newton step where the block is convex
        else:
            shifted += 1
            np.testing.assert_allclose(out - S, np.eye(3) * (out[0, 0] - S[0, 0]), atol=1e-12)
            assert np.linalg.eigvalsh(out).min() >= 1e-4 - np.linalg.eigvalsh(S).min() - 1e-12
    assert 20 < shifted < 180  # both branches were exercised
