"""FMUs out of process (issue 23, C13/C14): native crashes and hangs contained, signals and run timeouts end a run.

The faulty FMU (``tests/fmus/faulty``: Vehicle3DOF with a fault at ``fault_time``
chosen by ``mode``: 1 segfault, 2 abort, 3 exit(3), 4 hang) is built from C once
per session into a temporary folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.clock import to_ns
from cosim.config.scenario import load_scenario
from cosim.errors import FMUError
from cosim.fmi.build import build_fmu
from cosim.fmi.fmu import FMUInstance
from cosim.fmi.master import FixedStepAlgorithm, System, TimeSeriesRecorder
from cosim.fmi.proxy import ProxyFMUInstance, check_loads, describe_exit
from cosim.plant.local import open_local_plant

FAULTY_SOURCES = Path(__file__).resolve().parent / "fmus" / "faulty"
STATES = ["N", "E", "psi", "u", "v", "r"]
MAPPING = ("{outputs: {N: N, E: E, psi: psi, u: u, v: v, r: r}, inputs: {tau_X: tau_X, tau_Y: tau_Y, tau_N: tau_N}, "
           "start: {N: N0, E: E0, psi: psi0, u: u0, v: v0, r: r0}}")
QUICK = ["controller.N=5", "controller.L=2", "controller.backend=ipopt"]
HOW = {1: "killed by SIGSEGV", 2: "killed by SIGABRT", 3: "exited with status 3"}


@pytest.fixture(scope="session")
def faulty_fmu(tmp_path_factory) -> Path:
    """The faulty FMU (FMI 2.0), built from C into a session temp folder."""
    return build_fmu("Faulty", "2.0", tmp_path_factory.mktemp("faulty"), model_dir=FAULTY_SOURCES)


def faulty_plant(fmu: Path, mode: int, fault_time: float, isolation: str | None = None) -> list[str]:
    """``--set`` overrides that make the faulty FMU every vehicle's plant."""
    extra = [f"plant.isolation={isolation}"] if isolation else []
    return [f"plant.fmu={fmu}", f"plant.mapping={MAPPING}",
            f"plant.parameters={{mode: {mode}, fault_time: {fault_time}}}", *extra]


def cosim_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", *args]


def child_env() -> dict:
    return {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "COLUMNS": "200"}


# ------------------------------------------------------------------ the master, directly


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_a_native_crash_in_do_step_is_an_fmu_error_naming_the_fmu_and_the_call(faulty_fmu, mode):
    system = System(FixedStepAlgorithm(to_ns(0.05)))
    system.add_fmu("v1.vehicle", faulty_fmu, to_ns(0.05), {"mode": mode, "fault_time": 0.2}, isolation="process")
    recorder = TimeSeriesRecorder(system, [f"v1.vehicle.{s}" for s in STATES])
    system.add_observer(recorder)
    system.setup(0)
    with system:
        with pytest.raises(FMUError) as caught:
            system.step_until(to_ns(1.0))
    message = str(caught.value)
    assert "\n" not in message
    assert "'v1.vehicle'" in message and "Faulty-fmi2.fmu" in message and "doStep at t = 0.2 s" in message
    assert HOW[mode] in message
    assert recorder.rows == 4  # the steps ending at 0.05 .. 0.2 s: everything before the crash is kept
    assert system.time_ns == to_ns(0.2)


def test_the_proxy_computes_what_the_in_process_instance_computes(built_fmus):
    rows = {}
    for isolation in ("in_process", "process"):
        system = System(FixedStepAlgorithm(to_ns(0.05)))
        system.add_fmu("thrusters", built_fmus["Thrusters4"]["3.0"], to_ns(0.01), isolation=isolation)
        system.add_fmu("vehicle", built_fmus["Vehicle3DOF"]["3.0"], to_ns(0.005), {"u0": 0.3, "substeps": 2},
                       isolation=isolation)
        system.connect_by_name("thrusters", "vehicle", ["tau_X", "tau_Y", "tau_N"])
        recorder = TimeSeriesRecorder(system, [f"vehicle.{s}" for s in STATES])
        system.add_observer(recorder)
        with system:
            system.setup(0)
            commands = system.input_writer([f"thrusters.cmd{i}" for i in range(1, 5)])
            for k in range(20):
                commands.write([0.5, -0.2, 0.1 * k, 0.3])
                system.step()
        rows[isolation] = recorder.as_array()
    assert isinstance(system.instance("vehicle"), ProxyFMUInstance)
    np.testing.assert_array_equal(rows["process"], rows["in_process"])
    assert np.ptp(rows["process"][:, 1]) > 0


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_every_fmi_type_crosses_the_process_boundary(built_fmus, version):
    path = built_fmus["TypeFeedthrough"][version]
    with FMUInstance(path) as local, ProxyFMUInstance(path) as remote:
        inputs = local.input_names
        for instance in (local, remote):
            instance.setup(0)
        for name in inputs:
            value = local.get(name)
            changed = (not value if isinstance(value, bool) else value + "x" if isinstance(value, str)
                       else value + b"\x01" if isinstance(value, bytes) else np.asarray(value) + 1
                       if isinstance(value, np.ndarray) else value + 1)
            local.set(name, changed)
            remote.set(name, changed)
        for instance in (local, remote):
            instance.do_step(0, to_ns(0.1))
        for name in local.output_names:
            np.testing.assert_array_equal(np.asarray(remote.get(name), dtype=object),
                                          np.asarray(local.get(name), dtype=object), err_msg=name)


