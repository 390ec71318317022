"""The floor of ``cosim bench`` (``cosim.bench.floor``): flops counted exactly, and the sweep they count solves the LQ problem.

The sweep is checked against an independent solution of the same LQ problem:
its KKT system, assembled and solved densely with numpy. No timing assertions.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cosim.bench.floor import flops, riccati_stages, riccati_sweep, stable_lq_data


def test_flops_counts_the_arithmetic_of_an_sx_function_and_nothing_else():
    x = ca.SX.sym("x", 3)
    assert flops(ca.Function("f", [x], [x[0] * x[1] + ca.sin(x[2])])) == 3  # mul, sin, add
    assert flops(ca.Function("g", [x], [x, 2.0 * x[0]])) == 1  # copies and constants are free


def _stages(data: np.ndarray, N: int, nx: int, nu: int) -> list[dict]:
    """The stage matrices packed in ``data`` (CasADi's column-major vec), as ``riccati_stages`` reads them."""
    shapes = {"A": (nx, nx), "B": (nx, nu), "Q": (nx, nx), "S": (nu, nx), "R": (nu, nu), "q": (nx,), "r": (nu,),
              "d": (nx,)}
    size = sum(int(np.prod(s)) for s in shapes.values())
    out = []
    for k in range(N):
        col, at, stage = data[k * size:(k + 1) * size], 0, {}
        for name, shape in shapes.items():
            n = int(np.prod(shape))
            stage[name] = col[at:at + n].reshape(shape, order="F")
            at += n
        out.append(stage)
    return out


def _lq_by_kkt(stages: list[dict], P_N: np.ndarray, p_N: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """States x_1..x_N of the LQ problem's solution from its KKT system, unknowns (u_0, x_1, u_1, ..., x_N)."""
    N, nx, nu = len(stages), x0.size, stages[0]["R"].shape[0]
    n = N * (nx + nu)
    u_at = lambda k: slice(k * (nu + nx), k * (nu + nx) + nu)  # noqa: E731
    x_at = lambda k: slice((k - 1) * (nu + nx) + nu, k * (nu + nx))  # noqa: E731  (x_k, k >= 1)
    H, h = np.zeros((n, n)), np.zeros(n)
    C, c = np.zeros((N * nx, n)), np.zeros(N * nx)
    for k, s in enumerate(stages):
        u = u_at(k)
        H[u, u] += s["R"]
        h[u] += s["r"]
        if k == 0:
            h[u] += s["S"] @ x0
        else:
            x = x_at(k)
            H[x, x] += s["Q"]
            H[u, x] += s["S"]
            H[x, u] += s["S"].T
            h[x] += s["q"]
        rows = slice(k * nx, (k + 1) * nx)  # x_{k+1} - A x_k - B u_k = d
        C[rows, x_at(k + 1)] = np.eye(nx)
        C[rows, u] = -s["B"]
        if k == 0:
            c[rows] = s["d"] + s["A"] @ x0
        else:
            C[rows, x_at(k)] = -s["A"]
            c[rows] = s["d"]
    H[x_at(N), x_at(N)] += P_N
    h[x_at(N)] += p_N
    kkt = np.block([[H, C.T], [C, np.zeros((N * nx, N * nx))]])
    z = np.linalg.solve(kkt, np.concatenate([-h, c]))[:n]
    return np.stack([z[x_at(k)] for k in range(1, N + 1)])


@pytest.mark.parametrize("N, nx, nu", [(4, 2, 1), (30, 6, 3)])
def test_the_sweep_whose_flops_are_the_floor_solves_the_lq_problem(N, nx, nu):
    sweep, n_flops = riccati_sweep(N, nx, nu)
    data = stable_lq_data(N, nx, nu)
    states = np.asarray(sweep(data)).reshape(N, nx)  # (x_1 .. x_N, one column each)
    stage_size = riccati_stages(nx, nu)[0].size1_in(1)
    terminal = data[N * stage_size:]
    P_N, p_N, x0 = terminal[:nx * nx].reshape(nx, nx, order="F"), terminal[nx * nx:nx * nx + nx], terminal[-nx:]
    expected = _lq_by_kkt(_stages(data, N, nx, nu), P_N, p_N, x0)
    np.testing.assert_allclose(states, expected, rtol=1e-9, atol=1e-11)
    backward, forward = riccati_stages(nx, nu)
    assert n_flops == N * (flops(backward) + flops(forward)) > N * nx**3  # (at least the A'PA of each stage)
