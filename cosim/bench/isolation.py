"""What running an FMU out of process costs: per step and at load, against the same FMU in process.

``python -m cosim.bench.isolation [STEPS] [REPEATS]`` loads the shipped
``Vehicle3DOF`` (FMI 2.0) through :meth:`cosim.fmi.master.System.add_fmu` with
``isolation="in_process"`` and ``"process"`` (:mod:`cosim.fmi.proxy`) and runs
the plants' loop: write the five inputs (one :class:`~cosim.fmi.master.InputWriter`
call), one master step, read the six states (one :class:`~cosim.fmi.master.OutputReader`
call). Repetitions are interleaved (in, out, in, out, ...) so both sides see the
same machine load; it prints the medians per step, per load, and the ratios
out / in. The figures are in docs/fmi.md.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

from cosim.clock import to_ns
from cosim.fmi.master import FixedStepAlgorithm, System

STATES = ("N", "E", "psi", "u", "v", "r")
INPUTS = {"tau_X": 2.0, "tau_Y": -1.0, "tau_N": 0.3, "current_N": 0.1, "current_E": -0.05}
STEP_NS = to_ns(0.05)


def one_run(fmu: Path, isolation: str, steps: int) -> tuple[float, float]:
    """(load + setup [s], mean time per step [s]) of one run."""
    start = time.perf_counter()
    system = System(FixedStepAlgorithm(STEP_NS))
    system.add_fmu("vehicle", fmu, STEP_NS, isolation=isolation)
    with system:
        system.setup(0)
        loaded = time.perf_counter() - start
        writer = system.input_writer([f"vehicle.{n}" for n in INPUTS])
        reader = system.output_reader([f"vehicle.{n}" for n in STATES])
        values = list(INPUTS.values())
        start = time.perf_counter()
        for _ in range(steps):
            writer.write(values)
            system.step()
            reader.read()
        stepping = (time.perf_counter() - start) / steps
    return loaded, stepping


def measure(fmu: Path, steps: int = 5000, repeats: int = 5) -> dict[str, dict[str, float]]:
    """Median load time and time per step, by isolation, over interleaved repetitions."""
    samples: dict[str, list[tuple[float, float]]] = {"in_process": [], "process": []}
    for _ in range(repeats):
        for isolation in samples:
            samples[isolation].append(one_run(fmu, isolation, steps))
    return {isolation: {"load_s": statistics.median(s[0] for s in runs),
                        "step_us": 1e6 * statistics.median(s[1] for s in runs)}
            for isolation, runs in samples.items()}


def main(argv: list[str] | None = None) -> int:
    """Print the medians and the ratios out of process / in process."""
    from cosim.plant.shipped import locate_fmus

    argv = sys.argv[1:] if argv is None else argv
    steps = int(argv[0]) if argv else 5000
    repeats = int(argv[1]) if len(argv) > 1 else 5
    result = measure(locate_fmus("2.0")["Vehicle3DOF"], steps, repeats)
    inside, outside = result["in_process"], result["process"]
    print(f"Vehicle3DOF FMI 2.0, {steps} steps x {repeats} (interleaved medians)")
    print(f"  per step   in process {inside['step_us']:8.1f} us   out of process {outside['step_us']:8.1f} us   "
          f"ratio {outside['step_us'] / inside['step_us']:.1f}")
    print(f"  load+setup in process {inside['load_s'] * 1e3:8.1f} ms   out of process {outside['load_s'] * 1e3:8.1f} ms   "
          f"ratio {outside['load_s'] / inside['load_s']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
