"""The scenario's controllers behind one call: every vehicle's tau for one control step.

``distributed``: a :class:`~controllers.agent.DmpcAgent` per vehicle, negotiating
through a transport (:mod:`cosim.negotiation.transports`) with the protocol the
scenario's ``negotiation`` section selects (:mod:`cosim.negotiation.protocols`: the
paper's L rounds spread over the control period, Algorithm 1 and DESIGN
section 4, or the delay-tolerant protocol). ``centralized``: one
:class:`~controllers.centralized.CentralizedMpc` (18).

Call sequence: :meth:`Controller.ready` once, then :meth:`Controller.control`
once per control step, with increasing steps, then :meth:`Controller.release` once
the run's records are written (its agents go back to the process's pool,
:mod:`cosim.negotiation.agent_pool`, for the next run of the same problem).
"""

from __future__ import annotations

import numpy as np

from controllers.agent import AgentCounters, DmpcAgent
from controllers.centralized import CentralizedMpc
from controllers.problem import DockingProblem
from cosim.config.spec import ControllerSpec, NegotiationSpec
from cosim.negotiation.agent_pool import (
    AGENT_POOL,
    AgentPool,
    PooledAgent,
    StateSnapshot,
)
from cosim.negotiation.protocols import make_protocol
from cosim.negotiation.transports import Transport

#: The per-agent counter fields of a step's record (:meth:`Controller.row_fields`), in column order.
_COUNTER_FIELDS = ("stale_rounds", "fallbacks", "data_age_ms", "dual_updates")


