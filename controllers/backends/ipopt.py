"""The reference backend: IPOPT through CasADi ``nlpsol`` (what the paper used)."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from controllers.backends.base import NlpResult
from controllers.ocp import Nlp

IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-10,
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.max_iter": 200,
    # Warm starts from the previous round: keep the iterate close to it.
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-3,
    "print_time": False,
    "expand": True,
}


class IpoptSolver:
    """IPOPT on the SX-expanded NLP, warm-started from the previous solution."""

    def __init__(self, nlp: Nlp, options: dict | None = None) -> None:
        self.nlp = nlp
        opts = dict(IPOPT_OPTIONS)
        opts.update(options or {})
        self._solver = ca.nlpsol("local_ipopt", "ipopt", {"x": nlp.w, "p": nlp.p, "f": nlp.f, "g": nlp.g}, opts)

    def ready(self) -> None:
        """Nothing to wait for: the solver is built in the constructor."""

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              intermediate: bool = False) -> NlpResult:
        """Solve to convergence (``intermediate`` is ignored: the reference is always exact)."""
        args = dict(x0=w0, p=p, lbx=self.nlp.lbw, ubx=self.nlp.ubw, lbg=self.nlp.lbg, ubg=self.nlp.ubg)
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        start = time.perf_counter()
        try:
            sol = self._solver(**args)
        except RuntimeError as exc:  # CasADi raises on NaN in the evaluation, not a status
            return NlpResult(np.asarray(w0, dtype=float), np.zeros(self.nlp.g.shape[0]), float("nan"), False,
                             f"error: {exc}", 0, time.perf_counter() - start)
        elapsed = time.perf_counter() - start
        stats = self._solver.stats()
        w = np.asarray(sol["x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        return NlpResult(
            w=w,
            lam_g=lam_g,
            objective=float(sol["f"]),
            success=bool(stats.get("success", False)) and bool(np.isfinite(w).all() and np.isfinite(lam_g).all()),
            status=str(stats.get("return_status", "")),
            iterations=int(stats.get("iter_count", 0)),
            solve_time_s=elapsed,
        )
