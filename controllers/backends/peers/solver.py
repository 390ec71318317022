"""The runtime every peer shares: a CasADi solver on a :class:`~.forms.PeerForm`, warm-started, one buffered call a solve.

A peer's solve is one CasADi function, ``peer_solve``: the solver plugin
(``nlpsol``) on the form with its bounds built in, then the KKT error of the
returned point and the point in the Nlp's layout. Where the plugin supports
CasADi's code generation the whole function -- the solver's own C runtime,
the derivatives, the mapping -- is generated to C, compiled with gcc
(:mod:`controllers.codegen`, cached on disk) and loaded with
``casadi.external``; otherwise CasADi evaluates it. Either way it is called
through ``Function.buffer()`` on preallocated arrays (a fraction of a
microsecond of call overhead, against about 30 µs for a Python call with
keyword arguments).

Warm starts are the fast backend's: the primal point the agent gives, and
the multipliers of the solver's own last solve (all of them: rows,
bounds and the initial-state rows) when the agent hands back that solve's
``lam_g``; from a foreign warm start the rows' multipliers it carries.

Every solve is judged by the same test: the KKT error of the returned point
(:func:`kkt_error`: scaled stationarity, infeasibility, complementarity) at
most ``accept_tol``. A solve that misses it is handed to IPOPT from the same
warm start and counted in ``fallbacks``, as the fast backend's are.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from controllers.backends.base import Fallback, NlpResult
from controllers.backends.ipopt import IpoptSolver
from controllers.backends.newton_kkt.description import reduced_problem
from controllers.backends.newton_kkt.kkt_error import dual_scale, side_errors
from controllers.backends.peers.forms import PeerForm, condensed_form, stage_form
from controllers.codegen import Codegen, compile_function, wait_compiled
from controllers.errors import ControllerConfigError
from controllers.ocp import Nlp

#: gcc flags of the generated peers: -O1, not the fast backend's -O3. A generated solver is long straight-line
#: code (derivatives over the whole horizon) that -O3 compiles over twice as long for a slightly faster solve
#: (docs/performance.md); the solver's own factorizations are in its library, compiled already.
PEER_CODEGEN = Codegen(cflags=("-O1", "-march=native"))


@dataclass(frozen=True)
class PeerSpec:
    """One peer: which CasADi solver, on which form, with which settings.

    Parameters
    ----------
    plugin : str
        The ``nlpsol`` plugin (``"fatrop"``, ``"sqpmethod"``).
    form : str
        ``"stage"`` (:func:`~.forms.stage_form`) or ``"condensed"`` (:func:`~.forms.condensed_form`).
    options : dict
        The plugin's options (the form's ``equality`` flags are added for FATROP).
    libraries : tuple of str or None
        Libraries of CasADi's wheel the generated code links (``()``: none);
        None where the plugin has no code generation (then CasADi evaluates it).
    rti_options : dict or None
        Options of the real-time iteration variant for intermediate rounds
        (acados' ``SQP_RTI``: one SQP iteration from the last point); None: every
        round is solved to the tolerance.
    """

    plugin: str
    form: str
    options: dict = field(default_factory=dict)
    libraries: tuple[str, ...] | None = ()
    rti_options: dict | None = None


class PeerSolver:
    """A peer backend (see the module docstring) for an agent's local problem.

    Parameters
    ----------
    nlp : Nlp
        A local problem of :func:`controllers.ocp.local_problem` (blocks U, X, Theta).
    spec : PeerSpec
        The solver, its form and settings.
    name : str
        The registry name (cache tag of the generated code, messages).
    codegen : Codegen
        Cache and compiler flags (:data:`PEER_CODEGEN` by default).
    accept_tol : float
        Largest KKT error of an accepted converged solve.
    rti_max_error : float
        Largest KKT error of an accepted real-time iteration (as ``newton_rti``'s
        ``rti_max_error``); above it the round is solved to the tolerance.

    Attributes
    ----------
    form : PeerForm
        The problem as the solver sees it.
    stats : dict
        ``full_solves`` and ``rti_steps`` taken.

    Raises
    ------
    ControllerConfigError
        If ``nlp`` is no local problem, or the plugin is not in this CasADi build.
    """

    def __init__(self, nlp: Nlp, spec: PeerSpec, name: str = "peer", codegen: Codegen = PEER_CODEGEN,
                 accept_tol: float = 1e-6, rti_max_error: float = 1e-3) -> None:
        if not {"U", "X", "Theta"} <= nlp.layout.keys():
            raise ControllerConfigError(f"controller.backend: {name} solves the distributed local problem (25) only; "
                                        "use backend ipopt with controller.mode centralized")
        if not ca.has_nlpsol(spec.plugin):
            raise ControllerConfigError(f"controller.backend: {name} needs CasADi's {spec.plugin!r} plugin, "
                                        "which this CasADi build does not have")
        self.nlp, self.spec, self.name = nlp, spec, name
        self.accept_tol, self.rti_max_error = accept_tol, rti_max_error
        problem = reduced_problem(nlp)
        self.form: PeerForm = stage_form(problem) if spec.form == "stage" else condensed_form(problem)
        self._layout = _OutputLayout.of(self.form, nlp)
        self._fallback = Fallback(nlp, IpoptSolver, "ipopt")
        self.stats = {"full_solves": 0, "rti_steps": 0}
        form = self.form
        n_in = 2 * form.nx + form.p.shape[0] + form.ng
        self._inp = np.zeros(n_in)
        self._out = np.zeros(self._layout.size)
        # (views of the input buffer: the warm start is written in place)
        o = np.cumsum([0, form.nx, form.p.shape[0], form.nx, form.ng])
        self._in_x, self._in_p, self._in_lam_x, self._in_lam_g = (self._inp[a:b] for a, b in zip(o[:-1], o[1:]))
        self._last_lam_g = None  # lam_g of our last result: its identity tells our own warm start
        self._last_duals = np.zeros(form.nx + form.ng)  # (lam_x, lam_g) of the form at our last solve
        tag = f"peer_{name}_{form.nx}_{form.ng}"
        buffers = (self._inp, self._out)
        self._calls = {False: _Compiled(self._function(spec.options), tag, spec.libraries, codegen, *buffers)}
        if spec.rti_options is not None:
            rti = self._function({**spec.options, **spec.rti_options})
            self._calls[True] = _Compiled(rti, tag + "_rti", spec.libraries, codegen, *buffers)

    @property
    def fallbacks(self) -> int:
        """Solves handed to IPOPT."""
        return self._fallback.count

    def _function(self, options: dict) -> ca.Function:
        """``peer_solve``: flat ``[x0, p, lam_x0, lam_g0]`` to the flat output of :class:`_OutputLayout`."""
        form = self.form
        opts = {"expand": True, "print_time": False, "error_on_fail": False, **options}
        if self.spec.plugin == "fatrop":
            opts.update(structure_detection="auto", equality=form.equality)
        solver = ca.nlpsol(f"{self.name}_nlpsol", self.spec.plugin, {"x": form.x, "p": form.p, "f": form.f, "g": form.g},
                           opts)
        x0, p, lam_x0, lam_g0 = (ca.MX.sym(s, n) for s, n in (("x0", form.nx), ("p", form.p.shape[0]),
                                                              ("lam_x0", form.nx), ("lam_g0", form.ng)))
        sol = solver(x0=x0, p=p, lbx=form.lbx, ubx=form.ubx, lbg=form.lbg, ubg=form.ubg, lam_x0=lam_x0, lam_g0=lam_g0)
        w, lam_nlp = form.nlp_solution(sol["x"], sol["lam_g"], p)
        err = nlp_kkt_function(self.nlp)(w, lam_nlp, p)
        out = ca.vertcat(sol["x"], sol["lam_x"], sol["lam_g"], sol["f"], err, w, lam_nlp)
        return ca.Function("peer_solve", [ca.vertcat(x0, p, lam_x0, lam_g0)], [out])

    # -- NlpSolver -------------------------------------------------------------

    def ready(self) -> None:
        """Wait for the compiler (if the peer is generated) and load the solver."""
        for call in self._calls.values():
            call.ready()

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              intermediate: bool = False) -> NlpResult:
        """Solve from the warm start; ``intermediate`` takes the real-time iteration where the peer has one."""
        start = time.perf_counter()
        p = np.asarray(p, dtype=float)
        self._in_p[:] = p
        self.form.primal_start(w0, p, self._in_x)
        own = lam_g0 is not None and lam_g0 is self._last_lam_g
        rti = intermediate and own and True in self._calls
        if own:
            self._in_lam_x[:] = self._last_duals[:self.form.nx]
            self._in_lam_g[:] = self._last_duals[self.form.nx:]
        else:
            self._in_lam_x[:] = 0.0
            self.form.dual_start(lam_g0, self._in_lam_g)
        if rti:
            result = self._call(True, p, self.rti_max_error, start, "Real_Time_Iteration")
            if result is not None:
                self.stats["rti_steps"] += 1
                return result
            self.form.primal_start(w0, p, self._in_x)  # (the input buffer is intact: only the output was written)
        self.stats["full_solves"] += 1
        result = self._call(False, p, self.accept_tol, start, "Solve_Succeeded")
        if result is not None:
            return result
        self._last_lam_g = None
        return self._fallback.solve(p, w0, lam_g0, start, 1)

    def _call(self, rti: bool, p: np.ndarray, accept: float, start: float, status: str) -> NlpResult | None:
        """One call of the solver; its result if the KKT error is at most ``accept``, else None."""
        try:
            self._calls[rti]()
        except RuntimeError:
            return None
        out, lay = self._out, self._layout
        err = out[lay.error]
        if not (err <= accept and np.isfinite(out[lay.w]).all()):
            return None
        self._last_duals[:] = out[lay.duals]
        self._last_lam_g = lam_g = out[lay.lam_g_nlp].copy()
        return NlpResult(out[lay.w].copy(), lam_g, float(out[lay.objective]), True, status, 1,
                         time.perf_counter() - start, float(err))


@dataclass(frozen=True)
class _OutputLayout:
    """Where each quantity sits in ``peer_solve``'s flat output."""

    x: slice
    duals: slice  # the form's (lam_x, lam_g)
    objective: int
    error: int
    w: slice
    lam_g_nlp: slice
    size: int

    @classmethod
    def of(cls, form: PeerForm, nlp: Nlp) -> "_OutputLayout":
        nx, ng, nw, ng_nlp = form.nx, form.ng, nlp.w.shape[0], nlp.g.shape[0]
        o = np.cumsum([0, nx, nx + ng, 1, 1, nw, ng_nlp])
        return cls(slice(o[0], o[1]), slice(o[1], o[2]), int(o[2]), int(o[3]), slice(o[4], o[5]), slice(o[5], o[6]),
                   int(o[6]))


class _Compiled:
    """``peer_solve`` on the buffers ``inp`` and ``out``: generated and compiled in the background, or CasADi's own.

    ``libraries`` None: CasADi evaluates the function (no code generation).
    """

    def __init__(self, fun: ca.Function, tag: str, libraries: tuple[str, ...] | None, codegen: Codegen,
                 inp: np.ndarray, out: np.ndarray) -> None:
        self._fun = fun
        self._pending = None if libraries is None else compile_function(fun, tag, codegen.linking(*libraries))
        self._inp, self._out = inp, out
        self._trigger = None

    def ready(self) -> None:
        """Load the function (waiting for gcc) and point its buffer at the arrays."""
        if self._trigger is not None:
            return
        if self._pending is not None:
            self._fun = ca.external("peer_solve", str(wait_compiled(*self._pending)))
        self._buffer, self._trigger = self._fun.buffer()  # (the buffer keeps the function alive)
        self._buffer.set_arg(0, memoryview(self._inp))
        self._buffer.set_res(0, memoryview(self._out))

    def __call__(self) -> None:
        if self._trigger is None:
            self.ready()
        self._trigger()
        if self._buffer.ret() != 0:
            raise RuntimeError("peer_solve failed")


def nlp_kkt_function(nlp: Nlp) -> ca.Function:
    """``(w, lam_g, p) -> error``: the KKT error of a point of the Nlp, the same test for every form.

    The max of the scaled stationarity, the infeasibility and the
    complementarity, as the fast backend's stopping test (stationarity scaled as
    IPOPT scales its dual infeasibility,
    :func:`~controllers.backends.newton_kkt.kkt_error.dual_scale`). The bound
    multipliers are the ones stationarity implies, ``lam_w = -(grad f + J'
    lam_g)``: zero on unbounded variables, and on bounded ones of the bound's
    sign where it is reached and zero off it (CasADi's convention: positive at
    an upper bound).
    """
    w, p = nlp.w, nlp.p
    lam_g = ca.SX.sym("lam_g", nlp.g.shape[0])
    lam_w = -(ca.gradient(nlp.f, w) + ca.jacobian(nlp.g, w).T @ lam_g)
    bounded = np.isfinite(nlp.lbw) | np.isfinite(nlp.ubw)
    terms = [ca.mmax(ca.fabs(lam_w[np.flatnonzero(~bounded).tolist()])) / dual_scale(lam_g, nlp.g.shape[0])]
    for v, lam, lb, ub, rows in ((nlp.g, lam_g, nlp.lbg, nlp.ubg, range(nlp.g.shape[0])),
                                 (w, lam_w, nlp.lbw, nlp.ubw, np.flatnonzero(bounded))):
        for i in rows:
            terms += [ca.fabs(v[i] - lb[i])] if lb[i] == ub[i] else side_errors(v[i], lam[i], float(lb[i]), float(ub[i]))
    return ca.Function("kkt_error", [w, lam_g, p], [ca.mmax(ca.vertcat(*terms))])
