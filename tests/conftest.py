"""Shared fixtures.

``built_fmus`` builds the project's FMUs once per test session (into
``fmus/build``, skipping the ones that are up to date) and returns their paths::

    {"Vehicle3DOF": {"2.0": Path, "3.0": Path}, "Thrusters4": {"2.0": Path, "3.0": Path}}

``fmu_paths`` is the FMI 2.0 set, model name -> path, as a scenario's plant takes it.

``small_closed_loop(overrides, duration_s)`` runs the `docking` scenario with
a small problem (N = 10, L = 4, the IPOPT reference: no code generation for
the solver) and the given ``--set`` overrides on the virtual clock; it returns
the recorded columns (without the wall-time ``step_ms``) and the loop.

``corrupted(path, member)`` copies a zip archive (an FMU, an SSP) with bytes of one member's compressed data
zeroed, so that its CRC check fails.

``--full`` (``make test-all``) runs the fuzz tests at their full example counts (see ``tests/sizes.py``).
The FMU build holds a file lock, so that pytest-xdist workers never build into ``fmus/build`` at once.
Under pytest-xdist (``make test``: ``-n 2``) each test file is one unit of work, so that module-scoped
fixtures run once, except the files that run the real-time HIL loop (:data:`REAL_TIME_FILES`): they form
one unit, run one after the other on one worker, so that two real-time runs never share the two cores.
A test that runs the HIL runtime in process (which asks for SCHED_FIFO and a nice value) hands the
test process back at the scheduling policy and nice value it had, so that the tests after it do not
run ahead of the real-time ones.
"""

from __future__ import annotations

import fcntl
import os
import zipfile
from pathlib import Path

import pytest
import sizes

from cosim.config.scenario import load_scenario
from cosim.loop.session import scenario_loop
from cosim.plant.local import open_local_plant
from cosim.plant.shipped import build_fmus

SMALL_DOCKING = ["controller.N=10", "controller.L=4", "controller.backend=ipopt"]
BUILD_LOCK = Path(__file__).resolve().parents[1] / "fmus" / "build" / ".lock"
#: Test files that run the HIL loop against the wall clock (deadlines, watchdogs, rates): one xdist unit.
REAL_TIME_FILES = frozenset({"test_ardusub.py", "test_hil.py", "test_hil_nodes.py", "test_reliability.py",
                             "test_telemetry_map.py"})


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--full", action="store_true", default=False,
                     help="run the fuzz tests at their full example counts (make test-all)")


def pytest_configure(config: pytest.Config) -> None:
    sizes.FULL = config.getoption("--full")


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """pytest-xdist: one unit per test file, the real-time files together in one (see the module docstring)."""
    from xdist.scheduler import LoadScopeScheduling

    class FileOrRealTimeScheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = nodeid.split("::", 1)[0]
            return "real-time HIL files" if Path(path).name in REAL_TIME_FILES else path

    return FileOrRealTimeScheduling(config, log)


@pytest.fixture(autouse=True)
def _scheduling_restored():
    """Put back the test process's scheduling policy and nice value after the test, if it changed them."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    yield
    if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
        os.sched_setscheduler(0, policy, param)
    if os.getpriority(os.PRIO_PROCESS, 0) != nice:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except PermissionError:  # (a lower nice value back needs CAP_SYS_NICE)
            pass


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, dict[str, Path]]:
    """Paths of the built FMUs, by model name then FMI version ("2.0", "3.0").

    One process builds at a time (a file lock): the second finds them up to date.
    """
    BUILD_LOCK.parent.mkdir(parents=True, exist_ok=True)
    with open(BUILD_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            return build_fmus()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def fmu_paths(built_fmus) -> dict[str, Path]:
    """The FMI 2.0 FMUs by model name (what ``plant.fmi_version: "2.0"``, the default, runs)."""
    return {model: versions["2.0"] for model, versions in built_fmus.items()}


@pytest.fixture
def small_closed_loop(fmu_paths):
    """A function ``(overrides, duration_s=1.0) -> (columns, loop)``: a short, small `docking` closed loop."""

    def run(overrides, duration_s: float = 1.0):
        cfg = load_scenario("docking", SMALL_DOCKING + list(overrides), duration_s=duration_s)
        with open_local_plant(cfg, fmu_paths) as plant:
            loop = scenario_loop(cfg, plant)
            outcome = loop.run(cfg.control_steps())
        assert outcome.error is None, outcome.error
        return {k: v for k, v in loop.recorder.arrays().items() if k != "step_ms"}, loop

    return run


@pytest.fixture
def corrupted(tmp_path):
    """``corrupted(path, member) -> Path``: a copy of the archive whose ``member`` fails its CRC check."""

    def copy(path: Path, member: str) -> Path:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo(member)
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)  # the member's data
        data = bytearray(Path(path).read_bytes())
        data[start:start + min(64, info.compress_size)] = bytes(min(64, info.compress_size))
        out = tmp_path / f"corrupt{Path(path).suffix}"
        out.write_bytes(bytes(data))
        return out

    return copy
