"""The runtime of the Newton-KKT backend: the solve loop around the generated functions.

:class:`NewtonKktSolver` warm-starts the generated Newton step, iterates it to
the tolerance (one ctypes call per iteration, on preallocated buffers), takes
the real-time and sensitivity steps of intermediate negotiation rounds,
backtracks along the Newton direction where a full step does not lower the KKT
error, and hands a solve it cannot finish to IPOPT.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from controllers.backends.base import Fallback, NlpResult, NlpSolver
from controllers.backends.ipopt import IpoptSolver
from controllers.backends.newton_kkt.compiled import (
    CompiledSteps,
    compile_steps,
    native_loop,
    native_sensitivity,
    timed_steps,
)
from controllers.backends.newton_kkt.description import reduced_problem, stage_structure
from controllers.backends.newton_kkt.general import GeneralKktPath
from controllers.backends.newton_kkt.options import NewtonKktOptions
from controllers.errors import ControllerConfigError
from controllers.ocp import Nlp


class NewtonKktSolver:
    """Code-generated active-set Newton-KKT backend (see :mod:`controllers.backends.newton_kkt`).

    Parameters
    ----------
    nlp : Nlp
        A local problem of :func:`controllers.ocp.local_problem` (blocks U, X, Theta).
    options : NewtonKktOptions, optional
        The settings; keyword arguments override single fields
        (``NewtonKktSolver(nlp, rti=True, sensitivity=True)``).
    safety_net : (str, callable)
        Name and constructor (``make(nlp)``) of the solver a solve goes to when
        neither Newton nor the continuation finishes it: IPOPT by default; the
        registry gives ``fast`` FATROP (:mod:`controllers.backends`).
    **settings
        Fields of :class:`NewtonKktOptions`.

    Attributes
    ----------
    options : NewtonKktOptions
        The settings in use.
    fallbacks : int
        Solves that went to IPOPT (as the safety net, or as the safety net's own fallback).
    safety_net_solves : int
        Solves handed to the safety net.
    stats : dict
        Counters: Newton iterations on each path, sensitivity steps, line-search trials,
        continuations and the solves along their paths.

    Raises
    ------
    ControllerConfigError
        If ``nlp`` is no local problem (:meth:`handles`), or its Theta is bounded.
    """

    #: Step lengths the line search tries: 1/2 down to 1/2**LINE_SEARCH_TRIALS.
    LINE_SEARCH_TRIALS = 12
    #: Accepted iterates whose largest KKT error a full step must stay below (Grippo-Lampariello-Lucidi).
    LINE_SEARCH_MEMORY = 4
    #: Smallest step of the continuation, as a fraction of the way from the last solution's parameters.
    CONTINUATION_MIN_STEP = 1.0 / 1024

    @staticmethod
    def handles(nlp: Nlp) -> bool:
        """Whether ``nlp`` is an agent's local problem (blocks U, X, Theta)."""
        return {"U", "X", "Theta"} <= nlp.layout.keys()

    def __init__(self, nlp: Nlp, options: NewtonKktOptions | None = None,
                 safety_net: tuple[str, Callable[[Nlp], NlpSolver]] = ("ipopt", IpoptSolver), **settings) -> None:
        if not self.handles(nlp):
            raise ControllerConfigError(
                "controller.backend: newton_kkt (fast) solves the distributed local problem (25) only; "
                "use backend ipopt with controller.mode centralized"
            )
        self.options = replace(options or NewtonKktOptions(), **settings)
        self.nlp = nlp
        self.problem = reduced_problem(nlp)
        self.stats = {"fast_iters": 0, "general_iters": 0, "sensitivity_steps": 0, "line_search_trials": 0,
                      "continuations": 0, "continuation_solves": 0}
        self._fallback = Fallback(nlp, safety_net[1], safety_net[0])
        # lam_g of our last result (its identity tells a warm start from our own solution), and the active set
        # predicted there
        self._last_lam_g = None
        self._last_masks = None
        # x0 of the factorization in the sensitivity step's buffer (bytes; None: none valid), see _solve_fast
        self._factor_x0 = None
        # The last accepted solution, where a continuation starts: its w and lam_g (the result's own arrays),
        # masks, and its parameters (the agent reuses its parameter vector): ``_origin_p_held``, a copy in
        # ``_origin_p`` or the sensitivity step's p_prev, which holds them until the next accepted solve;
        # w None: none yet.
        self._origin_w = self._origin_lam_g = self._origin_masks = None
        self._origin_p = np.zeros(nlp.p.shape[0])
        self._origin_p_held = self._origin_p
        stages = stage_structure(self.problem) if self.options.riccati else None
        self._steps: CompiledSteps | None = compile_steps(stages, self.options) if stages is not None else None
        #: The sensitivity step's p_prev (a view): the parameters of the last factorization or sensitivity step.
        self._sens_p_prev = None
        self._sens_views = None
        self._bind_sensitivity()
        #: Views of the Newton step's input (shared by both Newton steps): y, p, lam_g, masks.
        self._newton_in = None
        if self._steps is not None:
            lay, inp = self._steps.layout.newton, self._steps.newton.inp
            self._newton_in = (inp[lay.y], inp[lay.p], inp[lay.lam_g], inp[lay.masks])
        #: Per Newton step function: the views of its buffers every iteration reads or writes (:meth:`_newton_views`).
        self._views_of: dict = {}
        #: Per Newton step function: its C loop (:func:`~.compiled.native_loop`; None: the Python loop), made at its first solve.
        self._loops: dict = {}
        self._general = GeneralKktPath(self.problem, self.options) if stages is None else None

    @property
    def fallbacks(self) -> int:
        """Solves that went to IPOPT: as the safety net, or as the safety net's own fallback."""
        return self._fallback.ipopt_solves

    @property
    def safety_net_solves(self) -> int:
        """Solves handed to the safety net (neither Newton nor the continuation finished them)."""
        return self._fallback.count

    @property
    def tol(self) -> float:
        """The KKT tolerance of converged solves (``options.tol``)."""
        return self.options.tol

    @property
    def rti(self) -> bool:
        """Whether intermediate solves take real-time iterations (``options.rti``)."""
        return self.options.rti

    @property
    def rti_max_error(self) -> float:
        """KKT error above which an intermediate step keeps iterating (``options.rti_max_error``)."""
        return self.options.rti_max_error

    @property
    def sensitivity(self) -> bool:
        """Whether intermediate solves may take sensitivity steps (``options.sensitivity``)."""
        return self.options.sensitivity

    def time_generated_calls(self) -> dict:
        """Count and time every call of the Riccati path's generated functions from now on (instrumentation).

        Returns the :class:`~controllers.backends.newton_kkt.compiled.TimedFunction` wrappers by name
        (``newton``, ``newton_with_factors``, ``sensitivity``, ``residual``; ``calls``, ``seconds``); empty
        without the Riccati path. The solves are the same, two clock reads per call slower.
        """
        if self._steps is None:
            return {}
        self._steps, timed = timed_steps(self._steps)
        self._bind_sensitivity()
        self._loops = {}
        return timed

    def _bind_sensitivity(self) -> None:
        """The sensitivity step's function and the views of its buffers it reads and writes each round.

        (A copy into or out of a view made once costs half of one through a slice made at the call.)
        """
        steps = self._steps
        if steps is None or steps.sensitivity is None:
            return
        fn, lay = steps.sensitivity, steps.layout.sensitivity
        s_in, out = fn.inp, fn.out
        self._sens_p_prev = s_in[lay.p_prev]
        self._sens_views = (fn, s_in[lay.p], s_in[lay.carry], out[lay.out_carry], out[lay.out_lam_g], out[lay.out_w],
                            lay.out_checksum, lay.out_step, lay.out_objective)
        #: The C layer's sensitivity step (:func:`~.compiled.native_sensitivity`; None: the Python one), made at its
        #: first use (False: not yet), when the library is loaded.
        self._sens_native = False

    # -- NlpSolver -------------------------------------------------------------

    def ready(self) -> None:
        """Wait for the background compilation and load the library (else done at the first solve)."""
        if self._steps is not None:
            self._steps.ready()

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              intermediate: bool = False) -> NlpResult:
        """Solve from the warm start ``(w0, lam_g0)``; ``intermediate`` allows a real-time or sensitivity step."""
        start = time.perf_counter()
        p = np.ascontiguousarray(p, dtype=float)  # (the C layer reads it as a flat buffer)
        if self._steps is not None:
            return self._solve_fast(lam_g0, p, w0, start, intermediate and self.options.rti)
        result, it = self._general.solve(p, w0, lam_g0, start)
        self.stats["general_iters"] += it
        return result if result is not None else self._ipopt(p, w0, lam_g0, start, it)

    # -- the Riccati path ------------------------------------------------------

    def _solve_fast(self, lam_g0, p, w0, start, one_step: bool = False) -> NlpResult:
        """The Riccati path: one C call per Newton iteration, masks and KKT error computed in C.

        ``one_step``: real-time iteration (see ``rti``), when warm-started from our own solution.
        """
        steps, opts = self._steps, self.options
        own = lam_g0 is not None and lam_g0 is self._last_lam_g
        # (x0 compared as bytes: the same control step, exactly; a sub-microsecond test)
        predicted = False
        if one_step and own and opts.sensitivity and p[steps.layout.x0].tobytes() == self._factor_x0:
            result = self._sensitivity_step(p, start)
            if result is not None:
                return result
            # (a step too long to keep the factors: Newton starts from its point, see _start_at_predictor)
            predicted = opts.start_at_predictor and self._start_at_predictor(p)
        # (the factors only where a sensitivity step may follow: an intermediate round)
        fn = steps.newton_with_factors if (one_step and steps.newton_with_factors is not None) else steps.newton
        if not predicted:
            self._warm_start(fn.inp, p, w0, lam_g0, own)
        # (a cold start is never left inexact: it may be far from any optimum)
        if one_step and own:  # a real-time step; one that misses rti_max_error iterates on (rti_converge_fully)
            then = None if opts.rti_converge_fully else opts.rti_max_error
            ok, it, err = self._iterate(fn, p, opts.rti_max_error, then=then)
        else:
            ok, it, err = self._iterate(fn, p, opts.tol)
        self.stats["fast_iters"] += it
        if not ok:
            ok, k, err = self._continuation(fn, p)
            it += k
        if ok:
            return self._accepted(fn, p, err, it, start)
        self._last_lam_g = None
        self._factor_x0 = None
        return self._ipopt(p, w0, lam_g0, start, it)

    def _warm_start(self, inp: np.ndarray, p: np.ndarray, w0, lam_g0, own: bool) -> None:
        """Write the first iterate, ``p`` and the first active set into the Newton step's input."""
        y, p_in, lam_g_in, masks_in = self._newton_in
        # (mode clip: the indices are in range, and take buffers its output in the default mode)
        np.asarray(w0, dtype=float).take(self.problem.ymap, out=y, mode="clip")
        p_in[...] = p
        if own:
            # Warm start from our own last solution: its multipliers and the active set
            # predicted at it (by the C function) are the best first guess.
            lam_g_in[...] = lam_g0
            masks_in[...] = self._last_masks
        else:
            self._initial_masks(y, lam_g0, inp)

    def _iterate(self, fn, p: np.ndarray, accept: float, line_search: bool | None = None,
                 then: float | None = None) -> tuple[bool, int, float]:
        """Newton iterations until the KKT error is at most ``accept``: ``(converged, iterations, error)``.

        ``accept`` is the first iteration's threshold (``rti_max_error`` for a
        real-time step), ``then`` the later ones' (None: ``tol``).
        ``line_search`` None: as ``options.line_search``. The iterations run in
        the C layer (``options.native_loop``, compiled steps), else in
        :meth:`_iterate_python`: the same iterations, to the bit.
        """
        opts = self.options
        then = opts.tol if then is None else then
        line_search = opts.line_search if line_search is None else line_search
        loop = self._loops.get(fn, False)
        if loop is False:
            loop = self._loops[fn] = native_loop(self._steps, fn, (
                opts.line_search_max_error, self.LINE_SEARCH_MEMORY, self.LINE_SEARCH_TRIALS)) if opts.native_loop else None
        if loop is None:
            return self._iterate_python(fn, p, accept, line_search, then)
        try:
            ok, it, err, trials = loop.run(accept, then, line_search, opts.max_iter)
        except RuntimeError as failed:  # (a residual evaluation failed: raised as the Python loop's call does)
            self.stats["line_search_trials"] += failed.args[0]
            raise RuntimeError("generated function failed") from None
        self.stats["line_search_trials"] += trials
        return ok, it, err

    def _iterate_python(self, fn, p: np.ndarray, accept: float, line_search: bool,
                        then: float) -> tuple[bool, int, float]:
        """:meth:`_iterate`'s iterations in Python (CasADi's VM, or ``native_loop`` off)."""
        inp, out = fn.inp, fn.out
        lay = self._steps.layout.newton
        error_at, checksum_at = lay.error, lay.checksum
        opts = self.options
        max_error = opts.line_search_max_error
        memory = self.LINE_SEARCH_MEMORY
        y_lg_in, y_lg_out, masks_in, next_masks_out, state_out, _, _ = self._newton_views(fn)
        ok = False
        it = 0
        err = math.nan
        # The current iterate's KKT error and (y, lam_g, lam_u), for the line search (the warm start's
        # error is not computed: its step is taken in full).
        cur_err, cur = math.inf, None
        recent = []  # the non-monotone line search's reference errors: its last ``memory`` ones count
        for it in range(1, opts.max_iter + 1):
            try:
                fn()
            except RuntimeError:  # a failed evaluation is handed to IPOPT like a non-convergence
                break
            err = out.item(error_at)  # (a Python float: compared faster than a numpy scalar, the same value)
            if err <= accept:
                # (C fmax ignores NaN: check the iterate itself before accepting; a sum carries any
                # NaN or inf, and overflowing to inf only sends a finite iterate to the fallback)
                ok = math.isfinite(out.item(checksum_at))
                break
            if not math.isfinite(err):
                break
            accept = then  # (a real-time step that was not good enough: see rti_converge_fully)
            if line_search:
                if recent and err >= max(recent[-memory:]) and cur_err <= max_error:
                    moved = self._backtrack(p, cur, cur_err, inp, out)
                    if moved is not None:
                        cur_err, cur = moved
                        recent.append(cur_err)
                        continue
                cur_err, cur = err, state_out.copy()
                recent.append(cur_err)
            y_lg_in[...] = y_lg_out
            masks_in[...] = next_masks_out
        return ok, it, err

    def _newton_views(self, fn) -> tuple[np.ndarray, ...]:
        """Views of Newton step ``fn``'s buffers, made once per function (a copy through them costs half).

        ``(y_lam_g in, y_lam_g out, masks in, next masks out, state out, lam_g out, w out)``.
        """
        views = self._views_of.get(fn)
        if views is None:
            lay, inp, out = self._steps.layout.newton, fn.inp, fn.out
            views = self._views_of[fn] = (inp[lay.y_lam_g], out[lay.y_lam_g], inp[lay.masks], out[lay.next_masks],
                                          out[lay.state], out[lay.lam_g], out[lay.w])
        return views

    def _accepted(self, fn, p: np.ndarray, err: float, it: int, start: float) -> NlpResult:
        """The result of a converged (or accepted real-time) Newton solve; keeps what the next solve starts from."""
        steps, out = self._steps, fn.out
        lay = steps.layout.newton
        _, _, _, next_masks_out, state_out, lam_g_out, w_out = self._newton_views(fn)
        self._last_masks = next_masks_out.copy()
        self._last_lam_g = lam_g = lam_g_out.copy()
        held_p = None
        if fn is steps.newton_with_factors:  # the factorization of this step seeds the next rounds' sensitivity steps
            s_in = steps.sensitivity.inp
            s_in[steps.layout.sensitivity.state] = state_out
            held_p = self._sens_p_prev
            held_p[...] = p
            self._factor_x0 = p[steps.layout.x0].tobytes()
        else:  # a solve without factors moved on from the last factorization: it no longer applies
            self._factor_x0 = None
        status = "Solve_Succeeded" if err <= self.options.tol else "Real_Time_Iteration"
        w = w_out.copy()
        self._keep_origin(w, lam_g, p, held_p)
        return NlpResult(w, lam_g, out.item(lay.objective), True, status, it, time.perf_counter() - start, float(err))

    def _keep_origin(self, w: np.ndarray, lam_g: np.ndarray, p: np.ndarray, held_p: np.ndarray | None = None) -> None:
        """Remember an accepted solution as the start of a later continuation (references, and ``p``).

        ``held_p``: a buffer that already holds ``p`` and keeps it until the next accepted solve (the
        sensitivity step's p_prev; no copy then); None: ``p`` is copied.
        """
        self._origin_w, self._origin_lam_g, self._origin_masks = w, lam_g, self._last_masks
        if held_p is None:
            held_p = self._origin_p
            held_p[:] = p
        self._origin_p_held = held_p

    def _continuation(self, fn, p: np.ndarray) -> tuple[bool, int, float]:
        """Follow the solution from the last accepted one's parameters to ``p``: ``(converged, iterations, error)``.

        A Newton solve that does not converge from its warm start (a large
        dual jump: the new optimum is far, the inputs flip between their
        bounds on many knots, and the semismooth Newton steps wander) is
        retried along the path ``p(t) = p_last + t (p - p_last)``: each solve
        starts from the solution at the previous ``t``, where Newton converges
        fast, and the step in ``t`` doubles after a success and halves after a
        failure (path following, as in parametric NLP solvers); it gives up
        when the step falls below :attr:`CONTINUATION_MIN_STEP`. Only a solve
        that would otherwise go to the safety net takes it. The solves along
        the path take full Newton steps: they start next to their solution,
        where the line search only holds them back (on the sixteen-vehicle
        line it made the path fail; ``docs/fast-backend.md``).
        """
        t, dt, total, err = 0.0, 0.5, 0, math.inf
        if self._origin_w is None or dt < self.CONTINUATION_MIN_STEP:  # (no solution to start from; or switched off)
            return False, 0, math.inf
        lay = self._steps.layout.newton
        inp, out = fn.inp, fn.out
        p0 = self._origin_p_held.copy()
        point = (np.asarray(self._origin_w).take(self.problem.ymap), self._origin_lam_g, self._origin_masks)
        self.stats["continuations"] += 1
        while dt >= self.CONTINUATION_MIN_STEP:
            t_try = min(1.0, t + dt)
            p_t = p if t_try == 1.0 else p0 + t_try * (p - p0)
            inp[lay.y], inp[lay.lam_g], inp[lay.masks] = point
            inp[lay.p] = p_t
            ok, k, err = self._iterate(fn, p_t, self.options.tol, line_search=False)
            self.stats["fast_iters"] += k
            self.stats["continuation_solves"] += 1
            total += k
            if not ok:
                dt /= 2
                continue
            if t_try == 1.0:
                return True, total, err
            t = t_try
            point = (out[lay.y].copy(), out[lay.lam_g].copy(), out[lay.next_masks].copy())
            dt = min(2 * dt, 1.0 - t)
        return False, total, err

    def _backtrack(self, p, cur, cur_err, inp, out):
        """A shorter step along the Newton direction that lowers the KKT error; ``(err, point)`` or None.

        The direction from ``cur`` to the full step's point in ``out`` is the
        semismooth Newton direction of the KKT residual with the active set
        predicted at ``cur``, so the residual falls along it to first order;
        a full step that does not lower the error has overshot (far from the
        solution the active-set rule jumps between sets). Halving from 1/2,
        the first step with a sufficient decrease (Armijo, on the KKT error)
        becomes the next iterate, with the active set predicted there; if none
        does, the caller takes the full step (giving up instead sends solves
        to IPOPT that the full step would have finished).
        """
        lay, newton = self._steps.layout.residual, self._steps.layout.newton
        error_at, checksum_at = lay.error, lay.checksum
        r = self._steps.residual
        r_in = r.inp
        r_in[lay.p] = p
        direction = out[newton.state] - cur
        trial = r_in[lay.point]
        alpha = 0.5
        stats = self.stats
        for _ in range(self.LINE_SEARCH_TRIALS):
            np.multiply(direction, alpha, out=trial)
            trial += cur
            res = r()
            stats["line_search_trials"] += 1
            error = res.item(error_at)
            if error <= (1.0 - 1e-4 * alpha) * cur_err and math.isfinite(res.item(checksum_at)):
                inp[newton.y_lam_g] = trial[newton.y_lam_g]
                inp[newton.masks] = res[lay.next_masks]
                return error, trial.copy()
            alpha *= 0.5
        return None

    def _sensitivity_step(self, p, start) -> NlpResult | None:
        """The tangential predictor from the last Newton solve (see ``options.sensitivity``); None if it failed."""
        if not self._sensitivity_move(p):
            return None
        fn, _, _, _, out_lam_g, out_w, _, _, objective = self._sens_views
        self.stats["sensitivity_steps"] += 1
        self._last_lam_g = lam_g = out_lam_g.copy()
        w = out_w.copy()
        self._keep_origin(w, lam_g, p, self._sens_p_prev)
        # (positional: a keyword call costs as much as the rest of this line; fields in NlpResult's order)
        return NlpResult(w, lam_g, fn.out.item(objective), True, "Sensitivity_Step", 1, time.perf_counter() - start)

    def _sensitivity_move(self, p: np.ndarray) -> bool:
        """The sensitivity step's call at ``p``: True if it was taken (the carry moved on), False if it failed
        or moved further than ``sensitivity_max_step``. In the C layer (``options.native_loop``, compiled
        steps), else in Python: the same step, to the bit."""
        native = self._sens_native
        if native is False:
            native = self._sens_native = native_sensitivity(self._steps) if self.options.native_loop else None
        if native is not None:
            return native.run(p, self.options.sensitivity_max_step)
        fn, p_in, carry, out_carry, _, _, checksum, max_move, _ = self._sens_views
        p_in[...] = p
        try:
            out = fn()
        except RuntimeError:
            return False
        if not math.isfinite(out.item(checksum)) or out.item(max_move) > self.options.sensitivity_max_step:
            return False  # (a long move leaves the linearization: a Newton step instead)
        carry[...] = out_carry  # the next round moves on from here, from this p (now in p_prev)
        return True

    def _start_at_predictor(self, p: np.ndarray) -> bool:
        """Warm-start the Newton step at the rejected sensitivity step's point; False if it is not finite.

        A sensitivity step longer than ``sensitivity_max_step`` is not
        returned (its factors would be too old for the next rounds), but it
        is the tangential predictor: on the scaling line of eight vehicles
        with cameras it lands a hundred times closer to the new solution
        than the previous round's point it started from (median max-norm
        1.8e-3 against 0.15). The Newton solve replacing it starts there,
        with the active set the primal-dual rule predicts there (the
        residual function's masks: the predictor keeps the old active set,
        and its point says which bounds it crossed and which multipliers
        changed sign). The solve is the same as from the old point (one
        step accepted at ``rti_max_error``, else iterations to ``tol``)
        from a better start: fewer iterations, and no line search.
        """
        steps = self._steps
        r = steps.residual
        if r is None:  # (compiled only with the line search)
            return False
        lay, rlay, nlay = steps.layout.sensitivity, steps.layout.residual, steps.layout.newton
        state = steps.sensitivity.out[lay.out_state]
        r.inp[rlay.point] = state
        r.inp[rlay.p] = p
        res = r()
        if not math.isfinite(res[rlay.checksum]):
            return False
        y, p_in, lam_g_in, masks_in = self._newton_in
        y[...] = state[nlay.y]
        lam_g_in[...] = state[nlay.lam_g]
        p_in[...] = p
        masks_in[...] = res[rlay.next_masks]
        return True

    def _initial_masks(self, y, lam_g0, inp) -> None:
        """Active-set guess from a foreign (or no) warm start: nonzero multipliers, reached bounds."""
        prob, lay = self.problem, self._steps.layout.newton
        lam_g = np.zeros(prob.ng) if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        # Bound multipliers are not part of a foreign warm start: guess the bound activity from y.
        yu = y[prob.u_pos]
        near = 1e-6 * np.maximum(1.0, np.abs(prob.ubu))  # an interior-point solution stops just inside
        upx = yu >= prob.ubu - near
        lox = yu <= prob.lbu + near
        # (an interior-point warm start has tiny multipliers on inactive rows: threshold them)
        thr = 1e-6 * max(1.0, float(np.max(np.abs(lam_g), initial=0.0)))
        up = (lam_g > thr) & ~prob.eq
        lo = (lam_g < -thr) & ~prob.eq
        inp[lay.lam_g] = lam_g
        inp[lay.m_u] = ~(upx | lox)
        inp[lay.t_u] = np.where(upx, prob.ubu, np.where(lox, prob.lbu, 0.0))
        inp[lay.a_g] = prob.eq | up | lo
        inp[lay.t_g] = np.where(prob.eq, prob.lbg, np.where(up, prob.ubg, np.where(lo, prob.lbg, 0.0)))

    # -- the safety net --------------------------------------------------------

    def _ipopt(self, p, w0, lam_g0, start, it) -> NlpResult:
        """Hand the solve to the safety net (IPOPT by default) from the same warm start, counted."""
        return self._fallback.solve(p, w0, lam_g0, start, it)
