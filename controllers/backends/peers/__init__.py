"""The fast backend's peers: structure-exploiting solvers of CasADi 3.8 on the same local problem (25).

Each peer is a backend (``controller.backend: fatrop`` works in a scenario
too) that solves the agent's local problem with a solver an engineer would try
first, set up as that solver is meant to be used:

* ``fatrop`` -- FATROP, the Riccati-based interior-point NLP solver for
  optimal control, on the stage form (its structure detection);
* ``sqp_hpipm`` -- CasADi's ``sqpmethod`` with HPIPM, the Riccati-based
  interior-point QP solver of acados, on the stage form;
* ``sqp_qpoases`` -- ``sqpmethod`` with qpOASES, the active-set QP solver,
  hot-started from its last QP, on the condensed form (states eliminated: a
  dense QP in the inputs, as acados hands qpOASES a fully condensed QP);
* ``sqp_qrqp`` -- ``sqpmethod`` with qrqp, CasADi's own active-set QP solver
  on sparse QR factorizations, on the stage form; ``sqp_qrqp_rti`` takes one
  SQP iteration in a negotiation round before the last (acados' ``SQP_RTI``)
  and iterates to the tolerance in the last, as ``newton_rti`` does.

FATROP and the qrqp peers are generated to C as a whole (solver runtime and
derivatives) and compiled; qpOASES has no code generation in CasADi, and
HPIPM's time is in the QP solver, which generation does not touch (both are
CasADi's plugins, derivatives in CasADi's virtual machine). Every call goes
through ``Function.buffer()``. Forms:
:mod:`.forms`; runtime, warm starts and the acceptance test: :mod:`.solver`.
Measured figures: ``docs/performance.md``.
"""

from __future__ import annotations

from dataclasses import replace

from controllers.backends.peers.solver import PeerSolver, PeerSpec

#: sqpmethod's settings shared by the SQP peers: converge as tightly as the reference, silently.
_SQP = {"print_header": False, "print_iteration": False, "print_status": False, "tol_pr": 1e-9, "tol_du": 1e-9,
        "max_iter": 50}
#: HPIPM's residual tolerances (stationarity, equalities, inequalities, complementarity): with its defaults
#: most solves miss the acceptance test's KKT tolerance; 1e-9 costs more time and passes no more of them
#: (docs/performance.md).
_HPIPM_TOL = {"res_g_max": 1e-8, "res_b_max": 1e-8, "res_d_max": 1e-8, "res_m_max": 1e-8}
#: One SQP iteration from the last point (acados' SQP_RTI), for the rounds before a step's last.
_RTI = {"max_iter": 1, "min_iter": 1}

PEERS: dict[str, PeerSpec] = {
    "fatrop": PeerSpec("fatrop", "stage", {"fatrop": {"print_level": 0, "tolerance": 1e-9, "mu_init": 1e-5}},
                       libraries=("fatrop", "blasfeo")),
    "sqp_hpipm": PeerSpec("sqpmethod", "stage", {**_SQP, "qpsol": "hpipm", "qpsol_options": {
                              "error_on_fail": False, "hpipm": {"mode": "robust", "iter_max": 50, **_HPIPM_TOL}}},
                          libraries=None),
    "sqp_qpoases": PeerSpec("sqpmethod", "condensed", {**_SQP, "qpsol": "qpoases",
                                                       "qpsol_options": {"printLevel": "none", "error_on_fail": False}},
                            libraries=None),
    "sqp_qrqp": PeerSpec("sqpmethod", "stage", {**_SQP, "qpsol": "qrqp",
                                                "qpsol_options": {"print_iter": False, "print_header": False,
                                                                  "print_info": False, "error_on_fail": False}},
                         libraries=()),
}
PEERS["sqp_qrqp_rti"] = replace(PEERS["sqp_qrqp"], rti_options=_RTI)

__all__ = ["PEERS", "PeerSolver", "PeerSpec"]
