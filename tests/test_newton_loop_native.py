"""The Newton loop's C layer (``controllers/backends/newton_kkt/_loop.c``) takes the Python loop's iterations.

Every solve of a sequence -- cold starts, large dual jumps that need the line
search and the continuation, real-time and sensitivity rounds -- gives the same
numbers to the bit with the iterations in C and in Python, and the same
counters; the raw layer refuses buffers and places outside its arrays in one line.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.backends.newton_kkt import NewtonKktSolver
from controllers.ocp import local_problem
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario
from native_helpers import assert_stale_build_refused


@pytest.fixture(scope="module")
def problem():
    return build_problem(load_scenario("docking", [], duration_s=2))


def solver_pair(nlp, **settings) -> tuple[NewtonKktSolver, NewtonKktSolver]:
    """The ``fast`` backend's settings, the iterations in C and in Python."""
    return (NewtonKktSolver(nlp, rti=True, sensitivity=True, **settings),
            NewtonKktSolver(nlp, rti=True, sensitivity=True, native_loop=False, **settings))


def round_sequence(nlp, problem, name: str, seed: int):
    """A cold solve, a large dual jump from it, then three intermediate rounds and a final one: ``(p, intermediate)``."""
    rng = np.random.default_rng(seed)
    N = problem.mpc.N
    x0 = problem.initial_state(name) + np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.02, 3)])
    p = nlp.pack({"x0": x0, "c_pos": rng.normal(0, 20, (N, 2)), "c_theta": rng.normal(0, 20, (N, 3))}, params=True)
    w0 = nlp.pack({"U": np.zeros((N, 3)), "X": np.tile(x0, (N, 1)), "Theta": np.tile(x0[:3], (N, 1))})
    yield p, w0, False
    p = p.copy()
    p[6:] += rng.normal(0, 60.0, p.size - 6)  # (sigma 60 on every dual term: the line search's and continuation's cases)
    yield p, None, False
    for last in (False, False, False, True):
        p = p.copy()
        p[6:] += rng.normal(0, 0.2, p.size - 6)  # (a small dual step: some sensitivity steps are kept)
        yield p, None, not last


def solve_sequence(solver: NewtonKktSolver, nlp, problem, name: str, seed: int) -> list:
    results, prev = [], None
    for p, w0, intermediate in round_sequence(nlp, problem, name, seed):
        if prev is None:
            res = solver.solve(p, w0, None, intermediate)
        else:
            res = solver.solve(p, prev.w, prev.lam_g, intermediate)
        results.append(res)
        prev = res
    return results


def test_the_c_loop_takes_the_python_loops_iterations_to_the_bit(problem):
    counts = {}
    for name in ("v1", "v2"):  # (v1 with its object's camera rows, v2 without)
        nlp = local_problem(problem, name)
        in_c, in_python = solver_pair(nlp)
        for seed in range(4):
            pairs = zip(solve_sequence(in_c, nlp, problem, name, seed), solve_sequence(in_python, nlp, problem, name, seed))
            for a, b in pairs:
                assert (a.status, a.iterations) == (b.status, b.iterations), (name, seed)
                assert a.w.tobytes() == b.w.tobytes() and a.lam_g.tobytes() == b.lam_g.tobytes(), (name, seed, a.status)
                assert (repr(a.objective), repr(a.kkt_error)) == (repr(b.objective), repr(b.kkt_error)), (name, seed)
        assert in_c.stats == in_python.stats, name
        assert in_c._loops and all(loop is not None for loop in in_c._loops.values())  # (the C loop did run)
        assert all(loop is None for loop in in_python._loops.values())
        counts = {k: counts.get(k, 0) + v for k, v in in_c.stats.items()}
    # (the sequences reach the backtracking, the continuation and the sensitivity steps, not only full steps)
    assert counts["line_search_trials"] > 0 and counts["continuations"] > 0 and counts["sensitivity_steps"] > 0, counts


def test_functions_evaluated_by_casadis_vm_take_the_python_loop(problem):
    """``compile=False`` (no gcc): the Riccati path's functions run in CasADi's VM, the iterations in Python."""
    nlp = local_problem(problem, "v1")
    in_vm, in_c = NewtonKktSolver(nlp, rti=True, sensitivity=True, compile=False), solver_pair(nlp)[0]
    for a, b in zip(solve_sequence(in_vm, nlp, problem, "v1", 1), solve_sequence(in_c, nlp, problem, "v1", 1)):
        assert a.status == b.status
        np.testing.assert_allclose(a.w, b.w, atol=1e-7, rtol=0)  # (the VM rounds otherwise than gcc's code)
    assert in_vm._loops and all(loop is None for loop in in_vm._loops.values()) and in_vm._sens_native is None


def test_the_c_loop_counts_and_times_its_calls_for_the_breakdown(problem):
    """``time_generated_calls`` on the C path: the same calls per function as the Python path counts."""
    nlp = local_problem(problem, "v1")
    in_c, in_python = solver_pair(nlp)
    timers = in_c.time_generated_calls(), in_python.time_generated_calls()
    for solver in (in_c, in_python):
        solve_sequence(solver, nlp, problem, "v1", 0)
    calls = [{k: t.calls for k, t in timed.items()} for timed in timers]
    assert calls[0] == calls[1] and calls[0]["newton"] > 0 and calls[0]["residual"] > 0, calls
    assert all(t.seconds > 0 for t in timers[0].values() if t.calls), {k: t.seconds for k, t in timers[0].items()}


