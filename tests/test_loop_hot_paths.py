"""The per-step and per-run shortcuts of the loop keep every record as it was.

The recorder works out a row's column names once per row shape (not per step),
the master's readers and writers move consecutive positions as slices, and a
process reads an unchanged FMU's model description once. Each is checked here
against what the plain way gives, including the odd cases (a name twice in a
row, a shape that changes, a vector longer than its names, a changed FMU file).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from controllers.model import INPUT_NAMES, STATE_NAMES
from cosim.clock import to_s
from cosim.errors import FMUError
from cosim.fmi import fmu as fmu_module
from cosim.fmi.fmu import read_fmu_description
from cosim.fmi.master import FixedStepAlgorithm, System, _as_slice
from cosim.loop.control_loop import Recorder, StepRecord


def dict_rows(records: list[StepRecord]) -> dict[str, list]:
    """The columns a recorder made before its shortcut: a dict per row, appended column by column."""
    columns: dict[str, list] = {}
    for rec in records:
        row: dict = {"time_s": to_s(rec.t_ns)}
        for name, x in rec.states.items():
            row.update(zip((f"{name}.{s}" for s in STATE_NAMES), np.asarray(x, dtype=float).tolist()))
            row.update(zip((f"{name}.{s}" for s in INPUT_NAMES), np.asarray(rec.taus[name], dtype=float).tolist()))
            if rec.commands is not None and np.ndim(rec.commands.get(name)) == 1:
                for k, c in enumerate(rec.commands[name]):
                    row[f"{name}.cmd{k + 1}"] = float(c)
        row.update(rec.controller_fields)
        row["step_ms"] = rec.step_wall_s * 1e3
        row.update(rec.timing)
        for key, value in row.items():
            columns.setdefault(key, []).append(value)
    return columns


def record(k: int, fields: dict | None = None, timing: dict | None = None, commands: dict | None = None,
           states: dict | None = None) -> StepRecord:
    rng = np.random.default_rng(k)
    states = states or {n: rng.normal(size=6) for n in ("v1", "v2")}
    taus = {n: rng.normal(size=3) for n in states}
    fields = {"v1.mu": float(rng.normal()), "v1.stale_rounds": k, "v2.data_age_ms": float("nan")} if fields is None else fields
    return StepRecord(k, k * 50_000_000, states, taus, commands, fields, 1e-3 * (k + 1), [1e-4] * k, timing or {})


def recorded(records: list[StepRecord]) -> Recorder:
    recorder = Recorder()
    for rec in records:
        recorder.append(rec)
    return recorder


def assert_same_columns(got: dict[str, list], expected: dict[str, list]) -> None:
    assert list(got) == list(expected)
    for name in expected:
        np.testing.assert_array_equal(np.asarray(got[name]), np.asarray(expected[name]), err_msg=name)
        assert [type(v) for v in got[name]] == [type(v) for v in expected[name]], name


def test_the_recorder_makes_the_columns_a_dict_per_row_made():
    records = [record(k) for k in range(5)]
    recorder = recorded(records)
    assert_same_columns(recorder.columns, dict_rows(records))
    assert recorder.rows == 5
    assert recorder.solve_times_s == [1e-4] * 10
    assert recorder.step_times_s == [1e-3 * (k + 1) for k in range(5)]


def test_the_recorder_with_thruster_commands_and_timing_fields():
    commands = {"v1": np.array([0.1, -0.2, 0.3, 0.0]), "v2": np.arange(4, dtype=np.float32)}
    records = [record(k, timing={"latency_ms": 0.5 * k, "deadline_miss": k == 2}, commands=commands) for k in range(4)]
    assert_same_columns(recorded(records).columns, dict_rows(records))


def test_a_row_whose_shape_changes_gets_its_new_columns_where_a_dict_puts_them():
    records = [record(0), record(1, fields={"v1.mu": 1.0}), record(2, fields={"v2.extra": 2.0, "v1.mu": 3.0}),
               record(3, commands={"v2": [1, 2, 3, 4]})]
    assert_same_columns(recorded(records).columns, dict_rows(records))


def test_a_name_twice_in_a_row_keeps_its_last_value_in_its_first_place():
    records = [record(k, fields={"time_s": 99.0 + k, "v1.N": -1.0, "x": 1.0}) for k in range(3)]
    assert_same_columns(recorded(records).columns, dict_rows(records))


def test_values_past_a_vehicles_names_are_dropped_as_zip_drops_them():
    records = [record(k, states={"v1": np.arange(8.0), "v2": [1, 2, 3]}) for k in range(2)]
    assert_same_columns(recorded(records).columns, dict_rows(records))


def test_consecutive_positions_become_a_slice_others_stay_an_index():
    assert _as_slice(np.array([3, 4, 5], dtype=np.intp)) == slice(3, 6)
    assert _as_slice(np.array([0], dtype=np.intp)) == slice(0, 1)
    for positions in ([0, 2, 4], [5, 4, 3], []):
        array = np.array(positions, dtype=np.intp)
        assert _as_slice(array) is array


def test_readers_and_writers_in_any_order_of_names(fmu_paths):
    names = ("N", "E", "psi", "u", "v", "r")
    with System(FixedStepAlgorithm(50_000_000)) as system:
        for vehicle in ("a", "b"):
            system.add_fmu(f"{vehicle}.vehicle", fmu_paths["Vehicle3DOF"], 5_000_000, {"u0": 0.5 if vehicle == "a" else -0.25})
        system.setup(0)
        forces = [f"{v}.vehicle.{f}" for f in ("tau_X", "tau_Y", "tau_N") for v in ("a", "b")]  # interleaved
        system.input_writer(forces).write([1.0, -2.0, 0.5, 0.25, 0.0, 0.125])
        system.step()
        in_order = [f"{v}.vehicle.{n}" for v in ("a", "b") for n in names]
        interleaved = [f"{v}.vehicle.{n}" for n in names for v in ("a", "b")]
        x = system.output_reader(in_order).read()
        y = system.output_reader(interleaved).read()
        np.testing.assert_array_equal(y, x.reshape(2, 6).T.ravel())
        one_by_one = [system.instance(q.rsplit(".", 1)[0]).get(q.rsplit(".", 1)[1]) for q in in_order]
        np.testing.assert_array_equal(x, one_by_one)
        assert system.instance("a.vehicle").get("tau_X") == 1.0
        assert system.instance("b.vehicle").get("tau_X") == -2.0


@pytest.fixture
def no_kept_descriptions(monkeypatch):
    monkeypatch.setattr(fmu_module, "_DESCRIPTIONS", type(fmu_module._DESCRIPTIONS)())
    return fmu_module._DESCRIPTIONS


def test_an_unchanged_fmu_is_described_once_a_changed_one_again(fmu_paths, tmp_path, no_kept_descriptions, monkeypatch):
    path = tmp_path / "plant.fmu"
    shutil.copyfile(fmu_paths["Vehicle3DOF"], path)
    reads = []
    real = fmu_module._read_checked_description
    monkeypatch.setattr(fmu_module, "_read_checked_description", lambda p: reads.append(p) or real(p))
    first = read_fmu_description(path)
    assert read_fmu_description(str(path)) is first
    assert len(reads) == 1
    shutil.copyfile(fmu_paths["Thrusters4"], path)  # the same file, another content
    second = read_fmu_description(path)
    assert len(reads) == 2
    assert (first.coSimulation.modelIdentifier, second.coSimulation.modelIdentifier) == ("Vehicle3DOF", "Thrusters4")
    path.write_bytes(b"not a zip")
    with pytest.raises(FMUError, match="not an FMU"):
        read_fmu_description(path)
    path.unlink()
    with pytest.raises(FMUError, match="FMU file not found"):
        read_fmu_description(path)


def test_a_file_that_fails_a_check_is_not_kept(tmp_path, no_kept_descriptions):
    path = tmp_path / "broken.fmu"
    path.write_bytes(b"PK\x05\x06" + bytes(18))  # an empty zip archive: no modelDescription.xml
    for _ in range(2):
        with pytest.raises(FMUError, match="no modelDescription.xml"):
            read_fmu_description(path)
    assert not no_kept_descriptions


def test_the_same_bytes_under_another_path_are_the_same_description(fmu_paths, tmp_path, no_kept_descriptions):
    copy = tmp_path / "copy.fmu"  # (an SSP's component, extracted anew for every run)
    shutil.copyfile(fmu_paths["Vehicle3DOF"], copy)
    assert read_fmu_description(copy) is read_fmu_description(fmu_paths["Vehicle3DOF"])
    assert len(no_kept_descriptions) == 1


def test_the_process_keeps_a_bounded_number_of_descriptions(built_fmus, no_kept_descriptions, monkeypatch):
    monkeypatch.setattr(fmu_module, "_KEPT_DESCRIPTIONS", 2)
    paths = [built_fmus["Vehicle3DOF"]["2.0"], built_fmus["Thrusters4"]["2.0"], built_fmus["Vehicle3DOF"]["3.0"]]
    descriptions = [read_fmu_description(path) for path in paths]
    assert list(no_kept_descriptions.values()) == descriptions[1:]
