"""Hostile and careless use (issue 17): each numbered case reproduced, then held.

Every test here first reproduced its failure on the code before the fix (a
traceback, a lost file, a silently accepted value) and asserts the behaviour
a user should get: a one-line error and exit status 2 before anything runs,
or nothing recorded lost.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
import typing
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import typer.main
from hil_helpers import CONFIGS, bench_config, wait_until_running
from hil_helpers import cosim as cosim_process
from typer.testing import CliRunner

from cosim.campaign.runner import run_campaign
from cosim.campaign.spec import campaign_from_dict
from cosim.campaign.store import timeseries_dataset
from cosim.cli.app import app
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.loop.session import scenario_loop
from cosim.plant.local import open_local_plant
from cosim.results.files import OutputFolder, current_umask
from links.mavlink.connection import free_ports
from links.mavlink.endpoint import MavlinkEndpoint

runner = CliRunner()
SHORT = ["--duration", "0.1", "--no-figures", "--set", "controller.N=5", "--set", "controller.backend=ipopt"]


def cosim(*args: str):
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def one_line_error(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert lines and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


# -- 5: non-finite numbers ---------------------------------------------------------


@pytest.mark.parametrize("override", ["controller.dt=.inf", "duration_s=.inf", "controller.kappa=.nan",
                                      "vehicles.v1.x0=[.nan,0,0,0,0,0]", "plant.vehicle.current_ne=[.inf,0]"])
def test_non_finite_values_are_config_errors_naming_the_field(override):
    field = override.split("=")[0].replace("vehicles.v1", "vehicles.0")
    with pytest.raises(ConfigError, match="finite number") as info:
        load_scenario("docking", [override])
    assert field.split(".")[0] in str(info.value)


def test_run_with_an_infinite_duration_exits_2_before_running(tmp_path):
    code, _, err = cosim("run", "docking", "--set", "duration_s=.inf", "--out", str(tmp_path / "out"))
    assert code == 2 and "duration_s" in one_line_error(err)
    assert not (tmp_path / "out").exists()


def test_a_campaign_with_an_infinite_value_is_refused_before_anything_runs(tmp_path):
    spec = {"name": "inf", "base": "docking", "set": {"duration_s": 0.1}, "sweep": {"axes": {"controller.dt": [0.05, float("inf")]}}}
    with pytest.raises(ConfigError, match="controller.dt = inf.*finite"):
        campaign_from_dict(spec)


# -- 6, 8: output folders ----------------------------------------------------------


def test_an_existing_file_as_out_is_refused_before_the_run(tmp_path):
    target = tmp_path / "a_file"
    target.write_text("keep me")
    code, _, err = cosim("run", "docking", *SHORT, "--out", str(target))
    assert code == 2 and "not a folder" in one_line_error(err)
    assert target.read_text() == "keep me"


def test_a_run_folder_holds_one_run(tmp_path):
    out = tmp_path / "run"
    assert cosim("run", "docking", *SHORT, "--out", str(out), "--set", "network.preset=ideal")[0] == 0
    assert (out / "events.parquet").exists()
    code, _, err = cosim("run", "docking", *SHORT, "--out", str(out))
    assert code == 2 and "--overwrite" in one_line_error(err)
    assert (out / "events.parquet").exists()  # refused: nothing touched
    assert cosim("run", "docking", *SHORT, "--out", str(out), "--overwrite")[0] == 0
    assert not (out / "events.parquet").exists()  # the previous run's files are gone, not mixed in
    assert json.loads((out / "metrics.json").read_text())["config"]["network"]["preset"] is None


def test_overwrite_clears_only_a_run_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a run folder"):
        with OutputFolder(tmp_path, overwrite=True):
            pass
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_one_writer_per_output_folder(tmp_path):
    with OutputFolder(tmp_path / "out"):
        with pytest.raises(ConfigError, match="another run is writing"):
            with OutputFolder(tmp_path / "out"):
                pass


# -- 7: one-line errors where tracebacks were --------------------------------------


def test_a_scenario_file_that_is_not_utf8_is_a_one_line_error(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: caf\xe9\n".encode("latin-1"))
    code, _, err = cosim("run", str(path))
    assert code == 2 and "not a UTF-8 text file" in one_line_error(err)


def test_report_on_a_corrupted_runs_table_is_a_one_line_error(tmp_path):
    (tmp_path / "campaign.json").write_text(json.dumps({"name": "x", "axes": [], "cases": []}))
    (tmp_path / "runs.parquet").write_bytes(b"PAR1 this is not parquet")
    code, _, err = cosim("report", str(tmp_path))
    assert code == 2 and "runs.parquet" in one_line_error(err)


# -- 9, 10: validation gaps ---------------------------------------------------------


def test_a_duration_shorter_than_one_control_period_is_refused(tmp_path):
    code, _, err = cosim("run", "docking", "--duration", "0.01", "--out", str(tmp_path / "out"))
    assert code == 2 and "shorter than one control period" in one_line_error(err)
    assert not (tmp_path / "out").exists()


def test_retry_failed_needs_resume(tmp_path):
    code, _, err = cosim("campaign", "smoke", "--retry-failed", "--out", str(tmp_path / "out"))
    assert code == 2 and "--resume" in one_line_error(err)


# -- 12 and results: modes, metadata, one dataset -------------------------------------


def test_results_follow_the_umask_and_carry_run_id_and_units(tmp_path):
    out = tmp_path / "run"
    assert cosim("run", "docking", *SHORT, "--out", str(out), "--set", "network.preset=ideal")[0] == 0
    expected = 0o666 & ~current_umask()
    for name in ("metrics.json", "timeseries.parquet", "events.parquet"):
        assert stat.S_IMODE(os.stat(out / name).st_mode) == expected, name
    run_id = json.loads((out / "metrics.json").read_text())["run_id"]
    for name in ("timeseries.parquet", "events.parquet"):
        schema = pq.read_schema(out / name)
        assert schema.metadata[b"run_id"].decode() == run_id
    schema = pq.read_schema(out / "timeseries.parquet")
    units = json.loads(schema.metadata[b"units"])
    assert units["v1.N"] == "m" and units["v1.psi"] == "rad" and units["v2.tau_N"] == "N.m" and units["time_s"] == "s"
    assert schema.field("v1.r").metadata[b"unit"] == b"rad/s"
    assert pq.read_schema(out / "events.parquet").field("time_ns").metadata[b"unit"] == b"ns"


def test_one_dataset_reads_every_run_of_a_campaign_with_its_swept_values(tmp_path, built_fmus):
    spec = {"name": "ds", "base": "docking", "figures": False,
            "set": {"duration_s": 0.1, "controller.N": 5, "controller.backend": "ipopt"},
            "sweep": {"axes": {"controller.L": [1, 2]}}}
    campaign = campaign_from_dict(spec)
    run_campaign(campaign, tmp_path / "c", jobs=1)
    table = timeseries_dataset(tmp_path / "c").to_table()
    assert sorted(set(table["controller.L"].to_pylist())) == [1, 2]
    assert set(table["run_id"].to_pylist()) == {c.run_id for c in campaign.cases}
    assert b"run_id" not in (table.schema.metadata or {})  # each row names its run; the union's schema names none
    assert table.num_rows == 2 * 2  # two steps per run
    mode = stat.S_IMODE(os.stat(tmp_path / "c" / "runs" / campaign.cases[0].run_id).st_mode)
    assert mode == 0o777 & ~current_umask()


# -- the CLI a user expects --------------------------------------------------------------


def test_version_help_units_suggestions_and_schema(tmp_path):
    code, out, _ = cosim("--version")
    assert code == 0 and out.startswith("cosim (dock-cosim) ")
    code, out, _ = cosim("fmu", "simulate", "--help")
    assert "Stop time [s]" in out  # units in brackets survive the help formatter
    code, _, err = cosim("run", "docking", "--set", "controller.bakend=ipopt")
    assert code == 2 and "did you mean 'backend'" in err
    code, _, err = cosim("run", "dockign")
    assert code == 2 and "did you mean 'docking'" in one_line_error(err)
    code, _, _ = cosim("config", "schema", "scenario", "--out", str(tmp_path / "s.json"))
    schema = json.loads((tmp_path / "s.json").read_text())
    assert code == 0 and "controller" in schema["properties"] and schema["additionalProperties"] is False


# -- 1, 2: signals ---------------------------------------------------------------------

COSIM = str(Path(sys.executable).with_name("cosim"))


@pytest.mark.slow
@pytest.mark.parametrize("signals", [(signal.SIGINT,), (signal.SIGTERM,), (signal.SIGINT, signal.SIGINT)])
def test_a_signal_stops_a_run_as_interrupted_and_a_second_never_loses_the_record(tmp_path, signals):
    """IPOPT's solves take most of the step: the signal lands in one (CasADi swallowed it before)."""
    port = free_ports("127.0.0.1")[0]
    out = tmp_path / "run"
    with MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=254) as gcs:
        proc = subprocess.Popen([COSIM, "run", "paper_table1", "--duration", "60", "--no-figures", "--out", str(out),
                                 "--set", "controller.backend=ipopt",
                                 "--set", f"telemetry={{connection: 'udpout:127.0.0.1:{port}'}}"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        # telemetry comes from inside the control loop: once it arrives, the loop is running
        first = gcs.recv(["LOCAL_POSITION_NED"], timeout_s=60)
        assert first is not None, "the run never reached its control loop"
        for sig in signals:
            proc.send_signal(sig)
            time.sleep(0.05)
        text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "interrupted" in metrics["error"], metrics["error"]
    steps = pq.read_table(out / "timeseries.parquet").num_rows
    assert 0 < steps < 1200  # it stopped early, and what ran is recorded


def test_a_signal_that_lands_in_the_progress_display_still_records_the_run(fmu_paths):
    """Found under load: a Ctrl-C raised inside the progress callback escaped the loop, and nothing was written."""
    cfg = load_scenario("docking", ["controller.N=10", "controller.L=4", "controller.backend=ipopt"], duration_s=1.0)

    def progress(done: int, total: int) -> None:
        if done == 3:
            raise KeyboardInterrupt

    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        outcome = loop.run(cfg.control_steps(), progress)
    assert outcome.interrupted and outcome.steps == 3 and loop.recorder.rows == 3


# -- HIL: 1 (second signal), 3 (two runs on one machine), 4 (a stray datagram) ---------------



@pytest.mark.slow
def test_a_second_signal_during_the_hil_stop_never_loses_the_record(tmp_path):
    out = tmp_path / "sil"
    proc = cosim_process("hil", str(CONFIGS / "sil_virtual.yaml"), "--duration", "30", "--out", str(out))
    wait_until_running(out, marker="warm-up")
    time.sleep(0.5)  # a few control steps
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)  # the second lands while the run stops and writes (the reproduction)
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop_reason"] == "received SIGINT" and metrics["zero_command_sent"]
    assert pq.read_table(out / "timeseries.parquet").num_rows == metrics["steps"] > 0


def test_a_claimed_bus_is_refused_to_a_second_run_and_auto_moves_beside_it(tmp_path):
    from cosim.config.hil import load_hil_config
    from cosim.hil.isolation import claim_instance

    hil, cfg = load_hil_config(bench_config(tmp_path))
    code = ("import sys, time; from cosim.hil.isolation import ResourceClaim; "
            "c = ResourceClaim(sys.argv[1:]); c.acquire(); print('held', flush=True); time.sleep(60)")
    from cosim.hil.isolation import shared_resources

    holder = subprocess.Popen([sys.executable, "-c", code, *shared_resources(hil, cfg)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=rf"is in use by another run \(pid {holder.pid}\).*--instance"):
            claim_instance(hil, cfg, 0)
        moved_hil, moved_cfg, claim, k = claim_instance(hil, cfg, "auto")
        with claim:
            assert k == 1
            assert moved_cfg.actuation.bus.options["port"] == cfg.actuation.bus.options["port"] + 1
            assert moved_hil.emulator.state_port == hil.emulator.state_port + 1
            assert not hasattr(moved_hil, "actuation")  # one copy: the emulator child reads the scenario's bus
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.slow
def test_two_hil_benches_on_one_machine_each_obey_only_their_own_controller(tmp_path):
    # Two benches on two shared cores: the light controller of bench_config, no real-time priority (which would let one run
    # starve the other's emulator) and watchdogs that tolerate a loaded machine. What is tested is that
    # neither emulator obeys the other run.
    config = bench_config(tmp_path, realtime_priority=None, state_timeout_s=5.0, max_consecutive_misses=100_000,
                          esc_timeout_s=30.0)
    first = cosim_process("hil", str(config), "--duration", "300", "--out", str(tmp_path / "a"))  # (stopped below)
    wait_until_running(tmp_path / "a")
    refused = cosim_process("hil", str(config), "--duration", "3", "--out", str(tmp_path / "refused"))
    text, _ = refused.communicate(timeout=120)
    assert refused.returncode == 2 and "in use by another run" in text, text
    second = cosim_process("hil", str(config), "--duration", "1", "--instance", "auto", "--out", str(tmp_path / "b"))
    second_output, _ = second.communicate(timeout=300)
    first.send_signal(signal.SIGINT)
    first_output, _ = first.communicate(timeout=120)
    for name, proc, output, code in (("a", first, first_output, 130), ("b", second, second_output, 0)):
        assert proc.returncode == code, output
        metrics = json.loads((tmp_path / name / "metrics.json").read_text())
        decoded = (tmp_path / name / "esc_emulator.log").read_text()
        # the emulator decoded exactly the RawCommands its own controller sent (none of the other run's)
        assert f"{metrics['commands_sent']} RawCommands decoded" in decoded, (name, metrics["commands_sent"], decoded[-400:])
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["instance"] == 1  # it ran beside the first


@pytest.mark.slow
def test_a_stray_datagram_on_the_multicast_group_is_counted_and_dropped(tmp_path):
    import socket

    import yaml

    config = bench_config(tmp_path, state_timeout_s=2.0)  # (the test is about the datagram, not the machine's load)
    bus = yaml.safe_load(config.read_text())["actuation"]["bus"]
    out = tmp_path / "noise"
    proc = cosim_process("hil", str(config), "--duration", "3", "--out", str(out))
    wait_until_running(out)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP) as sender:
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        sender.sendto(b"not a CAN frame \xff\x00", (bus["channel"], bus["options"]["port"]))
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames_malformed"] >= 1 and metrics["emulator_exit_code"] == 0


# -- scratch folders of killed processes ---------------------------------------------

_HOLD_A_SCRATCH_FOLDER = """
import sys
from cosim.scratch import ScratchFolder
folder = ScratchFolder("test")
print(folder.path, flush=True)
sys.stdin.read()
"""


def _process_holding_a_scratch_folder() -> tuple[subprocess.Popen, Path]:
    proc = subprocess.Popen([sys.executable, "-c", _HOLD_A_SCRATCH_FOLDER], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    return proc, Path(proc.stdout.readline().strip())


def test_the_scratch_folder_of_a_killed_process_is_swept_and_a_live_one_is_kept():
    from cosim.scratch import sweep_orphans

    killed, killed_folder = _process_holding_a_scratch_folder()
    alive, alive_folder = _process_holding_a_scratch_folder()
    try:
        killed.kill()  # SIGKILL: no finalizer, no atexit
        killed.wait(timeout=10)
        assert killed_folder.is_dir()
        removed = sweep_orphans(killed_folder.parent)
        assert killed_folder in removed and not killed_folder.exists()
        assert alive_folder.is_dir() and alive_folder not in removed
    finally:
        alive.communicate("", timeout=10)
    assert not alive_folder.exists()  # its owner's exit deleted it


def test_an_fmu_instance_leaves_no_folder_behind(fmu_paths):
    from cosim.fmi.fmu import FMUInstance

    fmu = FMUInstance(fmu_paths["Vehicle3DOF"])
    folder = fmu._unzip_dir
    assert (folder / "modelDescription.xml").is_file()
    fmu.close()
    assert not folder.exists()


# -- every numeric option of every command -------------------------------------------

#: What each command needs besides the option under test to get as far as its option checks.
_REQUIRED_ARGUMENTS = {
    "hil": ["hil_configs/sil_virtual.yaml"], "fmu simulate": ["fmus/build/Vehicle3DOF-fmi2.fmu"],
    "fmu export-ssp": ["out.ssp"], "campaign": ["smoke"], "report": ["."], "tune": ["docking", "--out", "tuned"],
    "autopilot-emulator": ["--connection", "udpout:127.0.0.1:9", "--connection", "udpout:127.0.0.1:9"],
    "esc-emulator": ["--interface", "virtual", "--channel", "numeric-options"],
    "can monitor": ["--interface", "virtual", "--channel", "numeric-options"],
}
#: Options whose value may be negative, and what it means then.
_NEGATIVE_ALLOWED = {"--nice": "a higher priority (needs CAP_SYS_NICE)", "--start-time": "an FMU that starts before 0"}
#: Options whose value may be 0, and what it means then (every other number option refuses 0).
_ZERO_MEANS = {
    ("autopilot-emulator", "--nice"): "the default priority", ("esc-emulator", "--nice"): "the default priority",
    ("autopilot-emulator", "--fs-pilot-input"): "ArduSub's FS_PILOT_INPUT 0: failsafe disabled",
    ("autopilot-emulator", "--fs-gcs-enable"): "ArduSub's FS_GCS_ENABLE 0: failsafe disabled",
    ("autopilot-emulator", "--initial-mode"): "ArduSub custom mode 0: STABILIZE",
    ("bench breakdown", "--profile"): "no profiling pass",
    ("bench campaign", "--memory-runs"): "no memory measurement",
    ("can monitor", "--listen-first"): "send at once",
    ("can monitor", "--duration"): "one table, then stop",
    ("fmu simulate", "--start-time"): "the default start",
    ("fmu simulate", "--stop-time"): "initialisation only: one row at the start time",
    ("report", "--worst"): "no worst runs listed",
    ("tune", "--check-seeds"): "no re-check of the best trial on unseen seeds",
    ("tune", "--sampler-seed"): "the sampler's seed 0, the default",
    ("tune", "--safety-net-budget"): "no solver budget: a run may hand any number of solves to the safety net",
}


def _numeric_options():
    def walk(command, path):
        for name, sub in getattr(command, "commands", {}).items():
            yield from walk(sub, [*path, name])
        for param in getattr(command, "params", []) if not getattr(command, "commands", None) else []:
            if type(param).__name__ != "TyperOption" or param.is_flag:
                continue
            if _is_number(param.type_descriptor.annotation):
                yield " ".join(path), param.opts[0]

    return sorted(set(walk(typer.main.get_command(app), [])))


def _is_number(annotation) -> bool:
    """``int``, ``float`` or an optional one (a list of numbers is checked by its items' type too)."""
    if annotation in (int, float):
        return True
    return any(_is_number(arg) for arg in typing.get_args(annotation) if arg is not type(None))


class _Hung(Exception):
    pass


def _invoke_or_hang(args: list[str], seconds: int = 20):
    """CliRunner.invoke, stopped by SIGALRM if the command starts working instead of refusing."""
    def alarm(*_):
        raise _Hung(" ".join(args))
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        return CliRunner().invoke(app, args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_numeric_options_are_discovered():
    options = _numeric_options()
    assert ("esc-emulator", "--step") in options and ("bench master", "--step") in options and len(options) > 20


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
@pytest.mark.parametrize(("command", "option"), _numeric_options())
def test_every_numeric_option_refuses_a_meaningless_value_before_working(command, option, value, tmp_path,
                                                                         monkeypatch, built_fmus):
    if value == "-1" and option in _NEGATIVE_ALLOWED:
        pytest.skip(f"{option} -1: {_NEGATIVE_ALLOWED[option]}")
    if value == "0" and (command, option) in _ZERO_MEANS:
        pytest.skip(f"{command} {option} 0: {_ZERO_MEANS[command, option]}")
    monkeypatch.chdir(tmp_path)
    root = Path(__file__).resolve().parents[1]
    needed = [str(root / a) if a.startswith(("hil_configs/", "fmus/")) else a
              for a in _REQUIRED_ARGUMENTS.get(command, [])]
    result = _invoke_or_hang([*command.split(), *needed, option, value])
    assert not isinstance(result.exception, _Hung), f"{command} {option} {value}: started working"
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert option in result.output
    assert "Traceback" not in result.output


def test_fmu_commands_check_their_files_before_working(tmp_path, fmu_paths):
    truncated = tmp_path / "truncated.fmu"
    truncated.write_bytes(fmu_paths["Vehicle3DOF"].read_bytes()[:3000])
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    cases = {
        ("fmu", "validate", str(truncated)): "not a zip archive",
        ("fmu", "simulate", str(fmu_paths["Vehicle3DOF"]), "--out", str(tmp_path)): "is a folder",
        ("fmu", "simulate", str(fmu_paths["Vehicle3DOF"]), "--out", str(a_file / "x.csv")): "is not a folder",
        ("fmu", "build", "--out", str(a_file)): "is not a folder",
    }
    for args, problem in cases.items():
        result = CliRunner().invoke(app, list(args))
        assert result.exit_code == 2 and problem in result.output, (args, result.output)
        assert len(result.output.strip().splitlines()) == 1
    written = tmp_path / "rows.csv"
    result = CliRunner().invoke(app, ["fmu", "simulate", str(fmu_paths["Vehicle3DOF"]), "--stop-time", "0.1",
                                      "--out", str(written)])
    assert result.exit_code == 0 and written.read_text().startswith('"time"')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "rows.csv", "truncated.fmu"]  # no temp file left
