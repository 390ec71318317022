"""The Modelica Reference FMUs (issue 23, F): ``cosim fmu simulate`` gives ``fmpy.simulate_fmu``'s rows for all 14.

The C sources of Reference-FMUs v0.0.41 (2-Clause BSD, ``tests/reference_fmus/LICENSE.txt``)
are built here with gcc, as the project builds its own test FMUs: every
co-simulation model in FMI 2.0 and 3.0 (BouncingBall, Dahlquist, Feedthrough,
Resource, Stair, VanDerPol; StateSpace and Roberts are FMI 3.0 only). Stair asks to
end the simulation at t = 9 s (``terminateSimulation``, or ``fmi2Discard`` with
``fmi2Terminated``): FMPy records that step and stops, and so must we. StateSpace
has arrays whose dimensions are structural parameters.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from cosim.fmi.simulate import SimulationOptions, simulate

SOURCES = Path(__file__).parent / "reference_fmus"
MODELS = {
    "2": ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol"),
    "3": ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol", "StateSpace", "Roberts"),
}
PLATFORM = {"2": "linux64", "3": "x86_64-linux"}
#: Roberts' DefaultExperiment runs to 1e8 s on a 1 ms fixed step: hours, in FMPy as in our master.
STOP_TIME = {"Roberts": 1.0}
CASES = [(model, version) for version, models in MODELS.items() for model in models]


def build_reference_fmu(model: str, version: str, out: Path) -> Path:
    """One Reference FMU as its CMake build makes it: the model, the FMI wrapper, ``DISABLE_PREFIX``."""
    unzipped = out / f"{model}-fmi{version}"
    binaries = unzipped / "binaries" / PLATFORM[version]
    binaries.mkdir(parents=True)
    shutil.copy(SOURCES / model / f"FMI{version}.xml", unzipped / "modelDescription.xml")
    if (SOURCES / model / "y.txt").exists():  # Resource reads its resources/y.txt
        (unzipped / "resources").mkdir()
        shutil.copy(SOURCES / model / "y.txt", unzipped / "resources" / "y.txt")
    subprocess.run(["gcc", "-shared", "-fPIC", "-O0", "-DDISABLE_PREFIX", f"-DFMI_VERSION={version}",
                    "-I", str(SOURCES / "include"), "-I", str(SOURCES / model),
                    str(SOURCES / "src" / f"fmi{version}Functions.c"), str(SOURCES / "src" / "cosimulation.c"),
                    str(SOURCES / model / "model.c"), "-o", str(binaries / f"{model}.so"), "-lm"],
                   check=True, capture_output=True)
    fmu = out / f"{model}-fmi{version}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(unzipped.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(unzipped))
    return fmu


@pytest.fixture(scope="module")
def reference_fmus(tmp_path_factory) -> dict[tuple[str, str], Path]:
    out = tmp_path_factory.mktemp("reference_fmus")
    with ThreadPoolExecutor(2) as pool:
        paths = pool.map(lambda case: build_reference_fmu(*case, out), CASES)
        return dict(zip(CASES, paths))


@pytest.mark.parametrize("model, version", CASES, ids=[f"{m}-fmi{v}" for m, v in CASES])
def test_cosim_fmu_simulate_gives_fmpys_rows(reference_fmus, model, version):
    path = reference_fmus[model, version]
    stop = STOP_TIME.get(model)
    reference = simulate_fmu(str(path), stop_time=stop)
    ours = simulate(path, SimulationOptions(stop_time=stop))
    assert ours.error is None, ours.error
    # (FMPy adds up float steps, 0.69 comes out as 0.6900000000000001; our clock counts integer ns)
    np.testing.assert_allclose(ours.times_s, reference["time"], rtol=0, atol=1e-12)
    shared = [n for n in ours.names if n in reference.dtype.names]
    assert shared == list(reference.dtype.names[1:])
    types = {v.name: v.type for v in read_model_description(str(path)).modelVariables}
    assert {types[n] for n in set(ours.names) - set(shared)} <= {"String", "Binary"}  # FMPy records no text
    for name in shared:
        expected, actual = reference[name], np.asarray(ours.columns[name])
        assert actual.shape == expected.shape, name
        if model == "Roberts":  # stiff: FMPy's float time and our integer-ns clock part at the 8th digit
            np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-7, err_msg=name)
        else:
            np.testing.assert_array_equal(actual, expected, err_msg=name)


def test_an_fmu_that_asks_to_end_the_simulation_ends_it_with_that_step_recorded(reference_fmus):
    for version in ("2", "3"):
        result = simulate(reference_fmus["Stair", version], SimulationOptions())
        assert result.error is None
        assert result.times_s[-1] == 9.0 and result.columns["counter"][-1] == 10  # (the stop time is 10 s)
