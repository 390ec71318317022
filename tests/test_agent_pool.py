"""The in-memory cache of built agents (issue 22 section 3b): a warm process builds each solver once.

A second run of the same problem in one process takes its agents from the pool
(the counters say none was built) and its closed loop is the first run's, to
the bit: the agents are handed out in the state they were in when first ready.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pyarrow.parquet as pq

from cosim.config.scenario import load_scenario
from cosim.config.spec import resolve_run
from cosim.loop.session import run_scenario
from cosim.negotiation.agent_pool import AGENT_POOL, AgentPool, StateSnapshot

#: The docking_acoustic modem case, small: the fast backend's solver state and the network both in play.
SMALL_ACOUSTIC = ["controller.N=10", "negotiation.rounds_per_step=1"]


def recorded(folder) -> dict:
    """The run's time series without the wall-clock columns (those differ between any two runs)."""
    table = pq.read_table(folder / "timeseries.parquet")
    return {c: table[c].to_numpy(zero_copy_only=False) for c in table.column_names
            if not any(w in c for w in ("step_ms", "solve_ms", "wall", "latency_ms"))}


def test_a_second_run_in_the_process_builds_no_solver_and_is_the_first_to_the_bit(tmp_path, fmu_paths):
    cfg = load_scenario("docking_acoustic", SMALL_ACOUSTIC, duration_s=1.5)
    run_scenario(cfg, tmp_path / "first", fmu_paths, figures=False)
    built, reused = AGENT_POOL.built, AGENT_POOL.reused
    second = run_scenario(cfg, tmp_path / "second", fmu_paths, figures=False)
    assert AGENT_POOL.built == built  # no agent, so no solver, built
    assert AGENT_POOL.reused == reused + 2  # both vehicles' agents came from the pool
    assert second["status"] == "ok"
    first_rows, second_rows = recorded(tmp_path / "first"), recorded(tmp_path / "second")
    assert first_rows.keys() == second_rows.keys()
    for column, values in first_rows.items():
        assert np.array_equal(values, second_rows[column], equal_nan=values.dtype.kind == "f"), column
    assert (tmp_path / "first" / "events.parquet").read_bytes() != b""
    assert pq.read_table(tmp_path / "first" / "events.parquet").equals(pq.read_table(tmp_path / "second" / "events.parquet"))


def test_an_agent_in_use_is_not_handed_out_twice_and_another_problem_gets_its_own():
    pool = AgentPool()
    spec = resolve_run(load_scenario("docking", ["controller.N=5", "controller.backend=ipopt"], duration_s=0.1))
    first = pool.take(spec.problem, "v1", "ipopt", False)
    second = pool.take(spec.problem, "v1", "ipopt", False)  # the first is still in use
    assert pool.built == 2 and first.agent is not second.agent
    pool.give_back([first, second])  # neither was ever ready: nothing pristine to keep
    assert pool.idle() == 0
    first.snapshot = StateSnapshot(first.agent)
    pool.give_back([first])
    other = resolve_run(load_scenario("docking", ["controller.N=6", "controller.backend=ipopt"], duration_s=0.1))
    assert pool.take(other.problem, "v1", "ipopt", False).agent is not first.agent and pool.built == 3
    again = pool.take(spec.problem, "v1", "ipopt", False)
    assert again.agent is first.agent and pool.reused == 1 and pool.idle() == 0


class Holder:
    def __init__(self) -> None:
        self.base = np.arange(6.0)
        self.view = self.base[2:4]  # a view into the base: restored in place, still a view
        self.items = [1, {"k": np.zeros(2)}]
        self.work = (ctypes.c_double * 3)(1.0, 2.0, 3.0)
        self.frozen = np.ones(2)
        self.frozen.setflags(write=False)


def test_snapshot_restores_bindings_containers_arrays_and_ctypes_buffers_in_place():
    holder = Holder()
    snapshot = StateSnapshot(holder)
    base, view, inner = holder.base, holder.view, holder.items[1]["k"]
    view[:] = -1.0
    inner += 5.0
    holder.items.append("new")
    holder.items[1]["extra"] = 1
    holder.work[1] = 99.0
    holder.base = np.zeros(1)  # rebound
    holder.added = True
    assert snapshot.restore()
    assert holder.base is base and holder.view is view and np.shares_memory(holder.view, holder.base)
    assert holder.base.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0] and inner.tolist() == [0.0, 0.0]
    assert holder.items == [1, {"k": inner}] and list(holder.work) == [1.0, 2.0, 3.0]
    assert not hasattr(holder, "added")
    holder.frozen.setflags(write=True)
    holder.frozen[0] = 2.0  # a read-only array that changed anyway: the snapshot cannot vouch for the state
    holder.frozen.setflags(write=False)
    assert not snapshot.restore()