def test_without_the_line_search_the_c_loop_takes_full_steps_as_python_does(problem):
    nlp = local_problem(problem, "v1")
    in_c, in_python = solver_pair(nlp, line_search=False)
    for seed in range(2):
        for a, b in zip(solve_sequence(in_c, nlp, problem, "v1", seed), solve_sequence(in_python, nlp, problem, "v1", seed)):
            assert a.status == b.status and a.w.tobytes() == b.w.tobytes(), seed
    assert in_c.stats == in_python.stats and in_c.stats["line_search_trials"] == 0


def _loop_arguments(solver: NewtonKktSolver) -> dict:
    """The keyword arguments :func:`~controllers.backends.newton_kkt.compiled.native_loop` builds the loop with."""
    steps = solver._steps
    lay, rlay, fn, r = steps.layout.newton, steps.layout.residual, steps.newton, steps.residual
    current = np.empty(lay.state.stop)
    layout = (lay.y_lam_g.stop, lay.masks.start, lay.masks.stop - lay.masks.start, lay.p.start, lay.p.stop - lay.p.start,
              lay.state.stop, lay.error, lay.checksum, lay.next_masks.start,
              rlay.p.start, rlay.error, rlay.checksum, rlay.next_masks.start)
    return dict(newton=fn.c_handle(), newton_in=fn.inp, newton_out=fn.out, residual=r.c_handle(), residual_in=r.inp,
                residual_out=r.out, current=current, layout=layout, line_search=(100.0, 4, 12), counters=(None, None),
                owners=(fn, r, current))


def test_the_c_layer_refuses_buffers_and_places_outside_its_arrays(problem):
    from controllers.backends.newton_kkt.native import loop

    solver = NewtonKktSolver(local_problem(problem, "v1"))
    solver.ready()
    good = _loop_arguments(solver)
    loop.NewtonLoop(**good)  # (the arguments the solver builds it from are accepted)
    short = dict(good, current=np.empty(good["current"].size - 1))
    with pytest.raises(ValueError, match=r"the line search's current iterate \[0, \d+\) is outside its buffer of \d+"):
        loop.NewtonLoop(**short)
    layout = list(good["layout"])
    layout[1] = good["newton_in"].size  # (the active set past the input's end)
    with pytest.raises(ValueError, match=r"the Newton input's active set .* is outside its buffer"):
        loop.NewtonLoop(**dict(good, layout=tuple(layout)))
    with pytest.raises(ValueError, match="the Newton output buffer must be float64"):
        loop.NewtonLoop(**dict(good, newton_out=np.zeros(good["newton_out"].size, dtype=np.float32)))
    with pytest.raises(ValueError, match="the Newton step function or a work array has no address"):
        loop.NewtonLoop(**dict(good, newton=(0, *good["newton"][1:])))
    with pytest.raises(ValueError, match="memory must be 1..64"):
        loop.NewtonLoop(**dict(good, line_search=(100.0, 0, 12)))
    with pytest.raises(ValueError, match="a call counter must be a float64 array of 2"):
        loop.NewtonLoop(**dict(good, counters=(np.zeros(3), None)))
    without_residual = loop.NewtonLoop(**dict(good, residual=None))
    with pytest.raises(ValueError, match="a line search needs the residual function"):
        without_residual.run(1e-9, 1e-9, True, 40)
    with pytest.raises(TypeError, match="takes 4 arguments"):
        without_residual.run(1e-9, 1e-9)
    with pytest.raises(ValueError, match="the loop was not initialised"):  # (a loop whose __init__ never ran)
        loop.NewtonLoop.__new__(loop.NewtonLoop).run(1e-9, 1e-9, False, 40)
    with pytest.raises(TypeError, match="already initialised"):
        loop.NewtonLoop.__init__(without_residual, **good)


def test_the_sensitivity_steps_c_layer_refuses_places_outside_its_arrays_and_a_p_of_another_size(problem):
    from controllers.backends.newton_kkt.native import loop

    solver = NewtonKktSolver(local_problem(problem, "v1"), rti=True, sensitivity=True)
    solver.ready()
    fn, lay = solver._steps.sensitivity, solver._steps.layout.sensitivity
    layout = (lay.p.start, lay.p.stop - lay.p.start, lay.carry.start, lay.carry.stop - lay.carry.start,
              lay.out_carry.start, lay.out_checksum, lay.out_step)
    good = dict(step=fn.c_handle(), step_in=fn.inp, step_out=fn.out, layout=layout, counter=None, owners=fn)
    step = loop.SensitivityStep(**good)
    with pytest.raises(ValueError, match=r"SensitivityStep.run: p must be \d+ float64"):
        step.run(np.zeros(lay.p.stop - lay.p.start + 1), 0.02)
    with pytest.raises(ValueError, match=r"SensitivityStep.run: p must be \d+ float64"):
        step.run(np.zeros(lay.p.stop - lay.p.start, dtype=np.float32), 0.02)
    wide = (*layout[:3], fn.inp.size, *layout[4:])  # (a carry running past the input's end)
    with pytest.raises(ValueError, match=r"SensitivityStep: the input's carry \[\d+, \d+\) is outside its buffer"):
        loop.SensitivityStep(**dict(good, layout=wide))
    with pytest.raises(ValueError, match="SensitivityStep: the sensitivity step function or a work array has no address"):
        loop.SensitivityStep(**dict(good, step=(*good["step"][:4], 0)))
    with pytest.raises(ValueError, match="the step was not initialised"):
        loop.SensitivityStep.__new__(loop.SensitivityStep).run(np.zeros(lay.p.stop - lay.p.start), 0.02)


def test_a_c_layer_built_from_another_source_is_refused_in_one_line(monkeypatch):
    """A checkout updated without `make setup` keeps an old extension: the import says so and what to run."""
    assert_stale_build_refused(monkeypatch, "controllers.backends.newton_kkt._loop",
                               "controllers.backends.newton_kkt.native", "LOOP_VERSION")
