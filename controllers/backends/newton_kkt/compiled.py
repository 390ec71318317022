"""The Riccati path's generated functions, compiled (:mod:`controllers.codegen`) and bound to their buffers.

The Newton step with factors writes into one buffer whose tail is the
sensitivity step's input (:class:`~.buffers.SensitivityBuffers`), so the
factors are never copied; it shares its input buffer with the plain Newton step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace

import casadi as ca
import numpy as np

from controllers.backends.newton_kkt.buffers import BufferLayout
from controllers.backends.newton_kkt.description import StageStructure
from controllers.backends.newton_kkt.native import loop
from controllers.backends.newton_kkt.options import NewtonKktOptions
from controllers.backends.newton_kkt.riccati import riccati_functions
from controllers.backends.newton_kkt.sensitivity import sensitivity_step
from controllers.codegen import CFunction, VmFunction, compile_function
from controllers.errors import SolverError


@dataclass(frozen=True)
class CompiledSteps:
    """The Riccati path's functions, each called on its preallocated buffers (``fn.inp``, ``fn.out``).

    Attributes
    ----------
    layout : BufferLayout
        Where each quantity sits in the buffers.
    newton : CFunction or VmFunction
        The Newton step.
    newton_with_factors : CFunction or VmFunction or None
        The Newton step that also writes the factors for the sensitivity step
        (same input buffer as ``newton``); None without sensitivity steps.
    sensitivity : CFunction or VmFunction or None
        The sensitivity step; None without sensitivity steps.
    residual : CFunction or VmFunction or None
        The KKT error at a trial point; None without the line search (one
        library less per problem shape).
    """

    layout: BufferLayout
    newton: CFunction | VmFunction
    newton_with_factors: CFunction | VmFunction | None
    sensitivity: CFunction | VmFunction | None
    residual: CFunction | VmFunction | None

    def ready(self) -> None:
        """Wait for the background compilations and load the libraries."""
        for fn in (self.newton, self.newton_with_factors, self.sensitivity, self.residual):
            if fn is not None:
                fn.ready()


def compile_steps(stages: StageStructure, options: NewtonKktOptions) -> CompiledSteps:
    """Generate the Riccati path's functions for ``stages`` and start compiling them (or wrap them for CasADi's VM).

    The sensitivity step and the Newton step with factors only with
    ``options.sensitivity``; the residual function only with ``options.line_search``.
    """
    functions = riccati_functions(stages, options.sensitivity)
    sens = sensitivity_step(stages) if options.sensitivity else None
    layout = BufferLayout.of(stages)
    newton_layout, sens_layout = layout.newton, layout.sensitivity
    n_full = newton_layout.n_out + newton_layout.n_factors  # the step with factors' output
    _check_size(functions.newton, newton_layout.n_in, newton_layout.n_out)
    _check_size(functions.residual, layout.residual.n_in, layout.residual.n_out)
    tag = stages.problem.cache_tag

    def make(fun, suffix: str, name: str, n_in: int, n_out: int, **buffers):
        if options.compile:
            return CFunction(compile_function(fun, tag + suffix, options.codegen), name, n_in, n_out, **buffers)
        return VmFunction(fun, n_in, **buffers)

    newton = make(functions.newton, "_loop", "newton_riccati", newton_layout.n_in, newton_layout.n_out)
    residual = (make(functions.residual, "_resid", "newton_residual", layout.residual.n_in, layout.residual.n_out)
                if options.line_search else None)
    newton_with_factors = sensitivity = None
    if sens is not None:
        _check_size(functions.newton_with_factors, newton_layout.n_in, n_full)
        _check_size(sens, sens_layout.n_in, sens_layout.n_out)
        shared = np.zeros(n_full + sens_layout.n_in - newton_layout.n_factors)
        newton_with_factors = make(functions.newton_with_factors, "_factors", "newton_riccati", newton_layout.n_in,
                                   n_full, inp=newton.inp, out=shared[:n_full])
        sensitivity = make(sens, "_sens", "newton_sensitivity", sens_layout.n_in, sens_layout.n_out,
                           inp=shared[newton_layout.n_out:])
    return CompiledSteps(layout, newton, newton_with_factors, sensitivity, residual)


def _check_size(fun: ca.Function, n_in: int, n_out: int) -> None:
    """Raise :class:`SolverError` if ``fun``'s flat input or output is not the size the buffer layout says."""
    if (fun.size1_in(0), fun.size1_out(0)) != (n_in, n_out):
        raise SolverError(f"newton_kkt: {fun.name()} reads {fun.size1_in(0)} and writes {fun.size1_out(0)} numbers; "
                          f"the buffer layout has {n_in} and {n_out}")


