"""Build the project's FMUs (every folder of :data:`MODELS`) for FMI 2.0 and 3.0.

Each model lives in its own folder in the style of the Modelica Reference-FMUs
(``config.h``, ``model.c``, ``FMI2.xml``, ``FMI3.xml``, ``buildDescription.xml``);
``common/`` holds the wrappers shared by all models (``model.h``,
``cosimulation.c``, ``fmi2Functions.c``, ``fmi3Functions.c``).

For one model and one FMI version the build

1. assembles an unzipped FMU in a temporary folder: ``modelDescription.xml``
   (a copy of ``FMI2.xml`` or ``FMI3.xml``), ``sources/`` with the model, the
   common sources, the FMI headers shipped with FMPy and, for FMI 3.0,
   ``sources/buildDescription.xml``;
2. compiles the platform binary with :func:`fmpy.build.build_platform_binary`
   (CMake + the C compiler), always with ABSOLUTE paths, since CMake cannot
   find the sources from a relative one;
3. zips the folder into ``<out_dir>/<Model>-fmi2.fmu`` / ``<Model>-fmi3.fmu``.

An FMU newer than every file it is built from is not rebuilt (``force`` rebuilds).

Run it as ``python -m cosim.fmi.build [OUT_DIR]`` or through ``cosim fmu build``. The sources
live in the source tree's ``fmus/`` folder, beside the packages.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy
from fmpy.build import build_platform_binary

FMUS_DIR = Path(__file__).resolve().parents[2] / "fmus"
COMMON_DIR = FMUS_DIR / "common"
DEFAULT_OUT_DIR = FMUS_DIR / "build"

#: Model name (= modelIdentifier) -> source folder under ``fmus/``.
MODELS: dict[str, str] = {
    "Vehicle3DOF": "vehicle3dof",
    "Thrusters4": "thrusters4",
    "FossenVehicle": "fossenvehicle",
    "TypeFeedthrough": "typefeedthrough",
}

#: FMI version -> (model description file, wrapper source, file name suffix).
FMI_VERSIONS: dict[str, tuple[str, str, str]] = {
    "2.0": ("FMI2.xml", "fmi2Functions.c", "fmi2"),
    "3.0": ("FMI3.xml", "fmi3Functions.c", "fmi3"),
}

COMMON_SOURCES = ("model.h", "cosimulation.c")
FMI_HEADERS = {
    "2.0": ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
    "3.0": ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
}


class FMUBuildError(RuntimeError):
    """The FMU could not be assembled or compiled; the message names the model and version."""


def fmu_path(model_name: str, fmi_version: str, out_dir: Path | str = DEFAULT_OUT_DIR) -> Path:
    """Where :func:`build_fmu` writes the FMU of ``model_name`` for ``fmi_version``."""
    suffix = FMI_VERSIONS[fmi_version][2]
    return Path(out_dir).resolve() / f"{model_name}-{suffix}.fmu"


def _fmi_header_dir() -> Path:
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _input_files(model_name: str, fmi_version: str, model_dir: Path | None = None) -> list[Path]:
    model_dir = model_dir or FMUS_DIR / MODELS[model_name]
    description, wrapper, _ = FMI_VERSIONS[fmi_version]
    files = [model_dir / "config.h", model_dir / "model.c", model_dir / description, Path(__file__).resolve()]
    if fmi_version == "3.0":
        files.append(model_dir / "buildDescription.xml")
    files += [COMMON_DIR / name for name in (*COMMON_SOURCES, wrapper)]
    return files


def is_up_to_date(model_name: str, fmi_version: str, out_dir: Path | str = DEFAULT_OUT_DIR,
                  model_dir: Path | None = None) -> bool:
    """Whether the FMU exists and is newer than every file it is built from."""
    target = fmu_path(model_name, fmi_version, out_dir)
    if not target.is_file():
        return False
    built = target.stat().st_mtime
    return all(path.stat().st_mtime <= built for path in _input_files(model_name, fmi_version, model_dir))


def _assemble(model_name: str, fmi_version: str, unzip_dir: Path, model_dir: Path | None = None) -> None:
    model_dir = model_dir or FMUS_DIR / MODELS[model_name]
    description, wrapper, _ = FMI_VERSIONS[fmi_version]
    sources = unzip_dir / "sources"
    sources.mkdir(parents=True)
    shutil.copyfile(model_dir / description, unzip_dir / "modelDescription.xml")
    for name in ("config.h", "model.c"):
        shutil.copyfile(model_dir / name, sources / name)
    for name in (*COMMON_SOURCES, wrapper):
        shutil.copyfile(COMMON_DIR / name, sources / name)
    for name in FMI_HEADERS[fmi_version]:
        shutil.copyfile(_fmi_header_dir() / name, sources / name)
    if fmi_version == "3.0":
        shutil.copyfile(model_dir / "buildDescription.xml", sources / "buildDescription.xml")


def _zip(unzip_dir: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    # A unique temporary name + rename: concurrent builds never see a half-written FMU.
    handle, partial_name = tempfile.mkstemp(prefix=target.name, suffix=".partial", dir=target.parent)
    os.close(handle)
    partial = Path(partial_name)
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(unzip_dir.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(unzip_dir).as_posix())
    partial.replace(target)


def build_fmu(
    model_name: str, fmi_version: str, out_dir: Path | str = DEFAULT_OUT_DIR, force: bool = False, quiet: bool = True,
    model_dir: Path | str | None = None,
) -> Path:
    """Build one FMU.

    Parameters
    ----------
    model_name : str
        A key of :data:`MODELS`.
    fmi_version : {"2.0", "3.0"}
        The FMI version of the FMU.
    out_dir : path
        Folder for the ``.fmu`` (created if missing).
    force : bool
        Rebuild even when the FMU is up to date.
    quiet : bool
        Hide the CMake / compiler output (it is included in the error on failure).
    model_dir : path, optional
        A model folder outside ``fmus/`` (same layout; ``model_name`` is then its model identifier),
        e.g. the tests' fault-injecting FMU.

    Returns
    -------
    pathlib.Path
        The absolute path of the ``.fmu``.

    Raises
    ------
    FMUBuildError
        Unknown model or version, or CMake / the compiler failed.
    """
    model_dir = Path(model_dir).resolve() if model_dir is not None else None
    if model_dir is None and model_name not in MODELS:
        raise FMUBuildError(f"unknown model {model_name!r}; known: {', '.join(MODELS)}")
    if fmi_version not in FMI_VERSIONS:
        raise FMUBuildError(f"unknown FMI version {fmi_version!r}; known: {', '.join(FMI_VERSIONS)}")
    target = fmu_path(model_name, fmi_version, out_dir)
    if not force and is_up_to_date(model_name, fmi_version, out_dir, model_dir):
        return target
    with tempfile.TemporaryDirectory(prefix=f"{model_name}-fmi{fmi_version[0]}-") as temp:
        temp_dir = Path(temp).resolve()
        unzip_dir = temp_dir / "fmu"
        cmake_dir = temp_dir / "cmake"
        cmake_dir.mkdir()
        _assemble(model_name, fmi_version, unzip_dir, model_dir)
        try:
            if quiet:
                _build_quietly(build_platform_binary, unzip_dir, cmake_dir)
            else:
                build_platform_binary(unzip_dir, cmake_dir)
        except (subprocess.CalledProcessError, OSError) as error:
            details = getattr(error, "output", None) or ""
            raise FMUBuildError(f"building {model_name} (FMI {fmi_version}) failed: {error}\n{details}") from error
        _zip(unzip_dir, target)
    return target


def _build_quietly(build_platform_binary, unzip_dir: Path, cmake_dir: Path) -> None:
    """Run the FMPy build with the CMake output captured (shown only if it fails)."""
    log = tempfile.TemporaryFile(mode="w+")
    saved_stdout, saved_stderr = os.dup(1), os.dup(2)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        with contextlib.redirect_stdout(io.StringIO()):
            build_platform_binary(unzip_dir, cmake_dir)
    except subprocess.CalledProcessError as error:
        os.dup2(saved_stdout, 1)
        os.dup2(saved_stderr, 2)
        log.seek(0)
        raise subprocess.CalledProcessError(error.returncode, error.cmd, output=log.read()[-4000:]) from error
    finally:
        os.dup2(saved_stdout, 1)
        os.dup2(saved_stderr, 2)
        os.close(saved_stdout)
        os.close(saved_stderr)
        log.close()


def build_all(out_dir: Path | str = DEFAULT_OUT_DIR, force: bool = False) -> dict[str, dict[str, Path]]:
    """Build every model in every FMI version.

    Returns
    -------
    dict
        ``{"Vehicle3DOF": {"2.0": path, "3.0": path}, "Thrusters4": {...}}``.
    """
    return {
        model_name: {version: build_fmu(model_name, version, out_dir, force=force) for version in FMI_VERSIONS}
        for model_name in MODELS
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.fmi.build [OUT_DIR]``: build all FMUs and print their paths."""
    argv = sys.argv[1:] if argv is None else argv
    out_dir = Path(argv[0]) if argv else DEFAULT_OUT_DIR
    try:
        paths = build_all(out_dir)
    except FMUBuildError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for versions in paths.values():
        for path in versions.values():
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
