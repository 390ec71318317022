"""Built DMPC agents kept in memory, so that a warm process builds each solver once.

Building an agent (:class:`controllers.agent.DmpcAgent`) costs about a second:
the local problem, the solver's symbolic derivatives and generated code, the
dual round. The generated C is cached on disk across processes already
(:mod:`controllers.codegen`, keyed by a hash of the code); this pool keeps the
built agents themselves, so a second run of the same problem in a process (a
campaign or tuning worker) builds nothing.

An agent is handed out *pristine*: :class:`StateSnapshot` records everything an
agent holds when it is ready, before its first step (every attribute binding,
container, array and ctypes work buffer reachable from it), and restores it in
place when the agent is handed out again. So a run on a reused agent is the
run on a freshly built one, to the bit (a test checks it). The key is the whole
problem (its repr), the vehicle, the backend and the dual step option:
everything the agent is built from.

Who takes agents gives them back when the run is over
(:meth:`cosim.negotiation.controller.Controller.release`); an agent never given
back is simply not reused. A threaded worker (Dask) may run several loops at
once: an agent is handed to one loop at a time (:meth:`AgentPool.take`).
"""

from __future__ import annotations

import collections
import ctypes
import threading
import types
from dataclasses import dataclass, field
from pathlib import PurePath

import numpy as np

from controllers.agent import DmpcAgent
from controllers.problem import DockingProblem

#: Types that hold no state an agent changes (skipped by the snapshot).
_IMMUTABLE = (str, bytes, int, float, complex, bool, type(None), type, slice, range, PurePath, types.ModuleType,
              types.FunctionType, types.BuiltinFunctionType, np.generic, np.dtype)


class StateSnapshot:
    """Everything reachable from ``root`` that a run may change, recorded now; :meth:`restore` puts it back in place.

    Recorded: the ``__dict__`` (and ``__slots__``) of every object, the items of every
    list, dict, set, deque and bytearray, the contents of every numpy array and of
    every ctypes array. CasADi objects (immutable expression graphs and functions)
    and loaded libraries are left alone. Arrays are restored in place, so views
    into shared buffers stay views.
    """

    def __init__(self, root: object) -> None:
        self._dicts: list[tuple[dict, dict]] = []
        self._lists: list[tuple[list, list]] = []
        self._sets: list[tuple[set, set]] = []
        self._deques: list[tuple[collections.deque, list]] = []
        self._bytearrays: list[tuple[bytearray, bytes]] = []
        self._slots: list[tuple[object, str, object]] = []
        self._arrays: list[tuple[np.ndarray, np.ndarray]] = []
        self._ctypes: list[tuple[ctypes.Array, bytes]] = []
        self._walk(root)

    def _walk(self, root: object) -> None:
        seen: set[int] = set()
        stack = [root]
        while stack:
            item = stack.pop()
            if isinstance(item, _IMMUTABLE) or id(item) in seen:
                continue
            seen.add(id(item))
            stack.extend(self._record(item))

    def _record(self, item: object) -> list:
        """Record ``item``'s own state; the objects it refers to (walked next)."""
        kind = type(item)
        if kind.__module__.startswith("casadi") or isinstance(item, (ctypes.CDLL, ctypes._CFuncPtr, memoryview)):
            return []
        if isinstance(item, np.ndarray):
            self._arrays.append((item, item.copy()))
            return list(item.flat) if item.dtype == object else []
        if isinstance(item, ctypes.Array):
            self._ctypes.append((item, ctypes.string_at(ctypes.addressof(item), ctypes.sizeof(item))))
            return []
        if isinstance(item, dict):
            self._dicts.append((item, dict(item)))
            return [*item.keys(), *item.values()]
        if isinstance(item, list):
            self._lists.append((item, list(item)))
            return list(item)
        if isinstance(item, set):
            self._sets.append((item, set(item)))
            return list(item)
        if isinstance(item, collections.deque):
            self._deques.append((item, list(item)))
            return list(item)
        if isinstance(item, bytearray):
            self._bytearrays.append((item, bytes(item)))
            return []
        if isinstance(item, (tuple, frozenset)):
            return list(item)
        if isinstance(item, types.MethodType):
            return [item.__self__]
        refs = []
        state = getattr(item, "__dict__", None)
        if isinstance(state, dict):
            refs.append(state)
        for name in _slot_names(kind):
            value = getattr(item, name, _MISSING)
            self._slots.append((item, name, value))
            refs.append(value)
        return refs

    def restore(self) -> bool:
        """Put every recorded state back; False (nothing usable) if a read-only array changed meanwhile."""
        for array, saved in self._arrays:
            if array.flags.writeable:
                np.copyto(array, saved)
            elif not np.array_equal(array, saved, equal_nan=True):
                return False
        for buffer, saved in self._ctypes:
            ctypes.memmove(ctypes.addressof(buffer), saved, len(saved))
        for mapping, saved in self._dicts:
            mapping.clear()
            mapping.update(saved)
        for sequence, saved in self._lists:
            sequence[:] = saved
        for members, saved in self._sets:
            members.clear()
            members.update(saved)
        for queue, saved in self._deques:
            queue.clear()
            queue.extend(saved)
        for data, saved in self._bytearrays:
            data[:] = saved
        for owner, name, value in self._slots:
            if value is _MISSING:
                if hasattr(owner, name):
                    delattr(owner, name)
            else:
                setattr(owner, name, value)
        return True