def test_an_fmu_status_error_keeps_the_fmus_own_message_through_the_proxy(built_fmus):
    with ProxyFMUInstance(built_fmus["TypeFeedthrough"]["2.0"], "tf") as remote:
        remote.set_parameters({"fail_time": 0.0})
        remote.setup(0)
        with pytest.raises(FMUError, match=r"'tf'.*doStep at t = 0 s failed.*fail_time reached"):
            remote.do_step(0, to_ns(0.1))


def test_a_refused_write_is_reported_by_the_next_call(built_fmus):
    with ProxyFMUInstance(built_fmus["Vehicle3DOF"]["2.0"], "vehicle") as remote:
        remote.setup(0)
        remote.set_real(remote.real_block(["tau_X"]), [float("nan")])
        with pytest.raises(FMUError, match="tau_X is not finite"):
            remote.do_step(0, to_ns(0.1))


# ------------------------------------------------------------------ loading: truncated binaries


@pytest.fixture
def truncated_fmu(built_fmus, tmp_path) -> Path:
    """The shipped Vehicle3DOF (FMI 2.0) with its shared library cut to a third."""
    source = built_fmus["Vehicle3DOF"]["2.0"]
    target = tmp_path / "Truncated.fmu"
    with zipfile.ZipFile(source) as archive, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as out:
        for item in archive.infolist():
            data = archive.read(item)
            if item.filename.endswith(".so"):
                data = data[: len(data) // 3]
            out.writestr(item, data)
    return target


def test_loading_a_truncated_binary_is_a_one_line_error_not_a_dead_process(truncated_fmu):
    with pytest.raises(FMUError) as caught:
        ProxyFMUInstance(truncated_fmu, "v1.vehicle")
    message = str(caught.value)
    assert "Truncated.fmu" in message and "\n" not in message
    assert check_loads(truncated_fmu) is not None


def test_fmu_validate_reports_what_loading_reports(truncated_fmu, built_fmus):
    result = subprocess.run(cosim_command("fmu", "validate", str(truncated_fmu), str(built_fmus["Vehicle3DOF"]["2.0"])),
                            capture_output=True, text=True, env=child_env(), timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert any("Truncated.fmu" in line and "problem" in line for line in lines), result.stdout
    assert any("loading" in line and ("SIGBUS" in line or "cannot" in line) for line in lines), result.stdout
    assert any(line.endswith("Vehicle3DOF-fmi2.fmu: OK") for line in lines), result.stdout


def test_describe_exit_says_how_a_process_ended():
    assert describe_exit(-signal.SIGBUS).startswith("was killed by SIGBUS")
    assert describe_exit(3) == "exited with status 3"


# ------------------------------------------------------------------ the scenario's plant section


def test_a_users_fmu_file_runs_out_of_process_by_default_and_the_run_id_ignores_isolation(faulty_fmu, fmu_paths):
    auto = load_scenario("docking", [*QUICK, *faulty_plant(faulty_fmu, 0, 0.0)], duration_s=0.2)
    inside = load_scenario("docking", [*QUICK, *faulty_plant(faulty_fmu, 0, 0.0, "in_process")], duration_s=0.2)
    assert auto.run_id() == inside.run_id()
    with open_local_plant(auto, fmu_paths) as plant:
        assert isinstance(plant.fmus.system.instance("v1.vehicle"), ProxyFMUInstance)
    with open_local_plant(inside, fmu_paths) as plant:
        assert not isinstance(plant.fmus.system.instance("v1.vehicle"), ProxyFMUInstance)
    shipped = load_scenario("docking", QUICK, duration_s=0.2)
    with open_local_plant(shipped, fmu_paths) as plant:
        assert not isinstance(plant.fmus.system.instance("v1.vehicle"), ProxyFMUInstance)
    everything = load_scenario("docking", [*QUICK, "plant.isolation=process"], duration_s=0.2)
    with open_local_plant(everything, fmu_paths) as plant:
        assert isinstance(plant.fmus.system.instance("v1.vehicle"), ProxyFMUInstance)


# ------------------------------------------------------------------ cosim run


def test_cosim_run_with_a_segfaulting_plant_says_so_in_one_line_and_keeps_the_rows(faulty_fmu, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(cosim_command("run", "docking", "--duration", "1", "--no-figures", "--out", str(out),
                                          *[f"--set={item}" for item in QUICK + faulty_plant(faulty_fmu, 1, 0.5)]),
                            capture_output=True, text=True, env=child_env(), timeout=300)
    assert result.returncode == 1, result.stdout + result.stderr
    stopped = [line for line in result.stdout.splitlines() if "run stopped" in line]
    assert len(stopped) == 1, result.stdout
    assert "Faulty-fmi2.fmu" in stopped[0] and "doStep" in stopped[0] and "SIGSEGV" in stopped[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "SIGSEGV" in metrics["error"]
    assert pq.read_table(out / "timeseries.parquet").num_rows >= 5  # the steps before t = 0.5 s


def wait_for_line(stream, text: str) -> list[str]:
    """Read ``stream`` until a line containing ``text`` (or its end); the lines read."""
    lines = []
    for line in stream:
        lines.append(line)
        if text in line:
            break
    return lines


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_hanging_plant_is_ended_by_a_signal_with_its_record_written(faulty_fmu, tmp_path, signum):
    out = tmp_path / "run"
    process = subprocess.Popen(cosim_command("run", "docking", "--duration", "2", "--no-figures", "--out", str(out),
                                             *[f"--set={item}" for item in QUICK + faulty_plant(faulty_fmu, 4, 0.3)]),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=child_env())
    try:
        seen = wait_for_line(process.stderr, "Faulty: doStep hangs")
        assert seen and "doStep hangs" in seen[-1], "".join(seen)
        process.send_signal(signum)
        process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert pq.read_table(out / "timeseries.parquet").num_rows >= 3


# ------------------------------------------------------------------ campaigns: --run-timeout


def hanging_campaign(fmu: Path, isolation: str) -> dict:
    """One case whose plant hangs in its first doStep (fault_time 0)."""
    overrides = dict(item.split("=", 1) for item in faulty_plant(fmu, 4, 0.0, isolation))
    return {"name": "hang", "base": "docking", "figures": False,
            "set": {"duration_s": 0.5, "controller.N": 5, "controller.L": 2, "controller.backend": "ipopt"},
            "cases": [{key: yaml_value(value) for key, value in overrides.items()}]}


def yaml_value(text: str):
    import yaml

    return yaml.safe_load(text)


def test_cosim_campaign_run_timeout_records_a_hanging_run_as_timeout(faulty_fmu, tmp_path):
    import yaml

    spec = tmp_path / "hang.yaml"
    spec.write_text(yaml.safe_dump(hanging_campaign(faulty_fmu, "process")))
    out = tmp_path / "out"
    result = subprocess.run(cosim_command("campaign", str(spec), "--out", str(out), "-j", "1", "--run-timeout", "3"),
                            capture_output=True, text=True, env=child_env(), timeout=300)
    assert result.returncode == 1, result.stdout + result.stderr
    (run,) = (out / "runs").iterdir()
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "timeout", metrics.get("error")
    assert metrics["error"].startswith("run timeout: stopped after 3 s")
    table = pq.read_table(out / "runs.parquet").to_pydict()
    assert table["status"] == ["timeout"]


def test_a_run_stuck_where_no_signal_reaches_is_ended_by_the_parent(faulty_fmu, tmp_path, monkeypatch):
    from cosim.campaign import runner
    from cosim.campaign.spec import campaign_from_dict

    monkeypatch.setattr(runner, "STUCK_GRACE_S", 0.0)
    campaign = campaign_from_dict(hanging_campaign(faulty_fmu, "in_process"))  # hangs in C, in the worker itself
    result = runner.run_campaign(campaign, tmp_path / "out", jobs=1, run_timeout_s=1.0)
    assert (result.ran, result.failed) == (1, 1)
    (run,) = (tmp_path / "out" / "runs").iterdir()
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "timeout" and "stuck in a call no signal ends" in metrics["error"]


def test_a_run_timeout_must_be_a_positive_number_of_seconds(tmp_path):
    result = subprocess.run(cosim_command("campaign", "smoke", "--out", str(tmp_path / "out"), "--run-timeout", "0"),
                            capture_output=True, text=True, env=child_env(), timeout=120)
    assert result.returncode == 2 and "--run-timeout" in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_fmus_process_dies_with_its_parent(built_fmus):
    code = ("import sys; from cosim.fmi.proxy import ProxyFMUInstance; "
            f"p = ProxyFMUInstance({str(built_fmus['Vehicle3DOF']['2.0'])!r}); print(p.pid, flush=True); sys.stdin.read()")
    parent = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                              env=child_env())
    try:
        child_pid = int(parent.stdout.readline())
        watch = os.pidfd_open(child_pid)
    finally:
        parent.kill()
        parent.wait(timeout=60)
    import select

    try:
        ready, _, _ = select.select([watch], [], [], 60)  # readable once the child has ended
        assert ready, "the FMU's process outlived its parent"
    finally:
        os.close(watch)


def test_cosim_fmu_simulate_of_a_segfaulting_fmu_writes_the_rows_before_and_says_why(faulty_fmu, tmp_path):
    out = tmp_path / "rows.csv"
    result = subprocess.run(cosim_command("fmu", "simulate", str(faulty_fmu), "--set", "mode=1", "--set", "fault_time=0.2",
                                          "--stop-time", "1", "--output-interval", "0.1", "--output-file", str(out)),
                            capture_output=True, text=True, env=child_env(), timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    (error,) = result.stderr.splitlines()
    assert "Faulty-fmi2.fmu" in error and "doStep at t = 0.2 s" in error and "SIGSEGV" in error
    rows = out.read_text().splitlines()
    assert rows[0].startswith('"time"') or rows[0].startswith("time")
    assert len(rows) == 1 + 3  # the header, then t = 0, 0.1, 0.2


def test_cosim_fmu_simulate_of_a_hanging_fmu_is_ended_by_sigterm_with_the_rows_written(faulty_fmu, tmp_path):
    out = tmp_path / "rows.csv"
    process = subprocess.Popen(cosim_command("fmu", "simulate", str(faulty_fmu), "--set", "mode=4", "--set",
                                             "fault_time=0.2", "--stop-time", "1", "--output-interval", "0.1",
                                             "--output-file", str(out)),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    try:
        seen = wait_for_line(process.stderr, "Faulty: doStep hangs")
        assert seen and "doStep hangs" in seen[-1], "".join(seen)
        process.send_signal(signal.SIGTERM)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, stdout + stderr
    assert "interrupted at t = 0.2 s" in stderr
    assert len(out.read_text().splitlines()) == 1 + 3


def test_a_campaign_case_whose_plant_segfaults_fails_alone_with_the_reason(faulty_fmu, tmp_path):
    from cosim.campaign.runner import run_campaign
    from cosim.campaign.spec import campaign_from_dict

    overrides = {key: yaml_value(value) for key, value in (item.split("=", 1) for item in faulty_plant(faulty_fmu, 1, 0.2))}
    spec = {"name": "crash", "base": "docking", "figures": False,
            "set": {"duration_s": 0.5, "controller.N": 5, "controller.L": 2, "controller.backend": "ipopt", **overrides},
            "cases": [{"plant.parameters": {"mode": 1, "fault_time": 0.2}}, {"plant.parameters": {"mode": 0}}]}
    result = run_campaign(campaign_from_dict(spec), tmp_path / "out", jobs=2)
    assert (result.ran, result.failed) == (2, 1)
    table = pq.read_table(tmp_path / "out" / "runs.parquet").to_pydict()
    by_case = dict(zip(table["case"], zip(table["status"], table["error"])))
    assert by_case[1] == ("ok", None)
    status, error = by_case[0]
    assert status == "failed" and "SIGSEGV" in error and "doStep" in error and "WorkerLost" not in error


def test_a_stop_check_ends_a_hanging_call_where_signals_only_set_a_flag(faulty_fmu):
    from cosim.fmi.proxy import set_stop_check

    remote = ProxyFMUInstance(faulty_fmu, "v1.vehicle")
    previous = None
    try:
        remote.set_parameters({"mode": 4, "fault_time": 0.0})
        remote.setup(0)
        previous = set_stop_check(lambda: True)  # (as a flag set by a signal handler; asked while a call waits)
        with pytest.raises(FMUError, match=r"'v1.vehicle'.*doStep at t = 0 s stopped: a stop was asked for"):
            remote.do_step(0, to_ns(0.05))
        assert remote._process.poll() is not None  # the hung child is gone
        with pytest.raises(FMUError, match="refused: the FMU's process was stopped"):
            remote.do_step(0, to_ns(0.05))
    finally:
        set_stop_check(previous)
        remote.close()
