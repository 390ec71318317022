"""A fast exact backend: active-set (semismooth) Newton on the KKT system, code-generated.

Between negotiation rounds the local problem changes only in its *linear*
cost terms (the duals) and its warm start, so the previous primal-dual point
is almost the new one and the active set rarely changes. This backend runs
Newton's method on the full KKT conditions of the NLP (exact Lagrangian
Hessian, so quadratic convergence to the same local optimum as IPOPT), with the
active set of the inequalities predicted by the primal-dual rule
``active <=> lambda + c * (g - bound) > 0`` and re-predicted every iteration.
It stops when the KKT residuals are at the tolerance *and* the active set is
consistent, so the returned point satisfies the same KKT conditions IPOPT's
does. A solve that does not converge within ``max_iter`` iterations (or
produces non-finite numbers) is handed to IPOPT from the same warm start.

The package follows acados' separation of layers:

* description -- :mod:`.description`: the reduced problem (Theta in closed
  form) and its stage structure, as data;
* code generation -- :mod:`.riccati` (the looped Newton step and the
  residual function, with the convexification of :func:`.riccati.convexified`),
  :mod:`.sensitivity` (the sensitivity step), helpers :mod:`.stagewise`,
  :mod:`.blocks` and :mod:`.kkt_error`; :mod:`.compiled` compiles them and
  binds them to the buffers of :mod:`.buffers`;
* runtime -- :mod:`.solver`: :class:`NewtonKktSolver`, with its settings in
  :mod:`.options`;
* the general path -- :mod:`.general`: the full KKT system with sparse QR,
  for problems without the stage structure.

How the backend works, its globalization and what was measured: ``docs/fast-backend.md``.
"""

from controllers.backends.newton_kkt.options import NewtonKktOptions
from controllers.backends.newton_kkt.solver import NewtonKktSolver

__all__ = ["NewtonKktOptions", "NewtonKktSolver"]
