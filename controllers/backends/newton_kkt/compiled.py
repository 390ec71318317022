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
    ``ready()``, ``()``); two clock reads per call on top.
    """

    def __init__(self, fn: CFunction | VmFunction) -> None:
        self.fn = fn
        self.inp, self.out = fn.inp, fn.out
        self.calls = 0
        self.seconds = 0.0

    def ready(self) -> None:
        """Wait for the compiler and load the library (the wrapped function's)."""
        self.fn.ready()

    def __call__(self) -> np.ndarray:
        start = time.perf_counter()
        out = self.fn()
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return out


def timed_steps(steps: CompiledSteps) -> tuple[CompiledSteps, dict[str, TimedFunction]]:
    """``steps`` with every function wrapped in a :class:`TimedFunction` (the wrappers by field name)."""
    timed = {f.name: TimedFunction(getattr(steps, f.name)) for f in fields(steps)
             if f.name != "layout" and getattr(steps, f.name) is not None}
    return replace(steps, **timed), timed