class Controller:
    """Every vehicle's controller of one scenario.

    Parameters
    ----------
    controller : ControllerSpec
        Distributed or centralized, the solver backend, the control period.
    negotiation : NegotiationSpec
        The protocol the agents run and its settings (distributed only).
    problem : DockingProblem
        The declarative docking problem (:func:`cosim.config.spec.resolve_run`).
    transport : Transport
        What carries negotiation messages (:func:`cosim.negotiation.transports.make_transport`).
    pool : AgentPool or None
        Where the agents come from (built ones kept for the next run); None: built here, never reused.
    """

    def __init__(self, controller: ControllerSpec, negotiation: NegotiationSpec, problem: DockingProblem,
                 transport: Transport, pool: AgentPool | None = AGENT_POOL) -> None:
        self.problem = problem
        self.period_ns = controller.period_ns
        self._pool = pool
        self._pooled: list[PooledAgent] = []
        self._stepped = False
        if controller.mode == "distributed":
            scaled = negotiation.scaled_dual_steps
            if pool is None:
                self.agents = {n: DmpcAgent(problem, n, controller.backend, scaled) for n in problem.names}
            else:
                self._pooled = [pool.take(problem, n, controller.backend, scaled) for n in problem.names]
                self.agents = {n: entry.agent for n, entry in zip(problem.names, self._pooled)}
            self.central = None
        else:
            self.agents = {}
            self.central = CentralizedMpc(problem, controller.backend)
        # The record's column names per agent (row_fields runs every step): the dual norms' (made at the first
        # step, with the keys they were made for) and the counters'.
        self._norm_columns_of: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
        self._counter_columns = {n: tuple(f"{n}.{k}" for k in _COUNTER_FIELDS) for n in self.agents}
        self.transport = transport
        self.protocol = make_protocol(negotiation.settings, self.agents, self.transport, self.period_ns,
                                      negotiation.paper_rounds, negotiation.charge_solver_time,
                                      negotiation.mac_cycle_ns)

    @property
    def rounds_skipped(self) -> int:
        """Rounds that would have started past their control period (with charged solver time)."""
        return self.protocol.counters()["rounds_skipped"]

    @property
    def solver_counters(self) -> list[AgentCounters]:
        """The counters of every solver (one per agent, or the centralized one)."""
        return [a.counters for a in self.agents.values()] or [self.central.counters]

    def ready(self) -> None:
        """Finish the one-off work (code compilation) before the first step; idempotent.

        So that no solve time (which ``network.charge_solver_time`` puts on the
        virtual clock, and a HIL deadline counts) includes a compiler run.
        """
        for agent in self.agents.values():
            agent.ready()
        if self.central is not None:
            self.central.solver.ready()
        if not self._stepped:  # (ready and not used yet: the state a reused agent is handed out in)
            for entry in self._pooled:
                if entry.snapshot is None:
                    entry.snapshot = StateSnapshot(entry.agent)

    def release(self) -> None:
        """The run is over: its agents go back to the pool (:mod:`cosim.negotiation.agent_pool`) for the next run.

        The controller must not be used afterwards (its agents may be handed to another loop).
        """
        if self._pool is not None and self._pooled:
            self._pool.give_back(self._pooled)
        self._pooled = []

    def control(self, step: int, t_ns: int, states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The inputs of every vehicle for control step ``step`` at ``t_ns`` from the measured states."""
        self._stepped = True
        self.transport.update_positions(states)
        if self.central is not None:
            return self.central.control(step, states)
        for name, agent in self.agents.items():
            agent.begin_step(step, states[name])
        self.protocol.negotiate(step, t_ns)
        return {n: a.control() for n, a in self.agents.items()}

    def row_fields(self) -> dict[str, float]:
        """Per agent, for the step's record: max |dual| per camera and edge, stale rounds and fallbacks so far,
        the age of the neighbour data its last solve used (ms; NaN before any) and its dual steps so far."""
        row: dict[str, float] = {}
        ages = self.protocol.latest_data_age_ns if self.agents else {}
        for name, agent in self.agents.items():
            norms = agent.dual_norms()
            row.update(zip(self._norm_columns(name, norms), norms.values()))
            stale, fallbacks, data_age, dual_updates = self._counter_columns[name]
            counters = agent.counters
            row[stale] = counters.stale_rounds
            row[fallbacks] = counters.fallbacks
            row[data_age] = float("nan") if ages[name] is None else ages[name] / 1e6
            row[dual_updates] = counters.dual_updates
        return row

    def _norm_columns(self, name: str, norms: dict[str, float]) -> tuple[str, ...]:
        """Agent ``name``'s dual norm columns (``<name>.<key>``), made once: :meth:`row_fields` runs every step."""
        keys = tuple(norms)
        cached = self._norm_columns_of.get(name)
        if cached is None or cached[0] != keys:
            cached = self._norm_columns_of[name] = (keys, tuple(f"{name}.{k}" for k in keys))
        return cached[1]

    def counters(self) -> dict:
        """Solver counters summed over agents (or the centralized solver).

        ``safety_net_solves``: solves the fast backend could not finish and handed to its
        safety net (FATROP, then IPOPT; each a control deadline at risk on a vehicle);
        ``solver_fallbacks``: those the safety net failed too.
        """
        solvers = self.solver_counters
        return {
            "solves": sum(c.solves for c in solvers),
            "solver_fallbacks": sum(c.fallbacks for c in solvers),
            "safety_net_solves": sum(self.safety_net_solves().values()),
            "stale_rounds": sum(c.stale_rounds for c in solvers),
            **self.protocol.counters(),
        }

    def safety_net_solves(self) -> dict[str, int]:
        """Per vehicle, the solves its solver handed to a safety net so far (0 for a backend without one).

        The centralized controller's are under the name ``central``.
        """
        if self.central is not None:
            return {"central": int(getattr(self.central.solver, "safety_net_solves", 0))}
        return {name: int(getattr(agent.solver, "safety_net_solves", 0)) for name, agent in self.agents.items()}

    def negotiation_metrics(self, duration_s: float) -> dict:
        """Data ages and dual update rates of the negotiation (empty for the centralized controller)."""
        return self.protocol.metrics(duration_s) if self.agents else {}
