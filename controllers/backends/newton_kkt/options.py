"""The settings of :class:`~controllers.backends.newton_kkt.NewtonKktSolver`."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.codegen import Codegen


@dataclass(frozen=True)
class NewtonKktOptions:
    """How the Newton-KKT backend solves; every field is also a keyword of ``NewtonKktSolver(nlp, ...)``.

    Parameters
    ----------
    tol : float
        Tolerance on the scaled stationarity, the feasibility and the
        complementarity residuals (the stopping test of every solve that is
        not a real-time or sensitivity step).
    max_iter : int
        Newton iterations before the solve is handed to IPOPT. A backtracked
        solve needs more iterations than a full-step one, hence more than the
        handful a warm-started solve takes.
    linsol : str
        CasADi linear solver for the KKT system of the general path (``"qr"`` or ``"ldl"``).
    compile : bool
        Generate C and compile it with gcc; else CasADi's virtual machine
        evaluates the same functions (slow, but no compiler needed).
    rti : bool
        Real-time iteration for intermediate solves (``solve(..., intermediate=True)``,
        the negotiation rounds before the last): one Newton step from the
        previous solution, returned with its KKT error, like acados'
        ``SQP_RTI``. Final solves and cold starts iterate to ``tol`` as usual;
        a step that leaves the KKT error above ``rti_max_error`` iterates on
        (see ``rti_converge_fully``).
    rti_max_error : float
        KKT error above which an intermediate step keeps iterating.
    rti_converge_fully : bool
        An intermediate step whose first Newton step misses ``rti_max_error``
        iterates on to ``tol`` (True), or only until an iterate is within
        ``rti_max_error`` (False: the same test as the first step's; on the
        scaling line with cameras 10 % fewer Newton iterations at eight
        vehicles, 7 % at sixteen; ``docs/performance.md``).
    sensitivity : bool
        With ``rti``: an intermediate solve after an intermediate Newton solve
        of the same control step (same x0, our own warm start) takes the
        parametric sensitivity step of that Newton solve's factorization
        instead (the tangential predictor: the duals moved, the linearization
        and the active set are kept). Its KKT error is not measured
        (``kkt_error`` None); the final solve iterates to ``tol``.
    sensitivity_max_step : float
        Largest move (max-norm over the decision variables) a sensitivity step
        may make; a longer one leaves the region where the linearization holds
        and is replaced by a Newton step.
    start_at_predictor : bool
        A Newton solve that replaces a rejected sensitivity step starts from
        that step's point (the tangential predictor), with the active set
        predicted there, instead of from the previous round's point.
    riccati : bool
        Take the Riccati path when the problem has its stage structure (the
        local problems do). False: always the general path, the full KKT
        system with sparse QR (slower, and without ``rti``/``sensitivity``).
    line_search : bool
        The non-monotone line search on the KKT error (Riccati path only).
    line_search_max_error : float
        KKT error of the current iterate above which the line search does not
        backtrack (the full step is taken). From an iterate that far off (a
        Newton step blew up: 1e5 to 1e57 on the scaling line of sixteen
        vehicles with cameras) the accepted steps are 1/16 to 1/4096 long and
        the solve crawls for tens of iterations; full steps leave such a point
        in a few. On that line 100 takes 55 % fewer residual evaluations and
        6 % fewer Newton iterations, with the same closed loop (1e-10 m).
    native_loop : bool
        Run the Newton iterations and the line search of compiled steps in the
        C layer (:mod:`.native`); False: the same iterations in Python, which
        a generated function evaluated by CasADi's virtual machine always takes.
        The solves are the same to the bit.
    codegen : Codegen
        Cache directory and gcc flags of the generated code.

    Notes
    -----
    The defaults, and the measurements behind them, are discussed in
    ``docs/fast-backend.md``.
    """

    tol: float = 1e-9
    max_iter: int = 40
    linsol: str = "qr"
    compile: bool = True
    rti: bool = False
    rti_max_error: float = 1e-3
    rti_converge_fully: bool = False
    sensitivity: bool = False
    sensitivity_max_step: float = 0.02
    start_at_predictor: bool = True
    riccati: bool = True
    line_search: bool = True
    line_search_max_error: float = 100.0
    native_loop: bool = True
    codegen: Codegen = Codegen()
