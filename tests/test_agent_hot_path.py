"""The agent's per-round shortcuts give what the plain numpy they replace gives, to the bit.

The plan shifted by one gather, neighbour data shifted straight into the dual
round's input, and the dual norms from one reduction (kept while the duals are
unchanged) stand in for per-block shifts and one reduction per dual.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.agent import DmpcAgent, NegotiationMessage
from controllers.ocp import shift_knots
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario


@pytest.fixture(scope="module")
def problem():
    return build_problem(load_scenario("docking", [], duration_s=2))


def _slice_shift(a: np.ndarray, by: int) -> np.ndarray:
    """The shift as two slice copies (what shift_knots did before its gather)."""
    if by <= 0:
        return a
    by = min(by, a.shape[0] - 1)
    out = np.empty_like(a)
    out[:-by] = a[by:]
    out[-by:] = a[-1]
    return out


@pytest.mark.parametrize("knots", [1, 2, 30])
def test_shift_knots_matches_two_slice_copies_into_new_arrays_and_strided_views(knots):
    rng = np.random.default_rng(knots)
    for by in range(-1, knots + 3):
        whole = rng.normal(size=(knots, 6))
        for a in (whole, whole[:, :3], rng.normal(size=knots)):
            expected = _slice_shift(a, by)
            np.testing.assert_array_equal(shift_knots(a, by), expected)
            target = rng.normal(size=(knots, 8))
            view = target[:, 2:2 + a.shape[1]] if a.ndim == 2 else target[:, 2]
            untouched = target.copy()
            assert shift_knots(a, by, out=view) is view
            np.testing.assert_array_equal(view, expected)
            if a.ndim == 2:
                np.testing.assert_array_equal(np.delete(target, np.s_[2:2 + a.shape[1]], axis=1),
                                              np.delete(untouched, np.s_[2:2 + a.shape[1]], axis=1))


def test_a_step_shifts_every_block_of_the_plan_as_shift_knots_does(problem):
    agent = DmpcAgent(problem, "v1", backend="fast")
    x = problem.initial_state("v1")
    agent.begin_step(0, x)
    agent.solve_round(0)
    nlp, N = agent.nlp, problem.mpc.N
    solution = agent._w0.copy()
    for shift in (1, 3, N + 5):
        agent._w0 = solution  # (the same last solution, shifted by each amount)
        agent._step = 0
        agent.begin_step(shift, x)
        for block in ("U", "X", "Theta"):
            np.testing.assert_array_equal(nlp.unpack(agent._w0, block), _slice_shift(nlp.unpack(solution, block), shift))
        np.testing.assert_array_equal(agent.control(), _slice_shift(nlp.unpack(solution, "U"), shift)[0])
        np.testing.assert_array_equal(agent.predicted_states, _slice_shift(nlp.unpack(solution, "X"), shift))


def test_older_neighbour_data_reaches_the_dual_round_as_aligned_gives_it(problem):
    agent = DmpcAgent(problem, "v1", backend="fast")
    rng = np.random.default_rng(3)
    N = problem.mpc.N
    (neighbour,) = agent.neighbours
    plan = rng.normal(size=(2, N, 3))
    message = NegotiationMessage(neighbour, 0, 0, plan[0], plan[1])
    agent.receive(message)
    agent.begin_step(2, problem.initial_state("v1"))
    agent._load_round_data()
    eta, theta = message.aligned(2)
    np.testing.assert_array_equal(agent._duals.neighbour_eta[neighbour], eta)
    np.testing.assert_array_equal(agent._duals.neighbour_theta[neighbour], theta)


def test_dual_norms_are_one_reduction_per_dual_and_follow_every_change_of_the_duals(problem):
    agent = DmpcAgent(problem, "v1", backend="fast")
    rng = np.random.default_rng(4)

    def per_dual() -> dict[str, float]:
        out = {f"lambda[{k}]": float(np.max(np.abs(v))) for k, v in agent.lam.items()}
        out.update({f"mu[{i}-{j}]": float(np.max(np.abs(v))) for (i, j), v in agent.mu.items()})
        return out

    assert agent.dual_norms() == per_dual()
    agent.lam = {k: rng.normal(size=v.shape) for k, v in agent.lam.items()}
    assert agent.dual_norms() == per_dual()
    for view in agent.mu.values():  # written through the live views, past the setters
        view[...] = rng.normal(size=view.shape)
    norms = agent.dual_norms()
    assert norms == per_dual() and list(norms) == list(per_dual())
    norms["extra"] = 1.0  # (the caller's dict: the agent's kept norms do not change)
    assert agent.dual_norms() == per_dual()
    first = next(iter(agent.lam.values()))
    first[0, 0] = np.nan
    assert np.isnan(agent.dual_norms()[f"lambda[{next(iter(agent.lam))}]"])


def _aligned_plan_change(agent: DmpcAgent) -> float:
    """plan_change as it was: the transmitted plan through aligned(), temporary arrays."""
    eta, theta = agent.last_transmitted.aligned(agent._step)
    states, consensus = agent._trajectories()
    moved_eta = np.max(np.hypot(*(states[:, :2] - eta[:, :2]).T))
    moved_theta = np.max(np.hypot(*(consensus[:, :2] - theta[:, :2]).T))
    return float(max(moved_eta, moved_theta))


def test_plan_change_is_the_distance_to_the_aligned_transmitted_plan_to_the_bit(problem):
    agent = DmpcAgent(problem, "v1", backend="fast")
    rng = np.random.default_rng(5)
    N = problem.mpc.N
    assert agent.plan_change() == float("inf")
    agent.begin_step(0, problem.initial_state("v1"))
    agent.solve_round(0)
    plan = agent._w0.copy()
    for shift in (0, 1, 3, N + 5):
        for poison in (None, "eta", "theta"):
            sent = rng.normal(size=(2, N, 3))
            if poison is not None:  # (a NaN in either plan goes through as aligned() passes it)
                sent[0 if poison == "eta" else 1, N - 1, 1] = np.nan
            agent.transmitted(NegotiationMessage("v1", 0, 0, sent[0], sent[1]))
            agent._w0 = plan + rng.normal(size=plan.shape)
            agent._plan_views = None
            agent._step = shift
            got, expected = agent.plan_change(), _aligned_plan_change(agent)
            assert got == expected or (np.isnan(got) and np.isnan(expected)), (shift, poison, got, expected)
            assert type(got) is float
