"""The centralized MPC (18): the baseline the distributed controller is judged against.

One NLP over all vehicles with the Laplacian cost (17) and the LOS
constraints hard. It needs every vehicle's state at once, so it stands for an
ideal, instantaneous, all-to-all link.
"""

from __future__ import annotations

import numpy as np

from controllers.agent import AgentCounters
from controllers.backends import make_solver
from controllers.ocp import centralized_problem, shift_knots
from controllers.problem import DockingProblem


class CentralizedMpc:
    """Solve (18) for all vehicles each control step, warm-started by shifting.

    Parameters
    ----------
    problem : DockingProblem
        The declared problem.
    backend : str
        Solver backend name.
    """

    def __init__(self, problem: DockingProblem, backend: str = "ipopt") -> None:
        self.problem = problem
        self.nlp = centralized_problem(problem)
        self.solver = make_solver(self.nlp, backend)
        self.counters = AgentCounters()
        N = problem.mpc.N
        self._U = {n: np.zeros((N, 3)) for n in problem.names}
        self._X = {n: np.tile(problem.initial_state(n), (N, 1)) for n in problem.names}
        self._lam_g = None
        self._step = 0

    def control(self, step: int, states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Inputs for every vehicle at ``step`` from the measured ``states``."""
        shift = step - self._step
        self._step = step
        if shift > 0:
            self._U = {n: shift_knots(u, shift) for n, u in self._U.items()}
            self._X = {n: shift_knots(x, shift) for n, x in self._X.items()}
        x0 = np.stack([np.asarray(states[n], dtype=float) for n in self.problem.names])
        p = self.nlp.pack({"x0": x0}, params=True)
        blocks = {f"{n}.U": self._U[n] for n in self.problem.names}
        blocks.update({f"{n}.X": self._X[n] for n in self.problem.names})
        result = self.solver.solve(p, self.nlp.pack(blocks), self._lam_g)
        if self.counters.record(result):
            for n in self.problem.names:
                self._U[n] = self.nlp.unpack(result.w, f"{n}.U")
                self._X[n] = self.nlp.unpack(result.w, f"{n}.X")
            self._lam_g = result.lam_g
        else:
            self._lam_g = None
        return {n: self._U[n][0].copy() for n in self.problem.names}

    def predicted_states(self, name: str) -> np.ndarray:
        return self._X[name].copy()