_MISSING = object()


def _slot_names(kind: type) -> list[str]:
    names = []
    for klass in kind.__mro__:
        slots = klass.__dict__.get("__slots__", ())
        names.extend([slots] if isinstance(slots, str) else [s for s in slots if s not in ("__dict__", "__weakref__")])
    return names


@dataclass
class PooledAgent:
    """An agent taken from the pool, its key, and its pristine snapshot (None until it is ready)."""

    agent: DmpcAgent
    key: tuple
    snapshot: StateSnapshot | None = None


@dataclass
class AgentPool:
    """Built agents by problem, vehicle, backend and dual step option, at most ``max_idle`` kept idle.

    ``built`` and ``reused`` count the agents built and handed out again (what a test of the
    cache asserts on).
    """

    max_idle: int = 16
    built: int = 0
    reused: int = 0
    _idle: collections.OrderedDict = field(default_factory=collections.OrderedDict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def take(self, problem: DockingProblem, name: str, backend: str, scaled_dual_steps: bool) -> PooledAgent:
        """A pristine agent for vehicle ``name`` of ``problem``: an idle one restored, else a new one."""
        key = (repr(problem), name, backend, bool(scaled_dual_steps))
        while True:
            with self._lock:
                idle = self._idle.get(key)
                entry = idle.pop() if idle else None
                if idle is not None and not idle:
                    del self._idle[key]
            if entry is None:
                break
            if entry.snapshot.restore():
                with self._lock:
                    self.reused += 1
                return entry
        agent = DmpcAgent(problem, name, backend, scaled_dual_steps)
        with self._lock:
            self.built += 1
        return PooledAgent(agent, key)

    def give_back(self, entries) -> None:
        """Keep these agents for reuse (those with a pristine snapshot); the oldest idle ones go past ``max_idle``."""
        with self._lock:
            for entry in entries:
                if entry.snapshot is None:
                    continue
                self._idle.setdefault(entry.key, []).append(entry)
                self._idle.move_to_end(entry.key)
            while sum(len(v) for v in self._idle.values()) > self.max_idle:
                oldest = next(iter(self._idle))
                self._idle[oldest].pop(0)
                if not self._idle[oldest]:
                    del self._idle[oldest]

    def idle(self) -> int:
        """Agents kept for reuse now."""
        with self._lock:
            return sum(len(v) for v in self._idle.values())

    def clear(self) -> None:
        """Forget every idle agent."""
        with self._lock:
            self._idle.clear()


#: The process's pool (a campaign or tuning worker reuses its agents run after run).
AGENT_POOL = AgentPool()
