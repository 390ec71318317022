"""Archives that reach out or blow up (issue 23, A5-A6).

A5: an SSP's component and ``.ssv`` ``source`` must lie inside the archive;
an absolute path, a URI or a ``..`` path is a one-line error naming it (the
outside file here is a real FMU the old code would have loaded).
A6: an FMU or SSP whose declared sizes or compression ratio pass the limits is
refused, naming the member, before anything is extracted.
"""

from __future__ import annotations

import shutil
import struct
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cosim.cli.app import app
from cosim.errors import ConfigError, FMUError
from cosim.fmi import fmu as fmu_module
from cosim.fmi.fmu import FMUInstance, extract_archive, read_fmu_description
from cosim.fmi.ssp import read_ssp

SSD = "SystemStructure.ssd"


@pytest.fixture(scope="module")
def vehicle_ssp(tmp_path_factory, built_fmus):
    out = tmp_path_factory.mktemp("ssp") / "vehicle.ssp"
    result = CliRunner().invoke(app, ["fmu", "export-ssp", str(out), "--scenario", "docking", "--vehicle", "v2"])
    assert result.exit_code == 0, result.output
    return out


def rewritten(ssp: Path, out: Path, old: str, new: str) -> Path:
    """A copy of ``ssp`` whose SSD has ``old`` replaced by ``new``."""
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == SSD:
                text = data.decode()
                assert old in text
                data = text.replace(old, new).encode()
            dst.writestr(info.filename, data)
    return out


def fmu_source(ssp: Path) -> str:
    with zipfile.ZipFile(ssp) as archive:
        return next(n for n in archive.namelist() if n.startswith("resources/Vehicle3DOF"))


# -- A5 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("make_source", [
    lambda outside: str(outside),                          # absolute
    lambda outside: f"file://{outside}",                   # a URI
    lambda outside: "../" * 12 + str(outside).lstrip("/"),  # out through ..
    lambda outside: "resources/../../" + outside.name,     # out through .. after a real folder
    lambda outside: "resources%2F..%2F..%2F" + outside.name,  # percent-encoded
])
def test_a_component_source_outside_the_archive_is_refused(vehicle_ssp, built_fmus, tmp_path, make_source):
    outside = Path(shutil.copy(built_fmus["Vehicle3DOF"]["2.0"], tmp_path / "Vehicle3DOF.fmu"))
    source = make_source(outside)
    bad = rewritten(vehicle_ssp, tmp_path / "bad.ssp", f'source="{fmu_source(vehicle_ssp)}"', f'source="{source}"')
    with pytest.raises(ConfigError, match="lies outside the archive") as info:
        read_ssp(bad)
    assert source in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("source", ["/etc/passwd", "../VehicleSystem.ssv", "resources/../../../../etc/hostname",
                                    "resources/../resources/VehicleSystem.ssv"])
def test_a_parameter_source_outside_the_archive_is_refused(vehicle_ssp, tmp_path, source):
    bad = rewritten(vehicle_ssp, tmp_path / "bad.ssp", 'source="resources/VehicleSystem.ssv"', f'source="{source}"')
    with pytest.raises(ConfigError, match=r"parameter source .* lies outside the archive") as info:
        read_ssp(bad)
    assert source in str(info.value)


def test_a_source_inside_the_archive_still_reads(vehicle_ssp):
    with read_ssp(vehicle_ssp) as ssp:
        assert set(ssp.components) == {"Thrusters", "Vehicle"}


def test_the_cli_gives_one_line(vehicle_ssp, tmp_path):
    bad = rewritten(vehicle_ssp, tmp_path / "bad.ssp", f'source="{fmu_source(vehicle_ssp)}"', 'source="/tmp/x.fmu"')
    result = CliRunner().invoke(app, ["fmu", "info", str(bad)])
    assert result.exit_code != 0 and "/tmp/x.fmu" in result.stderr and "Traceback" not in result.stderr


# -- A6 ---------------------------------------------------------------------------------


def declared_size(archive: Path, member: str, size: int) -> Path:
    """Patch the central directory so ``member`` declares ``size`` uncompressed bytes (as a crafted bomb does)."""
    data = bytearray(archive.read_bytes())
    name = member.encode()
    at = 0
    while (at := data.find(b"PK\x01\x02", at)) >= 0:
        name_len = struct.unpack_from("<H", data, at + 28)[0]
        if data[at + 46: at + 46 + name_len] == name:
            struct.pack_into("<I", data, at + 24, size)
            archive.write_bytes(bytes(data))
            return archive
        at += 4
    raise AssertionError(member)


def with_member(fmu: Path, out: Path, member: str, data: bytes) -> Path:
    shutil.copy(fmu, out)
    with zipfile.ZipFile(out, "a", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(member, data)
    return out


def test_a_highly_compressed_member_is_refused_before_extraction(built_fmus, tmp_path, monkeypatch):
    bomb = with_member(built_fmus["Vehicle3DOF"]["2.0"], tmp_path / "bomb.fmu", "resources/zeros.bin", bytes(64 * 2**20))
    assert bomb.stat().st_size < 2 * 2**20
    made = []
    monkeypatch.setattr(fmu_module, "ScratchFolder", lambda kind: made.append(kind))
    with pytest.raises(FMUError, match=r"'resources/zeros.bin' is compressed \d+ to 1.*zip bomb") as info:
        FMUInstance(bomb, "bomb")
    assert str(bomb) in str(info.value) and made == []  # nothing extracted
    with pytest.raises(FMUError, match="resources/zeros.bin"):
        extract_archive(bomb, "FMU", FMUError)
    assert made == []


def test_a_member_declaring_gigabytes_is_refused_naming_it(built_fmus, tmp_path):
    fmu = with_member(built_fmus["Vehicle3DOF"]["2.0"], tmp_path / "big.fmu", "resources/big.bin", b"x" * 1000)
    declared_size(fmu, "resources/big.bin", 3 * 2**30)
    with pytest.raises(FMUError, match=r"'resources/big.bin' would extract to 3221225472 bytes"):
        read_fmu_description(fmu)


def test_many_members_under_the_per_member_limit_still_pass_the_total(built_fmus, tmp_path, monkeypatch):
    monkeypatch.setattr(fmu_module, "MAX_ARCHIVE_BYTES", 10 * 2**20)
    monkeypatch.setattr(fmu_module, "MAX_COMPRESSION_RATIO", 10**9)
    fmu = with_member(built_fmus["Vehicle3DOF"]["2.0"], tmp_path / "many.fmu", "resources/a.bin", b"a" * 100)
    fmu = with_member(fmu, tmp_path / "many2.fmu", "resources/b.bin", b"b" * 100)
    for member in ("resources/a.bin", "resources/b.bin"):
        declared_size(fmu, member, 6 * 2**20)
    with pytest.raises(FMUError, match=r"more than 10485760 bytes .*'resources/b.bin'"):
        read_fmu_description(fmu)


def test_an_ssp_bomb_is_refused_naming_the_member(vehicle_ssp, tmp_path):
    bomb = with_member(vehicle_ssp, tmp_path / "bomb.ssp", "resources/zeros.bin", bytes(32 * 2**20))
    with pytest.raises(ConfigError, match=r"SSP member 'resources/zeros.bin'"):
        read_ssp(bomb)


def test_shipped_fmus_pass_the_limits(built_fmus):
    for versions in built_fmus.values():
        for path in versions.values():
            read_fmu_description(path)
