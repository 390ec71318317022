"""Negotiation protocols: how the agents' solves, messages and dual steps are placed in time.

A protocol drives the :class:`~controllers.agent.DmpcAgent` objects of one
scenario through one control period, over a transport
(:mod:`cosim.negotiation.transports`). Both protocols here cut the period into
rounds of ``dt / L``; in round r every agent solves its local problem (25) at
the round's start, and everything the transport delivered by the next round's
start is handed to the receivers before the round closes with dual steps
(27)-(28). They differ in what is sent and when the duals step
(``negotiation.protocol``, selected in the scenario):

``paper`` (:class:`PaperRounds`)
    Algorithm 1: ``controller.L`` rounds per step; every agent sends every
    round; every round closes with a dual step from the newest data held,
    fresh or stale (DESIGN section 4).
``delay_tolerant`` (:class:`DelayTolerant`)
    For links whose exchange takes many control periods (Wengle & Varagnolo
    2024: asynchronous broadcast; Gilbertson et al. 2013: packetized plans):
    ``negotiation.rounds_per_step`` rounds; every round each agent solves from
    the prices it holds and the neighbours' newest plans shifted to now; it
    sends only when its send rule says so (a minimum period, and with
    ``send_threshold_m`` only when its plan moved that far since it last
    transmitted, or a keep-alive period passed); a round closes with a dual
    step only for the neighbours whose data is fresh, its step sizes scaled
    with the rounds since that neighbour's data last stepped (``elapsed``, or a
    fixed factor; with event-triggered sending times one rate both ends of an
    edge share, from the MAC cycle). A round of the negotiation, one exchange, may so span many
    control periods. With a send every round on the ideal link it is
    Algorithm 1 with ``L = rounds_per_step``, to the last bit (a test checks it).

Both record, at every solve, the age of each neighbour's data the solve used,
from the moment it was sent (``data_age_ms_p50`` / ``_p99``), and count dual
steps that used neighbour data (``dual_updates_per_s``).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from controllers.agent import DmpcAgent, NegotiationMessage
from cosim.clock import to_ns
from cosim.config.scenario import NegotiationConfig
from cosim.negotiation.transports import Transport


class NegotiationProtocol(Protocol):
    """One control period of negotiation among every agent (after their ``begin_step``)."""

    #: Per agent: the age of the oldest neighbour plan its latest solve used (ns), None before any.
    latest_data_age_ns: dict[str, int | None]

    def negotiate(self, step: int, t_ns: int) -> None: ...

    def counters(self) -> dict:
        """Totals for metrics.json (``rounds_skipped``, ...)."""
        ...

    def metrics(self, duration_s: float) -> dict:
        """Rates and distributions over a run of ``duration_s`` (``data_age_ms_p50``, ...)."""
        ...


class _Rounds:
    """What both protocols share: rounds spread over the period, sends, deliveries, data ages.

    Round r of a step at ``t`` starts at ``t + r * dt / L``. A message is usable
    in the round's closing dual step only if the transport delivered it by the
    start of round r + 1. With ``charge_solver_time`` each agent sends when its
    solve is done (start + measured solve time) and a round cannot start before
    every agent has finished; rounds that would start past the control period
    are skipped (and counted).
    """

    def __init__(self, agents: Mapping[str, DmpcAgent], transport: Transport, period_ns: int, rounds: int,
                 charge_solver_time: bool) -> None:
        self.agents = agents
        self.transport = transport
        self.period_ns = period_ns
        self.rounds = rounds
        self.charge_solver_time = charge_solver_time
        self.rounds_skipped = 0
        self._busy_until_ns = 0  # last solve end with charged solver time
        self._step = 0
        self._sent_ns: dict[tuple[str, int, int], int] = {}
        self.data_ages_ns: list[int] = []
        #: Per agent: the age of the oldest neighbour plan its latest solve used (ns), None before any.
        self.latest_data_age_ns: dict[str, int | None] = dict.fromkeys(agents)

    def negotiate(self, step: int, t_ns: int) -> None:
        """The step's rounds: solve and send, deliver, close with dual steps."""
        self._step = step
        L = self.rounds
        end_ns = t_ns + self.period_ns
        # (with charged solver time a step cannot start before the last send of the one before:
        # an agent that overran the period is still busy)
        round_start = max(t_ns, self._busy_until_ns) if self.charge_solver_time else t_ns
        for r in range(L):
            last_send_ns = self._send_round(r, round_start)
            next_start = max(t_ns + self.period_ns * (r + 1) // L, last_send_ns)
            for receiver, message in self.transport.deliveries_until(min(next_start, end_ns)):
                self._receive(receiver, message)
            self._close_round(r)
            if next_start >= end_ns and r < L - 1:
                self.rounds_skipped += L - 1 - r
                break
            round_start = next_start

    def _send_round(self, r: int, round_start: int) -> int:
        """Every agent solves round ``r``; those whose send rule says so send. Returns when the last solve ended."""
        last = r == self.rounds - 1
        if not self.charge_solver_time:  # every agent sends at the round's start, in agent order
            for agent in self.agents.values():
                self._record_data_ages(agent, round_start)
                message = agent.solve_round(r, last)
                if self._wants_to_send(agent, message, r):
                    self._send(round_start, agent, message)
            return round_start
        outgoing = []
        for agent in self.agents.values():
            self._record_data_ages(agent, round_start)
            n_solves = len(agent.counters.solve_times_s)
            message = agent.solve_round(r, last)
            done_ns = round_start + to_ns(agent.counters.solve_times_s[n_solves])
            outgoing.append((done_ns, agent, message, self._wants_to_send(agent, message, r)))
        outgoing.sort(key=lambda item: item[0])  # (stable: agents that finish together go in order)
        for done_ns, agent, message, send in outgoing:
            if send:
                self._send(done_ns, agent, message)
        self._busy_until_ns = outgoing[-1][0]
        return self._busy_until_ns

    def _send(self, t_ns: int, agent: DmpcAgent, message: NegotiationMessage) -> None:
        if self.transport.send(t_ns, message):
            self._sent_ns[(message.sender, message.step, message.round)] = t_ns
            agent.transmitted(message)

    def _record_data_ages(self, agent: DmpcAgent, solve_ns: int) -> None:
        """The age of every neighbour plan ``agent`` holds, at a solve that uses it."""
        sent_ns = self._sent_ns
        ages = [solve_ns - sent for message in agent.inbox.values()
                if (sent := sent_ns.get((message.sender, message.step, message.round))) is not None]
        self.data_ages_ns += ages
        self.latest_data_age_ns[agent.name] = max(ages) if ages else None

    def _receive(self, receiver: str, message: NegotiationMessage) -> None:
        self.agents[receiver].receive(message)

    def _wants_to_send(self, agent: DmpcAgent, message: NegotiationMessage, r: int) -> bool:
        raise NotImplementedError

    def _close_round(self, r: int) -> None:
        raise NotImplementedError

    def counters(self) -> dict:
        return {"rounds_skipped": self.rounds_skipped}

    def metrics(self, duration_s: float) -> dict:
        ages_ms = np.asarray(self.data_ages_ns, dtype=float) / 1e6
        transmitted = collections.Counter(sender for sender, _, _ in self._sent_ns)  # (one pass over every send)
        return {
            "data_age_ms_p50": float(np.percentile(ages_ms, 50)) if ages_ms.size else None,
            "data_age_ms_p99": float(np.percentile(ages_ms, 99)) if ages_ms.size else None,
            "data_age_ms_max": float(ages_ms.max()) if ages_ms.size else None,
            "dual_updates_per_s": {n: a.counters.dual_updates / duration_s for n, a in self.agents.items()},
            "messages_transmitted": {n: transmitted[n] for n in self.agents},
        }


class PaperRounds(_Rounds):
    """Algorithm 1: every agent sends every round; every round closes with a dual step (fresh or stale data)."""

    def _wants_to_send(self, agent: DmpcAgent, message: NegotiationMessage, r: int) -> bool:
        return True

    def _close_round(self, r: int) -> None:
        for agent in self.agents.values():
            agent.update_duals()


class DelayTolerant(_Rounds):
    """Solve every round from held prices; send by rule; step the duals only with fresh neighbour data.

    Parameters
    ----------
    agents, transport, period_ns, charge_solver_time
        As for the paper's rounds.
    config : NegotiationConfig
        ``rounds_per_step``, the send rule and the dual step rule.
    mac_cycle_ns : int or None
        The MAC's TDMA cycle (None: no cycle): with ``send_period_rounds``, the
        interval of a vehicle's data when it sends at every chance, which sets
        the event-triggered step rate (:meth:`_step_scale`).
    """

    def __init__(self, agents: Mapping[str, DmpcAgent], transport: Transport, period_ns: int, config: NegotiationConfig,
                 charge_solver_time: bool, mac_cycle_ns: int | None = None) -> None:
        super().__init__(agents, transport, period_ns, config.rounds_per_step, charge_solver_time)
        self.config = config
        self._last_sent_round: dict[str, int] = {}
        # (receiver, sender) -> global round of the last dual step with the sender's data
        self._last_step_round: dict[tuple[str, str], int] = {}
        self._rate = 1.0  # (periodic sending: the elapsed rule as configured; x 1.0 changes no bit)
        self._elapsed_cap: float = config.max_dual_step_scale
        if config.send_threshold_m is not None and config.keepalive_rounds is not None:
            cycle = max(float(config.send_period_rounds), (mac_cycle_ns or 0) * config.rounds_per_step / period_ns)
            self._rate = min(1.0, config.max_dual_step_scale / cycle)
            self._elapsed_cap = cycle * math.ceil(config.keepalive_rounds / cycle)

    def _global_round(self, r: int) -> int:
        return self._step * self.rounds + r

    def _wants_to_send(self, agent: DmpcAgent, message: NegotiationMessage, r: int) -> bool:
        cfg = self.config
        now = self._global_round(r)
        last = self._last_sent_round.get(agent.name)
        if last is not None and now - last < cfg.send_period_rounds:
            return False
        keepalive_due = last is None or (cfg.keepalive_rounds is not None and now - last >= cfg.keepalive_rounds)
        if cfg.send_threshold_m is not None and not keepalive_due and agent.plan_change() <= cfg.send_threshold_m:
            return False
        self._last_sent_round[agent.name] = now
        return True

    def _close_round(self, r: int) -> None:
        now = self._global_round(r)
        for agent in self.agents.values():
            if not agent.fresh:
                continue
            scales = {j: self._step_scale(agent.name, j, now) for j in agent.fresh}
            agent.update_duals_with_fresh_data(scales, self.config.own_plan)
            for j in scales:
                self._last_step_round[(agent.name, j)] = now

    def _step_scale(self, receiver: str, sender: str, now: int) -> float:
        """kappa and gamma multiplier for a step with ``sender``'s fresh data.

        Periodic sending: ``elapsed``, the rounds since the sender's data last
        stepped the duals, capped at ``max_dual_step_scale``. Event-triggered
        sending: ``elapsed`` times a rate both ends of an edge share,
        ``min(1, max_dual_step_scale / T)`` with ``T`` the rounds between a
        vehicle's messages when it sends at every chance (the MAC cycle, at
        least ``send_period_rounds``), and ``elapsed`` capped at the longest
        silence a sender may choose, ``keepalive_rounds`` rounded up to whole
        cycles.

        Why: each vehicle steps its own copy of the edge's duals with its
        neighbour's data, so the copies agree only if both gain the same per
        round. A cap the one direction's intervals stay below and the other's
        (a vehicle silent up to its keep-alive) exceed breaks that, and the
        vehicles froze about 0.9 m apart over EvoLogics; a fixed rate keeps it
        whatever the two vehicles' send intervals. A message every cycle steps
        ``min(T, max_dual_step_scale)``, as with periodic sending: over the
        WHOI modem (``T`` = 12 > 4) the steps stay those of periodic sending,
        where a cap of ``keepalive_rounds`` made them 2.5 times longer and the
        prices diverged (docs/cone_tightening.md).
        """
        cfg = self.config
        if cfg.dual_step_scale == "fixed":
            return cfg.dual_step_gain
        last = self._last_step_round.get((receiver, sender))
        if last is None:  # the first step with its data: unscaled
            return cfg.dual_step_gain
        return cfg.dual_step_gain * self._rate * min(now - last, self._elapsed_cap)


def make_protocol(config: NegotiationConfig, agents: Mapping[str, DmpcAgent], transport: Transport, period_ns: int,
                  paper_rounds: int, charge_solver_time: bool, mac_cycle_ns: int | None = None) -> NegotiationProtocol:
    """The protocol the scenario's ``negotiation`` section selects (``mac_cycle_ns``: the MAC's TDMA cycle, or None)."""
    if config.protocol == "paper":
        return PaperRounds(agents, transport, period_ns, paper_rounds, charge_solver_time)
    return DelayTolerant(agents, transport, period_ns, config, charge_solver_time, mac_cycle_ns)
