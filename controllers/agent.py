"""One vehicle's DMPC agent: Algorithm 1 behind a message interface.

The agent never reads another agent's state. It learns about its neighbours
only from :class:`NegotiationMessage` objects handed to :meth:`DmpcAgent.receive`
by whatever sits between agents (an in-process queue, or the emulated modem
network of :mod:`links`). One control step is::

    agent.begin_step(step, x_measured)
    for r in range(L):
        msg = agent.solve_round(r)          # line 2: local problem (25)
        ... deliver msg to the neighbours ...  # line 3
        agent.receive(m) for m delivered by the next round's start
        agent.update_duals()                # line 4: (27), (28)
    tau = agent.control()                   # line 7

Duals carry over to the next step (line 6). A round whose neighbour message is
not the one of this very round uses the newest one the agent holds, shifted to
the current step, and is counted as stale.

A delay-tolerant negotiation (``cosim.negotiation.protocols``) uses the same agent
differently: it solves every round from the prices the agent holds
(:meth:`DmpcAgent.solve_round`), tells the agent which plan it actually
transmitted (:meth:`DmpcAgent.transmitted`; :meth:`DmpcAgent.plan_change`
measures how far the plan moved since), and steps the duals only with
neighbour data that is fresh since the last step
(:meth:`DmpcAgent.update_duals_with_fresh_data`): stale or duplicate data is
never applied twice. The agent knows nothing about links or timing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from controllers.backends import make_solver
from controllers.dual_round import DualRound
from controllers.model import NU
from controllers.ocp import local_problem, shift_knots, shifted_rows
from controllers.problem import Camera, DockingProblem


class NegotiationMessage(NamedTuple):
    """What Algorithm 1 line 3 communicates: the pose trajectory and the consensus sequence.

    Immutable (a named tuple: one per agent and round, so its construction is
    on the hot path; a tuple is made in a third of a frozen dataclass's time).

    Attributes
    ----------
    sender : str
        Vehicle name.
    step, round : int
        Control step and negotiation round that produced it.
    eta : ndarray, shape (N, 3)
        Predicted N, E, psi at knots 1..N.
    theta : ndarray, shape (N, 3)
        Local consensus sequence Theta_i.
    """

    sender: str
    step: int
    round: int
    eta: np.ndarray
    theta: np.ndarray

    def aligned(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """``eta`` and ``theta`` shifted to the knots of ``step`` (last knot held)."""
        shift = step - self.step
        return shift_knots(self.eta, shift), shift_knots(self.theta, shift)


@dataclass
class AgentCounters:
    """What an agent did, for the metrics."""

    solves: int = 0
    fallbacks: int = 0
    stale_rounds: int = 0
    dual_updates: int = 0  # dual steps that used neighbour data
    solve_times_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    last_status: str = ""

    def record(self, result) -> bool:
        """Count one solve; True if its solution is usable, False for a fallback (counted).

        Usable means ``result.success``: a backend reports success only for a finite solution.
        """
        self.solves += 1
        self.solve_times_s.append(result.solve_time_s)
        self.iterations.append(result.iterations)
        self.last_status = result.status
        if not result.success:
            self.fallbacks += 1
        return result.success


class DmpcAgent:
    """Algorithm 1 for vehicle ``name`` of ``problem``.

    Parameters
    ----------
    problem : DockingProblem
        The whole declared problem; the agent uses only its own vehicle, the
        cameras on its edges and the static parameters of its neighbours'
        cameras (mount and half-angle), never their state.
    name : str
        The vehicle this agent controls.
    backend : str
        Solver backend name (see :mod:`controllers.backends`).
    scaled_dual_steps : bool
        Also compile the dual steps with a step scale per neighbour, for
        :meth:`update_duals_with_fresh_data` (a delay-tolerant negotiation).
    """

    def __init__(self, problem: DockingProblem, name: str, backend: str = "ipopt", scaled_dual_steps: bool = False) -> None:
        self.name = name
        self.mpc = problem.mpc
        self.neighbours = problem.neighbours(name)
        self.nlp = local_problem(problem, name)
        self.solver = make_solver(self.nlp, backend)
        N = self.mpc.N
        self.cameras: tuple[Camera, ...] = tuple(
            c for c in problem.inter_vehicle_cameras() if name in (c.vehicle, c.target) and
            (c.vehicle in self.neighbours or c.target in self.neighbours)
        )
        self.edges = tuple(e for e in problem.edges if name in e)
        # Updates (27), (28) and the next cost terms, compiled; it holds the duals (zero to start).
        self._duals = DualRound(name, N, (self.mpc.kappa, self.mpc.gamma), self.neighbours, self.cameras, self.edges,
                                scaled_steps=scaled_dual_steps, cone_margins=self.mpc.tightens_cones)
        #: Per neighbour: its name and the dual round's input views for its data (eta, theta, heard).
        self._neighbour_inputs = tuple((j, self._duals.neighbour_eta[j], self._duals.neighbour_theta[j],
                                        self._duals.heard[j]) for j in self.neighbours)
        #: Whether the dual round's cost terms (c_pos, c_theta) are those of the next solve.
        self._cost_terms_current = False
        self.inbox: dict[str, NegotiationMessage] = {}
        #: Neighbours whose newest message has not been used by a dual step yet (delay-tolerant negotiation).
        self.fresh: set[str] = set()
        #: The own plan as last transmitted (what the neighbours hold), or None.
        self.last_transmitted: NegotiationMessage | None = None
        self.counters = AgentCounters()
        x0 = problem.initial_state(name)
        self._step = 0
        self._round = -1
        self._lam_g = None
        # Hot-path constants: parameter and decision slices.
        pl, wl = self.nlp.param_layout, self.nlp.layout
        self._np = self.nlp.p.shape[0]
        self._nw = self.nlp.w.shape[0]
        self._p_x0 = pl["x0"][0]
        if pl["c_pos"][0].stop != pl["c_theta"][0].start:
            raise ValueError("local problem: c_pos and c_theta must be adjacent parameters (DualRound.cost_terms)")
        self._p_cost = slice(pl["c_pos"][0].start, pl["c_theta"][0].stop)
        self._w_sl = (wl["U"][0], wl["X"][0], wl["Theta"][0])
        # X and Theta of a solution in one copy into the dual round's own plan, when both are laid out alike
        su, sx, st = self._w_sl
        self._w_plan = slice(sx.start, st.stop) if sx.stop == st.start == sx.start + self._duals.own_states.size else None
        self._last_round = self.mpc.L - 1
        #: The parameter vector of the local problem (x0 set per step, dual terms per round).
        self._p = np.zeros(self._np)
        #: The measured state of the current step: a view of ``_p`` (its x0).
        self._x0 = self._p[self._p_x0]
        self._x0[...] = x0
        #: Where the first input sits in a decision vector (what :meth:`control` returns).
        self._w_first_input = slice(su.start, su.start + NU)
        #: A view of ``_p``: its dual cost terms (a copy into a view made once costs half of one through a slice).
        self._p_cost_terms = self._p[self._p_cost]
        #: Per shift (knots): where each entry of the shifted plan comes from (see :meth:`_shifted_plan`).
        self._shift_sources: dict[int, np.ndarray] = {}
        #: The plan, laid out as the decision vector: the last solution itself (the solver's own array, never
        #: written), or the plan shifted to this step. The next solve starts from it.
        self._w0 = self.nlp.pack({"U": np.zeros((N, NU)), "X": np.tile(x0, (N, 1)), "Theta": np.tile(x0[:3], (N, 1))})
        #: Its X and Theta blocks as (N, NX) and (N, 3) views, or None until asked for (:meth:`_trajectories`).
        self._plan_views: tuple[np.ndarray, np.ndarray] | None = None
        #: The keys of :meth:`dual_norms`, in the order of the dual round's maxima.
        self._dual_norm_keys = (*(f"lambda[{k}]" for k in self.lam), *(f"mu[{i}-{j}]" for i, j in self.mu))
        #: :meth:`plan_change`'s work buffers: a transmitted trajectory shifted, its N-E gaps, their lengths.
        self._move_buffers = (np.empty((N, 3)), np.empty((N, 2)), np.empty(N))

    # -- duals ---------------------------------------------------------------

    @property
    def lam(self) -> dict[str, np.ndarray]:
        """LOS duals per camera on my edges, shape (N, 2) each (n+ row, n- row per knot); live views."""
        return self._duals.lam

    @lam.setter
    def lam(self, value: dict[str, np.ndarray]) -> None:
        _assign(self._duals.lam, value, f"{self.name}: lambda of camera")
        self._cost_terms_current = False  # the next solve recomputes its linear cost terms

    @property
    def mu(self) -> dict[tuple[str, str], np.ndarray]:
        """Consensus duals per edge, shape (N, 3) each; live views."""
        return self._duals.mu

    @mu.setter
    def mu(self, value: dict[tuple[str, str], np.ndarray]) -> None:
        _assign(self._duals.mu, value, f"{self.name}: mu of edge")
        self._cost_terms_current = False

    def ready(self) -> None:
        """Finish one-off work now: the compilation of the solver and of the dual round.

        Called before a closed loop's first step, so that no solve time (which
        ``network.charge_solver_time`` puts on the virtual clock) includes a compiler run.
        """
        self.solver.ready()
        self._duals.ready()

    # -- Algorithm 1 ---------------------------------------------------------

    def begin_step(self, step: int, x_measured: np.ndarray) -> None:
        """Start control step ``step`` from the measured state; shift the primal warm start."""
        shift = step - self._step
        self._step = step
        self._round = -1
        self._x0[...] = x_measured
        self._cost_terms_current = False
        if shift > 0:
            self._w0 = self._shifted_plan(shift)
            self._plan_views = None
            if self.mpc.dual_warm_start == "shift":
                self.lam = {k: shift_knots(v, shift) for k, v in self.lam.items()}
                self.mu = {k: shift_knots(v, shift) for k, v in self.mu.items()}

    def solve_round(self, round_index: int, last_of_step: bool | None = None) -> NegotiationMessage:
        """Solve the local problem (25) with the current duals; return the message to send.

        ``last_of_step`` says whether this solve gives the step's control (it is
        then solved to convergence; earlier rounds may take a real-time step);
        default: round ``L - 1`` of Algorithm 1 is the last. On a solver failure
        the agent keeps its shifted previous solution, counts a fallback, and
        still sends (its neighbours then see the old plan).
        """
        self._round = round_index
        # Same vector as nlp.pack({...}) builds, without the per-call dict walk.
        p = self._p
        if not self._cost_terms_current:  # first round of a step: warm start shifted, messages realigned
            self._load_round_data()
            self._duals(update=False)
            self._cost_terms_current = True
        self._p_cost_terms[...] = self._duals.cost_terms
        # (positional: the intermediate flag by keyword costs a third of a microsecond each round)
        intermediate = round_index < self._last_round if last_of_step is None else not last_of_step
        result = self.solver.solve(p, self._w0, self._lam_g, intermediate)
        if self.counters.record(result):
            self._w0 = result.w
            self._plan_views = None
            self._lam_g = result.lam_g
        else:  # (the plan stays: the next solve starts from it again)
            self._lam_g = None
        states, theta = self._trajectories()
        # (views, no copies: every solve returns a fresh w, and the agent never writes into one)
        return NegotiationMessage(self.name, self._step, round_index, states[:, :3], theta)

    def receive(self, message: NegotiationMessage) -> bool:
        """Keep the newest message from each neighbour; True if it is newer than the one held.

        An older or duplicate arrival (same or earlier step and round) is
        ignored and returns False, so it is never applied twice.
        """
        if message.sender not in self.neighbours:
            return False
        held = self.inbox.get(message.sender)
        if held is None or (message.step, message.round) > (held.step, held.round):
            self.inbox[message.sender] = message
            self.fresh.add(message.sender)
            self._cost_terms_current = False
            return True
        return False

    def update_duals(self) -> int:
        """Dual steps (27) and (28) from the own solution and the newest neighbour data.

        Returns the number of neighbours whose data was stale (not from this
        step and round); a neighbour never heard from is skipped. The linear
        cost terms of the next round's problem are computed in the same call.
        """
        stale = self._load_round_data()
        self._duals(update=True)
        self._cost_terms_current = True
        self.counters.stale_rounds += stale
        self.counters.dual_updates += bool(self.inbox)
        self.fresh.clear()
        return stale

    def transmitted(self, message: NegotiationMessage) -> None:
        """Record that ``message`` (from :meth:`solve_round`) was handed to the link: the plan neighbours will hold."""
        self.last_transmitted = message

    def plan_change(self) -> float:
        """How far the current plan moved since the last transmitted one [m]; inf before the first.

        The largest distance, over the knots of the current step, between the
        current and the transmitted plan's positions (eta and theta), the
        transmitted one shifted to the current step.
        """
        sent = self.last_transmitted
        if sent is None:
            return float("inf")
        states, consensus = self._trajectories()
        shift = self._step - sent.step
        moved_eta = self._largest_move(states, sent.eta, shift)
        moved_theta = self._largest_move(consensus, sent.theta, shift)
        return float(max(moved_eta, moved_theta))

    def _largest_move(self, current: np.ndarray, sent: np.ndarray, shift: int) -> np.floating:
        """The largest horizontal distance between the knots of ``current`` and of ``sent`` moved ``shift`` knots.

        What ``max(hypot(*(current[:, :2] - aligned[:, :2]).T))`` gives with ``aligned`` as
        :meth:`NegotiationMessage.aligned` shifts it, in buffers made once (no temporary arrays).
        """
        aligned, gap, distance = self._move_buffers
        if shift > 0:
            sent = shift_knots(sent, shift, out=aligned)
        np.subtract(current[:, :2], sent[:, :2], out=gap)
        return np.hypot(gap[:, 0], gap[:, 1], out=distance).max()

    def update_duals_with_fresh_data(self, scales: dict[str, float], own_plan: str = "transmitted") -> bool:
        """Dual steps (27)-(28) with the neighbours whose data is fresh; True if any stepped.

        Parameters
        ----------
        scales : dict
            Neighbour -> multiplier of kappa and gamma for its terms (e.g. the
            rounds since its data last stepped the duals). A fresh neighbour
            missing here steps with 1.
        own_plan : {"transmitted", "current"}
            The own side of the steps: the plan last transmitted (the one the
            neighbours step with, so both copies of a dual see the same pair
            of plans), or the current solution.

        The fresh set is emptied: the same data never steps the duals twice.
        """
        if own_plan not in ("transmitted", "current"):
            raise ValueError(f"own_plan must be 'transmitted' or 'current', got {own_plan!r}")
        if not self.fresh:
            return False
        self._load_round_data()
        sent = self.last_transmitted
        if own_plan == "transmitted" and sent is not None:
            d = self._duals
            shift = self._step - sent.step
            shift_knots(sent.eta, shift, out=d.own_eta)
            shift_knots(sent.theta, shift, out=d.own_theta)
        self._duals(update=True, scales={j: scales.get(j, 1.0) for j in self.fresh})
        self._cost_terms_current = own_plan == "current" or sent is None
        self.counters.dual_updates += 1
        self.fresh.clear()
        return True

    def _load_round_data(self) -> int:
        """Copy the own plan and each neighbour's newest one (aligned to this step) into the dual round."""
        stale = 0
        inbox, step = self.inbox, self._step
        for j, eta, theta, heard in self._neighbour_inputs:
            msg = inbox.get(j)
            if msg is None:
                heard[0] = 0.0
                stale += 1
                continue
            if msg.step == step:  # (this step's data: the paper's protocol on a fast link; over a modem most is older)
                stale += msg.round != self._round
                eta[...] = msg.eta
                theta[...] = msg.theta
            else:  # (shifted straight into the dual round's input: what msg.aligned(step) gives, without its copies)
                stale += 1
                shift_knots(msg.eta, step - msg.step, out=eta)
                shift_knots(msg.theta, step - msg.step, out=theta)
            heard[0] = 1.0
        d = self._duals
        if self._w_plan is not None:  # (X and Theta of the plan _w0 in one copy)
            d.own_plan[...] = self._w0[self._w_plan]
        else:
            d.own_states[...], d.own_theta[...] = self._trajectories()
        for j, margin in d.cone_margin.items():  # (empty unless the cones are tightened)
            msg = inbox.get(j)
            margin[0] = self.mpc.cone_margin_rad(0 if msg is None else step - msg.step)
        return stale

    def control(self) -> np.ndarray:
        """Line 7: the first input of the last solution."""
        return self._w0[self._w_first_input].copy()

    def _trajectories(self) -> tuple[np.ndarray, np.ndarray]:
        """The plan's states (N, NX) and consensus sequence (N, 3), knots 1..N: views of ``_w0``.

        Made when first asked for after the plan changed (a shifted plan is often replaced by
        the step's solution before anyone reads it).
        """
        views = self._plan_views
        if views is None:
            N, w = self.mpc.N, self._w0
            _, sx, st = self._w_sl
            views = self._plan_views = (w[sx].reshape(N, -1), w[st].reshape(N, 3))
        return views

    def _shifted_plan(self, shift: int) -> np.ndarray:
        """The plan with U, X and Theta each moved ``shift`` knots forward, last knot held (:func:`shift_knots`).

        One gather through an index vector made once per shift, instead of a
        shift and a copy per block: the same numbers.
        """
        N = self.mpc.N
        shift = min(shift, N - 1)
        sources = self._shift_sources.get(shift)
        if sources is None:
            sources = np.arange(self._nw)
            rows = shifted_rows(N, shift)  # the knot each knot's values come from
            for block in self._w_sl:
                cols = (block.stop - block.start) // N
                sources[block] = block.start + (rows[:, None] * cols + np.arange(cols)).ravel()
            self._shift_sources[shift] = sources
        return self._w0.take(sources)

    # -- read-only views for recorders ----------------------------------------

    @property
    def predicted_states(self) -> np.ndarray:
        """The last planned state trajectory, knots 1..N, shape (N, 6)."""
        return self._trajectories()[0].copy()

    @property
    def consensus(self) -> np.ndarray:
        return self._trajectories()[1].copy()

    def dual_norms(self) -> dict[str, float]:
        """Max |lambda| per camera and max |mu| per edge, for plots (one reduction over every dual)."""
        return dict(zip(self._dual_norm_keys, self._duals.max_abs()))


def _assign(views: dict, values: dict, what: str) -> None:
    """Copy ``values`` into the live dual ``views``; a key the agent does not hold is an error."""
    for key, value in values.items():
        if key not in views:
            raise KeyError(f"{what} {key!r}: not on this agent (it has {sorted(views)})")
        views[key][...] = value