class TimedFunction:
    """A generated function whose calls are counted and timed (an instrumentation hook: ``cosim bench``'s breakdown).

    The same calling convention as the function it wraps (``inp``, ``out``,
    ``ready()``, ``()``); two clock reads per call on top. The C Newton loop
    (:func:`native_loop`) adds its own calls of the wrapped function to the
    same ``counter``.
    """

    def __init__(self, fn: CFunction | VmFunction) -> None:
        self.fn = fn
        self.inp, self.out = fn.inp, fn.out
        #: ``[calls, seconds]``
        self.counter = np.zeros(2)

    @property
    def calls(self) -> int:
        return int(self.counter[0])

    @property
    def seconds(self) -> float:
        return float(self.counter[1])

    def ready(self) -> None:
        """Wait for the compiler and load the library (the wrapped function's)."""
        self.fn.ready()

    def __call__(self) -> np.ndarray:
        start = time.perf_counter()
        out = self.fn()
        self.counter[1] += time.perf_counter() - start
        self.counter[0] += 1
        return out


def native_loop(steps: CompiledSteps, fn, line_search: tuple[float, int, int]):
    """The C layer's Newton loop of step ``fn`` (``steps.newton`` or ``steps.newton_with_factors``), or None.

    None when ``fn`` or the residual function is not compiled C (CasADi's
    virtual machine: the Python loop then runs). ``line_search``: the
    largest KKT error it backtracks from, its memory and its trials.
    """
    newton, newton_counter = _compiled(fn)
    residual, residual_counter = _compiled(steps.residual) if steps.residual is not None else (None, None)
    if newton is None or (steps.residual is not None and residual is None):
        return None
    lay, rlay = steps.layout.newton, steps.layout.residual
    # (the loop copies the iterate from the start of the output, of the residual's input and of its own
    # current point: the layouts put it there)
    if not lay.y_lam_g.start == lay.state.start == rlay.point.start == 0:
        raise SolverError("newton_kkt: the C loop needs the iterate at the start of the Newton output and residual input")
    current = np.empty(lay.state.stop)
    layout = (lay.y_lam_g.stop, lay.masks.start, lay.masks.stop - lay.masks.start, lay.p.start, lay.p.stop - lay.p.start,
              lay.state.stop, lay.error, lay.checksum, lay.next_masks.start,
              rlay.p.start, rlay.error, rlay.checksum, rlay.next_masks.start)
    r = steps.residual
    return loop.NewtonLoop(newton.c_handle(), fn.inp, fn.out, residual.c_handle() if residual is not None else None,
                           r.inp if r is not None else None, r.out if r is not None else None, current, layout,
                           line_search, (newton_counter, residual_counter),
                           (fn, r, current, newton_counter, residual_counter))


def native_sensitivity(steps: CompiledSteps):
    """The C layer's sensitivity step (its call and acceptance test), or None when it is not compiled C."""
    step, counter = _compiled(steps.sensitivity)
    if step is None:
        return None
    lay, fn = steps.layout.sensitivity, steps.sensitivity
    if lay.carry.stop - lay.carry.start != lay.out_carry.stop - lay.out_carry.start:
        raise SolverError("newton_kkt: the sensitivity step's carry has another size in its input and output")
    layout = (lay.p.start, lay.p.stop - lay.p.start, lay.carry.start, lay.carry.stop - lay.carry.start,
              lay.out_carry.start, lay.out_checksum, lay.out_step)
    return loop.SensitivityStep(step.c_handle(), fn.inp, fn.out, layout, counter, (fn, counter))


def _compiled(fn) -> tuple[CFunction | None, np.ndarray | None]:
    """The compiled C function behind ``fn`` (None for CasADi's VM) and the call counter of its timing wrapper."""
    counter = None
    if isinstance(fn, TimedFunction):
        fn, counter = fn.fn, fn.counter
    return (fn if isinstance(fn, CFunction) else None), counter


def timed_steps(steps: CompiledSteps) -> tuple[CompiledSteps, dict[str, TimedFunction]]:
    """``steps`` with every function wrapped in a :class:`TimedFunction` (the wrappers by field name)."""
    timed = {f.name: TimedFunction(getattr(steps, f.name)) for f in fields(steps)
             if f.name != "layout" and getattr(steps, f.name) is not None}
    return replace(steps, **timed), timed
