"""A physical floor for one agent's round: the flops of one Riccati sweep of the local problem at this machine's FLOP rate.

The fast backend spends a few microseconds per agent and negotiation round on
the local problem (25) (``cosim bench``'s table). How far is that from what the
arithmetic costs? The Newton system of (25) is an LQ problem over the horizon:
its solution is one backward Riccati recursion and one forward pass (what the
fast backend's sensitivity step and, with the derivatives, its Newton step do).
:func:`riccati_sweep` states that sweep for dense stage matrices of the local
problem's sizes (N = 30 stages, 6 states, 3 inputs), as a stage function looped
over the horizon (``mapaccum``, as acados and the fast backend build theirs);
its flops are counted from CasADi's instruction list, exactly. Two rates turn
them into time, both measured in the same run:

* ``peak``: a ``matmul_n`` x ``matmul_n`` float64 matrix product through numpy's
  BLAS (OpenBLAS, on one core at this size), the best one core of this machine
  does on dense arithmetic; flops / peak is the floor;
* ``kernel``: the sweep itself, generated to C, compiled with the fast
  backend's flags and called through ctypes as the fast backend's steps are
  (:mod:`controllers.codegen`): what small-matrix code reaches here, one call
  included.

Imports of the library are at the top: this module is only imported by the
benchmark after its closed loops.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from controllers.codegen import CFunction, Codegen, compile_function

#: Arithmetic instructions of an SX function (everything but inputs, outputs and constants).
_NOT_FLOPS = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}


def flops(fun: ca.Function) -> int:
    """Number of arithmetic operations of an SX function (its instruction list, inputs, outputs and constants left out)."""
    return sum(fun.instruction_id(k) not in _NOT_FLOPS for k in range(fun.n_instructions()))


def _cholesky_solve(M: ca.SX, rhs: ca.SX) -> ca.SX:
    """``M^{-1} rhs`` by a Cholesky factorization written out (SX has no symbolic one that counts like LAPACK's)."""
    n = M.shape[0]
    L = ca.SX.zeros(n, n)
    for j in range(n):
        s = M[j, j] - sum(L[j, k] * L[j, k] for k in range(j))
        L[j, j] = ca.sqrt(s)
        for i in range(j + 1, n):
            L[i, j] = (M[i, j] - sum(L[i, k] * L[j, k] for k in range(j))) / L[j, j]
    Y = ca.SX.zeros(rhs.shape)
    for i in range(n):  # L Y = rhs
        Y[i, :] = (rhs[i, :] - sum(L[i, k] * Y[k, :] for k in range(i))) / L[i, i]
    X = ca.SX.zeros(rhs.shape)
    for i in reversed(range(n)):  # L' X = Y
        X[i, :] = (Y[i, :] - sum(L[k, i] * X[k, :] for k in range(i + 1, n))) / L[i, i]
    return X


def riccati_stages(nx: int, nu: int) -> tuple[ca.Function, ca.Function]:
    """The backward and forward stage of a Riccati sweep with dense stage data ``[A, B, Q, S, R, q, r, d]``.

    Backward: ``(P, p; data) -> (P_prev, p_prev; K, k)`` with
    ``Quu = R + B'PB``, ``Qux = S + B'PA``, ``K = -Quu^{-1} Qux``,
    ``P_prev = Q + A'PA + Qux'K`` (and the vector part). Forward:
    ``dx -> A dx + B (K dx + k) + d``.
    """
    A, B = ca.SX.sym("A", nx, nx), ca.SX.sym("B", nx, nu)
    Q, S, R = ca.SX.sym("Q", nx, nx), ca.SX.sym("S", nu, nx), ca.SX.sym("R", nu, nu)
    q, r, d = ca.SX.sym("q", nx), ca.SX.sym("r", nu), ca.SX.sym("d", nx)
    data = ca.vertcat(*[ca.vec(m) for m in (A, B, Q, S, R, q, r, d)])
    P, p = ca.SX.sym("P", nx, nx), ca.SX.sym("p", nx)
    PA, PB, s = P @ A, P @ B, P @ d + p
    Quu, Qux = R + B.T @ PB, S + B.T @ PA
    gains = _cholesky_solve(Quu, ca.horzcat(Qux, r + B.T @ s))
    K, k = -gains[:, :nx], -gains[:, nx]
    P_prev = Q + A.T @ PA + Qux.T @ K
    p_prev = q + A.T @ s + Qux.T @ k
    V = ca.vertcat(ca.vec(P), p)
    backward = ca.Function("riccati_bwd", [V, data], [ca.vertcat(ca.vec(P_prev), p_prev), ca.vertcat(ca.vec(K), k)])
    dx, KK = ca.SX.sym("dx", nx), ca.SX.sym("Kk", nu * nx + nu)
    du = ca.reshape(KK[:nu * nx], nu, nx) @ dx + KK[nu * nx:]
    forward = ca.Function("riccati_fwd", [dx, ca.vertcat(data, KK)], [A @ dx + B @ du + d])
    return backward, forward


def riccati_sweep(N: int, nx: int, nu: int) -> tuple[ca.Function, int]:
    """One Riccati sweep over ``N`` stages as one flat-in, flat-out function, and its flops.

    Input: the stage data column by column, the terminal ``(vec P_N, p_N)``
    and ``dx_0``; output: the states of the forward pass.
    """
    backward, forward = riccati_stages(nx, nu)
    n_data = backward.size1_in(1)
    n_v = nx * nx + nx
    IN = ca.MX.sym("in", N * n_data + n_v + nx)
    data = ca.reshape(IN[:N * n_data], n_data, N)
    VN, dx0 = IN[N * n_data:N * n_data + n_v], IN[N * n_data + n_v:]
    rev = list(range(N - 1, -1, -1))
    _, gains = backward.mapaccum("riccati_bwd_loop", N)(VN, data[:, rev])
    xs = forward.mapaccum("riccati_fwd_loop", N)(dx0, ca.vertcat(data, gains[:, rev]))
    sweep = ca.Function("riccati_sweep", [IN], [ca.vec(xs)])
    return sweep, N * (flops(backward) + flops(forward))


def matmul_gflops(n: int, products: int = 200, batches: int = 25) -> float:
    """Float64 ``n x n`` matrix products through numpy's BLAS, in GFLOP/s (2 n^3 flops each): the best of ``batches``.

    Below OpenBLAS's threading threshold (about 64^3 multiply-adds) a
    product runs on one core, the share of the machine an agent has; the best
    batch is the one least disturbed by other jobs on the host.
    """
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    out = np.empty((n, n))
    np.matmul(a, b, out=out)  # (warm)
    best = np.inf
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(products):
            np.matmul(a, b, out=out)
        best = min(best, (time.perf_counter() - t0) / products)
    return 2.0 * n**3 / best / 1e9


def kernel_us(sweep: ca.Function, N: int, nx: int, nu: int, codegen: Codegen = Codegen(), calls: int = 2000) -> float:
    """The best of 5 batches of ``calls`` calls of the compiled ``sweep``, per call [us], ctypes call included."""
    fn = CFunction(compile_function(sweep, "riccati_floor", codegen), "riccati_sweep", sweep.size1_in(0),
                   sweep.size1_out(0))
    fn.inp[:] = stable_lq_data(N, nx, nu)
    fn.ready()
    if not np.isfinite(fn()).all():
        raise RuntimeError("riccati floor: the sweep's timing data gave non-finite numbers")
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        batches.append((time.perf_counter() - t0) / calls * 1e6)
    return float(min(batches))


def stable_lq_data(N: int, nx: int, nu: int) -> np.ndarray:
    """The sweep's input for a stable LQ problem: ``A = 0.9 I + noise``, identity costs, small vectors.

    The timing does not depend on the values, but it must stay finite (a
    diverging recursion would run on inf and NaN): with these the recursion
    converges to the LQR solution.
    """
    rng = np.random.default_rng(0)
    cols = []
    for _ in range(N):
        blocks = (0.9 * np.eye(nx) + 0.01 * rng.standard_normal((nx, nx)), 0.1 * rng.standard_normal((nx, nu)),
                  np.eye(nx), np.zeros((nu, nx)), np.eye(nu), 0.1 * rng.standard_normal(nx),
                  0.1 * rng.standard_normal(nu), 0.01 * rng.standard_normal(nx))
        cols.append(np.concatenate([b.ravel(order="F") for b in blocks]))  # (CasADi's vec: column-major)
    terminal = np.concatenate([np.eye(nx).ravel(order="F"), np.zeros(nx)])
    return np.concatenate([*cols, terminal, np.ones(nx)])


def measure_floor(fast_round_us: dict[str, float], N: int = 30, nx: int = 6, nu: int = 3, matmul_n: int = 60) -> dict:
    """The floor of one agent's round, and the fast backend's per-round time against it.

    Parameters
    ----------
    fast_round_us : dict
        Per scenario, the fast backend's time per agent and round [us] (its step p50 over the solves in a step).
    N, nx, nu : int
        The local problem's horizon, states and inputs.
    matmul_n : int
        Size of the matrix product that measures the peak rate.
    """
    sweep, n_flops = riccati_sweep(N, nx, nu)
    peak = matmul_gflops(matmul_n)
    us = kernel_us(sweep, N, nx, nu)
    return {"N": N, "nx": nx, "nu": nu, "sweep_flops": n_flops, "matmul_n": matmul_n, "peak_gflops": peak,
            "floor_us": n_flops / (peak * 1e3), "kernel_us": us, "kernel_gflops": n_flops / (us * 1e3),
            "fast_round_us": dict(fast_round_us)}
