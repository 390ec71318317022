"""One agent's per-round dual algebra, compiled: steps (27) and (28), then the cost terms of (24).

What an agent computes between two solves is small — a few sines, products
and maxima per knot — but in numpy it is some forty array operations of about
a microsecond each, as long as the Newton step itself. :class:`DualRound`
states it once with the functions of :mod:`controllers.duals` (the same ones
the numpy reference uses, with ``xp=casadi``), generates C for it and calls it
through :mod:`controllers.codegen`: one call per round.

The agent fills the input views (its own latest trajectory, each neighbour's
newest one with a ``heard`` flag, the current duals) and gets the next
problem's linear cost terms back; the duals are updated in place.

Each neighbour's terms take their own step: ``kappa * s_j`` and ``gamma * s_j``
with ``s_j`` the neighbour's *step scale* (0: no step with its data). Algorithm
1 steps every heard neighbour with ``s_j = 1``; a delay-tolerant negotiation
steps only the neighbours whose data is fresh, scaled with the time since their
last step. That is a second compiled function on the same buffers: Algorithm
1's own function stays a graph of its own (gcc fuses multiply-adds differently
in another expression graph, which would change its last bits).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.codegen import CFunction, Codegen, compile_function
from controllers.duals import los_linear_cost, update_consensus_dual, update_los_dual
from controllers.model import NX
from controllers.problem import Camera


class _Layout:
    """Named row-major (rows, cols) blocks of one flat vector, and their SX symbols."""

    def __init__(self) -> None:
        self.slices: dict = {}
        self.shapes: dict = {}
        self.parts: list[ca.SX] = []
        self.size = 0

    def symbol(self, key, rows: int, cols: int, name: str) -> ca.SX:
        sym = ca.SX.sym(name, cols, rows)  # vec() of the transpose is the row-major layout of numpy
        self.add(key, sym.T)
        return sym.T

    def add(self, key, expr: ca.SX) -> None:
        rows, cols = expr.shape
        self.slices[key] = slice(self.size, self.size + rows * cols)
        self.shapes[key] = (rows, cols)
        self.parts.append(ca.vec(expr.T))
        self.size += rows * cols

    def view(self, buffer: np.ndarray, key) -> np.ndarray:
        return buffer[self.slices[key]].reshape(self.shapes[key])


class DualRound:
    """The dual updates and next cost terms of agent ``name``, as one compiled function.

    Parameters
    ----------
    name : str
        The agent's vehicle.
    N : int
        Horizon (knots 1..N).
    step_sizes : (float, float)
        kappa and gamma, the step sizes of (27) and (28).
    neighbours : tuple of str
        The agent's neighbours in the graph.
    cameras : tuple of Camera
        Cameras on the agent's edges (it observes with them, or is their target).
    edges : tuple of (str, str)
        The agent's edges, (predecessor, successor).
    codegen : Codegen
        Where the generated C is cached.
    scaled_steps : bool
        Also compile the steps with a scale per neighbour (``scales`` of :meth:`__call__`).
    cone_margins : bool
        Tighten the inter-vehicle cones by a margin per neighbour (input views ``cone_margin``).

    Attributes
    ----------
    own_states : ndarray (N, NX)
        Input view: the agent's latest predicted states, knots 1..N.
    own_eta, own_theta : ndarray (N, 3)
        Input views: the pose columns of ``own_states``, and the consensus sequence.
    own_plan : ndarray (N * (NX + 3),)
        Input view: ``own_states`` and ``own_theta`` flat, one after the other.
    neighbour_eta, neighbour_theta : dict of ndarray (N, 3)
        Input views: each neighbour's newest data, aligned to the current step.
    heard : dict of ndarray (1,)
        Input views: 1.0 if the neighbour's data above is valid, else 0.0.
    step_scale : dict of ndarray (1,)
        Input views: the multiplier of kappa and gamma for the neighbour's terms
        (set by :meth:`__call__`).
    cone_margin : dict of ndarray (1,)
        Input views (with ``cone_margins``; else empty): the tightening [rad]
        of the cones priced with the neighbour's data.
    lam, mu : dict of ndarray
        The duals per camera (N, 2) and per edge (N, 3); updated in place.
    all_duals : ndarray
        The same duals flat, one after the other: ``lam`` then ``mu``, in their order.
    """

    def __init__(self, name: str, N: int, step_sizes: tuple[float, float], neighbours: tuple[str, ...],
                 cameras: tuple[Camera, ...], edges: tuple[tuple[str, str], ...], codegen: Codegen = Codegen(),
                 scaled_steps: bool = False, cone_margins: bool = False) -> None:
        ins = _Layout()
        # (the whole state trajectory, not its pose columns: the agent's copy is then contiguous)
        own = (ins.symbol("own_states", N, NX, "x")[:, :3], ins.symbol("own_theta", N, 3, "theta"))
        data = {}
        for j in neighbours:
            data[j] = (ins.symbol(("eta", j), N, 3, f"eta_{j}"), ins.symbol(("theta", j), N, 3, f"theta_{j}"),
                       ins.symbol(("heard", j), 1, 1, f"heard_{j}"))
        duals = ({c.name: ins.symbol(("lam", c.name), N, 2, f"lam_{c.name}") for c in cameras},
                 {e: ins.symbol(("mu", e), N, 3, f"mu_{e[0]}_{e[1]}") for e in edges})
        update = ins.symbol("update", 1, 1, "update")
        # (inputs added later go after the earlier ones: step scales, cone margins, then kappa and gamma)
        steps = {j: ins.symbol(("step", j), 1, 1, f"step_{j}") for j in neighbours}
        # (cone margins only when asked)
        margins = {j: ins.symbol(("margin", j), 1, 1, f"margin_{j}") for j in neighbours} if cone_margins else None
        # (kappa and gamma are inputs, not constants of the code: runs that differ only in them, as a tuning's
        # trials do, share one compiled library)
        sizes = (ins.symbol("kappa", 1, 1, "kappa"), ins.symbol("gamma", 1, 1, "gamma"))
        spec = (name, N, *sizes, cameras, edges, margins)
        # Algorithm 1's steps: every heard neighbour, unscaled.
        outs, exact = self._outputs(spec, ins, own, data, duals, {j: data[j][2] * update for j in neighbours}, None)
        tag = f"dual_round_{N}_{len(neighbours)}_{len(cameras)}_{len(edges)}{'_margin' if cone_margins else ''}"
        self._fn = CFunction(compile_function(exact, tag, codegen), "dual_round", ins.size, outs.size)
        inp, out = self._fn.inp, self._fn.out
        #: The same algebra with a step scale per neighbour (delay-tolerant negotiation), on the same buffers.
        self._scaled_fn = None
        if scaled_steps:
            _, scaled = self._outputs(spec, ins, own, data, duals, {j: data[j][2] * steps[j] for j in neighbours}, steps)
            self._scaled_fn = CFunction(compile_function(scaled, f"dual_round_scaled_{tag[11:]}", codegen),
                                        "dual_round", ins.size, outs.size, inp, out)
        ins.view(inp, "kappa")[...], ins.view(inp, "gamma")[...] = step_sizes
        self.own_states = ins.view(inp, "own_states")
        self.own_eta = self.own_states[:, :3]
        self.own_theta = ins.view(inp, "own_theta")
        #: ``own_states`` then ``own_theta``, flat (row-major, adjacent): one copy fills both.
        self.own_plan = inp[ins.slices["own_states"].start:ins.slices["own_theta"].stop]
        self.neighbour_eta = {j: ins.view(inp, ("eta", j)) for j in neighbours}
        self.neighbour_theta = {j: ins.view(inp, ("theta", j)) for j in neighbours}
        self.heard = {j: ins.view(inp, ("heard", j)).reshape(1) for j in neighbours}
        self.step_scale = {j: ins.view(inp, ("step", j)).reshape(1) for j in neighbours}
        self.cone_margin = {j: ins.view(inp, ("margin", j)).reshape(1) for j in neighbours} if cone_margins else {}
        self.lam = {c.name: ins.view(inp, ("lam", c.name)) for c in cameras}
        self.mu = {e: ins.view(inp, ("mu", e)) for e in edges}
        self._update = ins.view(inp, "update").reshape(1)
        # The duals are laid out alike in both vectors: one copy writes them back.
        keys = [("lam", c.name) for c in cameras] + [("mu", e) for e in edges]
        self._duals_in = slice(ins.slices[keys[0]].start, ins.slices[keys[-1]].stop) if keys else slice(0, 0)
        self._duals_out = slice(outs.slices[keys[0]].start, outs.slices[keys[-1]].stop) if keys else slice(0, 0)
        # (views made once: a copy between them costs half of one through slices made at the call)
        self._new_duals, self._new_duals_into = out[self._duals_out], inp[self._duals_in]
        #: Input view: every dual, flat (``lam`` per camera, then ``mu`` per edge, in their order).
        self.all_duals = self._new_duals_into
        #: Where each dual starts in ``all_duals`` (for :meth:`max_abs`).
        self._dual_starts = np.array([ins.slices[k].start - self._duals_in.start for k in keys], dtype=np.intp)
        self._dual_magnitudes = np.empty(self.all_duals.size)
        self._c_pos = outs.view(out, "c_pos")
        self._c_theta = outs.view(out, "c_theta")
        #: c_pos then c_theta, flat (row-major): the order of the local problem's parameters.
        self.cost_terms = out[outs.slices["c_pos"].start:outs.slices["c_theta"].stop]

    @staticmethod
    def _outputs(spec, ins: _Layout, own, data, duals, stepping: dict, scales: dict | None) -> tuple[_Layout, ca.Function]:
        """The new duals and cost terms, as one function of the inputs.

        ``stepping[j]`` (nonzero: step with neighbour j's data) gates the steps;
        ``scales[j]`` multiplies them (``None``: unscaled, Algorithm 1 as written).
        """
        name, N, kappa, gamma, cameras, edges, margins = spec
        (own_eta, own_theta), (lam, mu) = own, duals
        inputs = ca.vertcat(*ins.parts)
        outs = _Layout()
        c_pos = ca.SX.zeros(N, 2)
        for cam in cameras:
            observing = cam.vehicle == name
            j = cam.target if observing else cam.vehicle
            eta_j, _, heard = data[j]
            observer, target = (own_eta, eta_j) if observing else (eta_j, own_eta)
            step_size = kappa if scales is None else kappa * scales[j]
            margin = None if margins is None else margins[j]
            stepped = update_los_dual(lam[cam.name], step_size, observer[:, 2], observer[:, :2], target[:, :2],
                                      cam.phi_rad, cam.alpha_rad, xp=ca, margin=margin)
            new = ca.if_else(stepping[j], stepped, lam[cam.name])
            outs.add(("lam", cam.name), new)
            cost = los_linear_cost(new, observer[:, 2], cam.phi_rad, cam.alpha_rad, xp=ca, margin=margin)
            # I observe: -lambda^T A, with or without news of the target. I am the
            # target: +lambda^T A along the observer's trajectory, if I have heard it.
            c_pos += -cost if observing else ca.if_else(heard, cost, ca.SX.zeros(N, 2))
        c_theta = ca.SX.zeros(N, 3)
        for edge in edges:
            i, j = edge
            other = j if i == name else i
            theta_j = data[other][1]
            theta_from, theta_to = (own_theta, theta_j) if i == name else (theta_j, own_theta)
            stepped = update_consensus_dual(mu[edge], gamma if scales is None else gamma * scales[other],
                                            theta_from, theta_to)
            new = ca.if_else(stepping[other], stepped, mu[edge])
            outs.add(("mu", edge), new)
            c_theta += new if i == name else -new
        outs.add("c_pos", c_pos)
        outs.add("c_theta", c_theta)
        # (densified: a structurally zero block would be compressed out of the plain-array buffer;
        # cse: the step and the cost terms use the same cone normals, whose sines and cosines are then
        # computed once, not twice -- the same trajectories to the bit)
        return outs, ca.Function("dual_round", [inputs], [ca.cse(ca.densify(ca.vertcat(*outs.parts)))])

    def ready(self) -> None:
        """Wait for the compilation now (else done at the first call)."""
        self._fn.ready()
        if self._scaled_fn is not None:
            self._scaled_fn.ready()

    def max_abs(self) -> list[float]:
        """The largest magnitude in each dual: per camera of ``lam``, then per edge of ``mu``, in their order.

        One reduction over all duals (a maximum is exact, so the same numbers as one reduction per dual).
        """
        if not self._dual_starts.size:
            return []
        magnitudes = np.abs(self.all_duals, out=self._dual_magnitudes)
        return np.maximum.reduceat(magnitudes, self._dual_starts).tolist()

    def __call__(self, update: bool, scales: dict[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Run the round: with ``update``, dual steps first; returns (c_pos, c_theta), valid until the next call.

        Without ``scales`` every heard neighbour's terms step unscaled (Algorithm 1).
        With ``scales`` (needs ``scaled_steps``) only the heard neighbours named
        there step, each with its scale. When that is every heard neighbour with
        a scale of exactly 1, Algorithm 1's function runs: the same steps, in the
        very arithmetic of Algorithm 1 (the scaled function may fuse multiply-adds
        differently and differ in the last bit).
        """
        if update and scales is not None and any(h[0] and scales.get(j, 0.0) != 1.0 for j, h in self.heard.items()):
            if self._scaled_fn is None:
                raise ValueError("DualRound: step scales need scaled_steps=True")
            for j, step in self.step_scale.items():
                step[0] = scales.get(j, 0.0)
            out = self._scaled_fn()
        else:
            self._update[0] = update
            out = self._fn()
        if update:
            self._new_duals_into[...] = self._new_duals
        return self._c_pos, self._c_theta
