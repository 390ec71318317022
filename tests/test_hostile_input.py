"""Hostile input (issue 23: B10, B11, C12, C15, C16, C17, D18-D21, and E's messages), each case reproduced, then held.

Every test first reproduced its failure on the code before the fix (a traceback, a folder outside
``results/``, a silently kept value, a wedged run) and asserts what a user should get: a one-line
``error: ...`` before anything runs, or output that cannot act on a terminal.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from pydantic import BaseModel
from typer.testing import CliRunner

from cosim.campaign.spec import MAX_CASES, campaign_from_dict
from cosim.cli.app import app
from cosim.config import actuation, hil, plant, scenario
from cosim.config.base import folder_slug
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from links.errors import format_validation_error

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--duration", "0.1", "--no-figures", "--set", "controller.N=5", "--set", "controller.backend=ipopt"]


def cosim(*args: str):
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def one_line_error(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0]


def scenario_file(tmp_path: Path, name: str = "docking", extra: str = "") -> Path:
    text = (ROOT / "cosim" / "scenarios" / "docking.yaml").read_text()
    path = tmp_path / "scenario.yaml"
    path.write_text(text.replace("name: docking", f"name: {json.dumps(name)}", 1) + extra)
    return path


# -- B10: default output folders, D20: control characters, E: -o, every file listed -----------------------


@pytest.mark.parametrize(("name", "slug"), [("/etc", "etc"), ("../../../../root/.ssh", "root-ssh"),
                                            ("..", "scenario"), ("a\x1b[2Jb", "a-2Jb"), ("ü" * 100, "scenario"),
                                            ("x" * 200, "x" * 64)])
def test_a_name_becomes_one_safe_folder_name(name, slug):
    assert folder_slug(name, "scenario") == slug


def test_a_campaign_named_like_a_path_defaults_to_a_folder_under_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "c.yaml"
    spec.write_text(json.dumps({"name": "../../../../etc", "base": "docking", "set": {"duration_s": 0.1},
                                "sweep": {"axes": {"controller.L": [1, 2]}}}))
    code, out, _ = cosim("campaign", str(spec), "--dry-run")
    assert code == 0 and "-> results/campaigns/etc\n" in out, out


def test_a_run_named_like_a_path_and_a_terminal_escape_stays_under_results_and_is_escaped(tmp_path, monkeypatch,
                                                                                         built_fmus):
    monkeypatch.chdir(tmp_path)
    path = scenario_file(tmp_path, "../../evil/\x1b]0;pwned\x07\x1b[2J\rdocked yes")
    code, out, err = cosim("run", str(path), *SHORT)
    assert code == 0, (out, err)
    made = [p for p in (tmp_path / "results").iterdir()]
    assert len(made) == 1 and made[0].name.startswith("evil-0-pwned-2J-docked-yes-"), made
    assert not (tmp_path.parent / "evil").exists()
    assert "\x1b" not in out + err and "\x07" not in out + err and "\r" not in out + err
    assert "\\x1b]0;pwned" in out  # shown, escaped
    # every file the run wrote is named (events.parquet too, when there is one), and -o works as on campaign
    written = sorted(p.name for p in made[0].iterdir() if not p.name.startswith("."))
    assert f"/: {', '.join(written)}\n" in out and "timeseries.parquet" in written, (written, out[-300:])
    code, out, _ = cosim("run", "docking", *SHORT, "-o", str(tmp_path / "short"))
    assert code == 0 and (tmp_path / "short" / "metrics.json").is_file()


# -- B11: alias bombs, huge documents, huge values in errors, too many cases --------------------------------


def test_an_alias_bomb_is_refused_at_once(tmp_path):
    lines = ["name: bomb", "a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]  # 9^9 values in 1 KB
    (tmp_path / "bomb.yaml").write_text("\n".join(lines) + "\n")
    code, _, err = cosim("run", str(tmp_path / "bomb.yaml"))  # (it used to run for minutes at 1.6 GB and growing)
    assert code == 2 and "aliases are expanded" in one_line_error(err)


def test_a_recursive_alias_and_a_huge_document_are_refused(tmp_path):
    (tmp_path / "rec.yaml").write_text("name: r\nx: &a [1, *a]\n")
    with pytest.raises(ConfigError, match="refers to the value that contains it"):
        load_scenario(str(tmp_path / "rec.yaml"))
    (tmp_path / "big.yaml").write_text("name: big\n" + "# padding\n" * 500_000)
    with pytest.raises(ConfigError, match="bytes; a config file is at most"):
        load_scenario(str(tmp_path / "big.yaml"))


def test_a_huge_value_is_never_repeated_whole_in_an_error():
    class Small(BaseModel):
        x: int

    from pydantic import ValidationError

    with pytest.raises(ValidationError) as info:
        Small.model_validate({"x": [list(range(1000))] * 1000})
    assert len(format_validation_error(info.value, "f.yaml")) < 300
    with pytest.raises(ConfigError) as info:
        load_scenario("docking", ["vehicles.v1.x0=[" + ", ".join(["1"] * 10_000) + "]"])  # (20 kB of value)
    assert len(str(info.value)) < 400


def test_a_campaign_of_too_many_cases_is_refused_before_one_is_built_and_the_cap_can_be_raised():
    spec = {"name": "huge", "base": "docking", "set": {"duration_s": 0.1},
            "sweep": {"axes": {"seed": list(range(1000)), "controller.L": list(range(1, 1001))}}}
    with pytest.raises(ConfigError, match=r"1000000 cases, more than the cap of 5000.*--max-cases"):
        campaign_from_dict(spec)  # (counted from the axes' lengths: not 10^6 cases resolved first, hours)
    small = {**spec, "sweep": {"axes": {"seed": [0, 1, 2]}}}
    with pytest.raises(ConfigError, match="3 cases, more than the cap of 2"):
        campaign_from_dict(small, max_cases=2)
    assert len(campaign_from_dict(small, max_cases=3).cases) == 3
    code, _, err = cosim("campaign", "smoke", "--max-cases", "2", "--dry-run")
    assert code == 2 and "more than the cap of 2" in one_line_error(err)


def test_the_cli_default_cap_is_the_library_default():
    import typer.main

    command = typer.main.get_command(app).commands["campaign"]
    assert next(p for p in command.params if p.name == "max_cases").default == MAX_CASES


# -- C12: an absurd but finite start ---------------------------------------------------------------------


@pytest.mark.parametrize(("override", "problem"), [
    ("vehicles.v1.x0=[1e6,0,0,0,0,0]", "N = 1e+06 m is beyond the bound"),
    ("vehicles.v1.x0=[4,3,0,1e3,0,0]", "u = 1000 m/s is beyond the bound"),
    ("vehicles.v2.x0=[1,-2,1e4,0,0,0]", "psi = 10000 rad is beyond the bound"),
    ("vehicles.v1.x0=[100,0,0,0,0,0]", "starts 93.95 m from O_A, more than one horizon's reach (0.562 m at full thrust from rest) outside its objects.O_A.keep_within.v1 = 3 m"),
    ("objects.O_A.position=[1e5,0]", "N = 100000 m is beyond the bound +-10000 m of the scene"),
])
def test_an_absurd_start_is_refused_with_its_bound_before_anything_runs(override, problem):
    with pytest.raises(ConfigError, match="x0|position") as info:
        load_scenario("docking", [override])
    assert problem in str(info.value)


# -- C15: a full disk ------------------------------------------------------------------------------------


def test_a_full_disk_is_a_one_line_error_with_its_own_status_and_leaves_no_file(tmp_path, built_fmus):
    """The file-size limit makes the kernel answer EFBIG as a full disk answers ENOSPC (Python ignores SIGXFSZ)."""
    out = tmp_path / "rows.csv"
    fmu = ROOT / "fmus" / "build" / "Vehicle3DOF-fmi2.fmu"

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (1024 * 1024, resource.RLIM_INFINITY))

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "cosim", "fmu", "simulate", str(fmu), "--stop-time", "60", "--output-interval", "0.001",
                           "--out", str(out)], capture_output=True, text=True, preexec_fn=small_files, env=env,
                          timeout=300)
    assert proc.returncode == 3, (proc.stdout, proc.stderr)
    assert "no room to write" in one_line_error(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no partial rows.csv, no temp file


def test_a_device_as_the_output_file_is_refused_and_left_alone(built_fmus):
    fmu = ROOT / "fmus" / "build" / "Vehicle3DOF-fmi2.fmu"
    before = os.stat("/dev/full")
    code, out, err = cosim("fmu", "simulate", str(fmu), "--stop-time", "0.1", "--out", "/dev/full")
    assert code == 2 and "not a regular file" in one_line_error(err) and "wrote" not in out
    after = os.stat("/dev/full")
    assert (after.st_mode, after.st_rdev) == (before.st_mode, before.st_rdev)


# -- C16: tracebacks that were ---------------------------------------------------------------------------


@pytest.mark.parametrize(("override", "problem"), [
    ("controller.N=100000000000000000000", "controller.N: Input should be less than or equal to 1000"),
    ("controller.L=100000000000000000000", "controller.L: Input should be less than or equal to 1000"),
    ("objects.O_A.keep_within.v1=1e308", "objects.0.keep_within.v1: 1e+308 is beyond +-1e+09"),
    ("objects.O_A.keep_within.v1=3e4", "objects.0.keep_within.v1: Input should be less than or equal to 20000"),
    ("seed=100000000000000000000", "the largest magnitude a config number may have"),
    ("controller.kappa=1e300", "the largest magnitude a config number may have"),
    ("vehicles.².x0=[1,2,0,0,0,0]", "no item named '²'"),
    ("vehicles.vé.x0=[1,2,0,0,0,0]", "no item named 'vé'"),
])
def test_huge_numbers_and_non_ascii_paths_in_set_are_one_line_errors(override, problem):
    code, _, err = cosim("run", "docking", "--set", override)
    assert code == 2 and problem in one_line_error(err)


def test_a_yaml_nested_1000_deep_is_a_one_line_error(tmp_path):
    (tmp_path / "deep.yaml").write_text("name: deep\nx: " + "[" * 1000 + "]" * 1000 + "\n")
    code, _, err = cosim("run", str(tmp_path / "deep.yaml"))
    assert code == 2 and "nested more than 64 levels deep" in one_line_error(err)
    code, _, err = cosim("run", "docking", "--set", "x=" + "{a: " * 500 + "1" + "}" * 500)
    assert code == 2 and "--set x" in one_line_error(err)


def test_a_huge_array_dimension_in_fmu_simulate_is_a_one_line_error(tmp_path, built_fmus):
    source = ROOT / "fmus" / "build" / "TypeFeedthrough-fmi3.fmu"
    crafted = tmp_path / "huge.fmu"
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(crafted, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                at = text.index('name="Float64_array_output"')
                end = text.index('<Dimension start="3"/>', at)
                data = (text[:end] + '<Dimension start="4000000000000"/>' + text[end + 22:]).encode()
            dst.writestr(item, data)
    code, _, err = cosim("fmu", "simulate", str(crafted))
    assert code == 2 and "Float64_array_output 4000000000000" in one_line_error(err)


@pytest.mark.parametrize("address", ["http://127.0.0.1:8786", "tcp://127.0.0.1:notaport", "tcp://", "tcp://:8786",
                                     "tcp://127.0.0.1:0", "tcp://127.0.0.1:99999", "127.0.0.1:8786"])
def test_a_bad_scheduler_address_is_a_one_line_error(address):
    code, _, err = cosim("campaign", "smoke", "--scheduler", address)
    assert code == 2 and "--scheduler" in one_line_error(err)


# -- C17, D21, E: cosim report's input -----------------------------------------------------------------------


def _runs_table(directory: Path, run_ids: list[str]) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"case": range(len(run_ids)), "run_id": run_ids, "controller.L": [1 + k % 2 for k in range(len(run_ids))],
                  "status": "ok", "error": None, "docked": True, "t_dock_s": 10.0,
                  "max_bearing_violation_deg": 0.0, "final_distance_m": 0.1}).to_parquet(directory / "runs.parquet")


@pytest.mark.parametrize(("content", "problem"), [
    (b'{"name": "x", "axes": [{"path": "controller.L", "val', "not valid JSON (line 1"),
    (b"[]", "expected a JSON object"),
    (b'{"axes": 5}', "axes: expected a list"),
    (b'{"axes": [{"path": "controller.L"}]}', "axes.0 (controller.L): expected a non-empty list"),
    (b'{"axes": [{"path": "controller.L", "values": []}]}', "axes.0 (controller.L): expected a non-empty list"),
    (b'{"axes": [], "cases": [5]}', "cases: expected a list"),
    (b'{"name": "caf\xe9"}', "not a UTF-8 text file"),
])
def test_report_on_a_bad_campaign_json_is_a_one_line_error(tmp_path, content, problem):
    _runs_table(tmp_path, ["a", "b"])
    (tmp_path / "campaign.json").write_bytes(content)
    code, _, err = cosim("report", str(tmp_path))
    assert code == 2 and "campaign.json" in one_line_error(err) and problem in err


def test_report_on_a_foreign_runs_table_says_so(tmp_path):
    pd.DataFrame({"a": [1, 2], "b": [3, 4]}).to_parquet(tmp_path / "runs.parquet")
    code, _, err = cosim("report", str(tmp_path))
    assert code == 2 and "not a cosim campaign's runs table" in one_line_error(err)


def test_a_runs_table_alone_is_enough_for_a_report(tmp_path):
    _runs_table(tmp_path, ["a", "b", "c", "d"])
    code, out, err = cosim("report", str(tmp_path))
    assert code == 0, err
    report = (tmp_path / "report.md").read_text()
    assert "4 of 4 finished" in report and "`controller.L` (2 values)" in report


def test_report_counts_the_runs_finished_on_disk_that_the_table_misses(tmp_path):
    """After a kill -9 of the parent, runs.parquet held 1 row while 4 runs were complete on disk."""
    ids = [f"run{k}" for k in range(6)]
    _runs_table(tmp_path, ids[:1])
    manifest = {"name": "killed", "axes": [{"path": "controller.L", "values": [1, 2]}],
                "cases": [{"case": k, "run_id": r, "values": {}} for k, r in enumerate(ids)]}
    (tmp_path / "campaign.json").write_text(json.dumps(manifest))
    for run_id in ids[:4]:
        (tmp_path / "runs" / run_id).mkdir(parents=True)
        (tmp_path / "runs" / run_id / "metrics.json").write_text("{}")
    assert cosim("report", str(tmp_path))[0] == 0
    report = (tmp_path / "report.md").read_text()
    assert "4 runs are finished on disk" in report and "only 1 are in runs.parquet" in report
    assert "2 runs have not finished" in report


def test_the_shipped_runs_table_can_be_reported_again(tmp_path):
    import shutil

    shutil.copy(ROOT / "docs" / "acoustic_protocols" / "runs.parquet", tmp_path / "runs.parquet")
    code, _, err = cosim("report", str(tmp_path))
    assert code == 0, err
    assert "200 of 200 finished" in (tmp_path / "report.md").read_text()


# -- D18: duplicate keys ---------------------------------------------------------------------------------------


def test_a_duplicate_key_is_refused_naming_it_and_both_lines(tmp_path):
    path = scenario_file(tmp_path, extra="controller:\n  N: 5\n")
    first = next(k for k, line in enumerate(path.read_text().splitlines(), 1) if line.startswith("controller:"))
    with pytest.raises(ConfigError, match=rf"line \d+: duplicate key 'controller' \(first given on line {first}\)"):
        load_scenario(str(path))
    nested = tmp_path / "nested.yaml"
    nested.write_text("name: n\nsweep:\n  axes:\n    seed: [0, 1]\n    seed: [2]\n")
    code, _, err = cosim("campaign", str(nested))
    assert code == 2 and "line 5: duplicate key 'seed' (first given on line 4)" in one_line_error(err)


# -- D19: strict numbers ------------------------------------------------------------------------------------


@pytest.mark.parametrize("override", ["controller.dt=true", 'controller.N="2"', "controller.N=' 7 '",
                                      'controller.kappa="1e1"', "plant.step_s=false", 'seed="3"',
                                      "controller.N=2.0", "metrics.dock_radius_m=[0.3]"])
def test_a_number_field_takes_numbers_only(override):
    with pytest.raises(ConfigError, match=r"Input should be a valid (number|integer)"):
        load_scenario("docking", [override])


@pytest.mark.parametrize("override", ["network.bitrate_bps=true", 'network.latency_ms="5"',
                                      'network.edges={v1->v2: {mtu_bytes: "64"}}'])
def test_a_link_parameter_takes_numbers_only_and_names_the_set(override):
    with pytest.raises(ConfigError, match=r"^--set network\.\S+: .*Input should be a valid number"):
        load_scenario("docking", ["network.preset=ideal", override])


def test_whole_numbers_and_yaml_1_2_exponents_are_numbers():
    cfg = load_scenario("docking", ["controller.kappa=30", "controller.dt=5e-2", "plant.step_s=5E-3",
                                    "metrics.dock_hold_s=1"])
    assert cfg.controller.kappa == 30.0 and cfg.controller.dt == 0.05 and cfg.plant.step_s == 0.005
    assert isinstance(cfg.metrics.dock_hold_s, float)


def _config_models():
    for module in (scenario, plant, actuation, hil):
        for value in vars(module).values():
            if isinstance(value, type) and issubclass(value, BaseModel) and value.__module__ == module.__name__:
                yield value


def _numeric(annotation) -> bool:
    import typing

    if annotation in (int, float):
        return True
    return any(_numeric(a) for a in typing.get_args(annotation) if a is not type(None))


def test_every_number_field_of_every_config_model_is_strict():
    loose = []
    for model in _config_models():
        for name, field in model.model_fields.items():
            if _numeric(field.annotation):
                strict = any(getattr(m, "strict", False) for m in field.metadata)
                if not strict and not _strict_items(field.annotation):
                    loose.append(f"{model.__name__}.{name}")
    assert not loose, loose


def _strict_items(annotation) -> bool:
    """A container (tuple, list, dict) whose numbers are themselves strict."""
    import typing

    args = typing.get_args(annotation)
    metadata = [m for a in args for m in getattr(a, "__metadata__", ())]
    return any(getattr(m, "strict", False) for m in metadata) or any(_strict_items(a) for a in args)


# -- D21: messages that misled -------------------------------------------------------------------------------


def test_a_step_too_short_names_the_field_before_any_fmu_loads():
    with pytest.raises(ConfigError, match=r"--set plant.step_s: plant.step_s: a time step of 1e-308 s is shorter"):
        load_scenario("docking", ["plant.step_s=1e-308"])  # (validation: no FMU is opened)


# -- E: messages -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("args", "problem"), [
    (["run", "--duration", "abc"], "Invalid value for '--duration'"),
    (["run", "--no-such-option"], "No such option: --no-such-option"),
    (["campaign"], "Missing argument"),
    (["fmu", "simulate", "x.fmu", "--stop-time", "soon"], "Invalid value for '--stop-time'"),
    (["no-such-command"], "No such command"),
])
def test_click_errors_are_one_line_in_the_projects_form(args, problem):
    code, _, err = cosim(*args)
    assert code == 2 and problem in one_line_error(err) and "Usage:" not in err


def test_no_arguments_still_print_the_help():
    result = CliRunner().invoke(app, [])
    assert "Usage:" in result.output and "run" in result.output


def test_a_bad_set_value_names_the_set_not_the_file():
    code, _, err = cosim("run", "docking", "--set", "controller.dt=-1")
    line = one_line_error(err)
    assert line.startswith("error: --set controller.dt: ") and "docking.yaml" not in line


def test_output_that_is_not_a_terminal_is_not_wrapped(tmp_path):
    spec = tmp_path / "c.yaml"
    name = "a-campaign-name-far-longer-than-any-terminal-is-wide-" * 4
    spec.write_text(json.dumps({"name": name, "base": "docking", "set": {"duration_s": 0.1},
                                "sweep": {"axes": {"controller.L": [1, 2]}}}))
    code, out, _ = cosim("campaign", str(spec), "--dry-run", "--out", str(tmp_path / "o"))
    assert code == 0 and any(name in line for line in out.splitlines()), out


def test_python_dash_m_cosim_runs_the_command():
    proc = subprocess.run([sys.executable, "-m", "cosim", "--version"], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0 and proc.stdout.startswith("cosim (dock-cosim) ")


@pytest.mark.parametrize("loss, jitter", [('{kind: bernoulli, p: "0.1"}', None), ("{kind: bernoulli, p: true}", None),
                                          (None, '{kind: uniform, width_ms: "5"}'), (None, "{kind: normal, sigma_ms: false}")])
def test_jitter_and_loss_models_take_numbers_only(loss, jitter):
    """D19 inside the link settings too: a quoted or boolean number in a loss or jitter model is refused."""
    item = f"network.loss={loss}" if loss else f"network.jitter={jitter}"
    with pytest.raises(ConfigError, match="Input should be a valid number"):
        load_scenario("docking_acoustic", [item])
    assert load_scenario("docking_acoustic", ["network.loss={kind: bernoulli, p: 0}"])  # an integer is a number
