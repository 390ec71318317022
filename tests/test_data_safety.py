"""Data loss (issue 23, A1-A3): only what the project wrote, and marked as its own, is ever deleted.

A1 ``--overwrite`` removes only what a marked run wrote and refuses a folder
holding anything else (a foreign ``metrics.json`` proves nothing; a symlink is
never followed). A2 ``campaign --resume`` adopts only a marked campaign folder.
A3 the scratch sweep deletes only marked scratch folders whose owner is gone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cosim.campaign.spec import load_campaign
from cosim.campaign.store import prepare_out_dir
from cosim.cli.app import app
from cosim.errors import ConfigError
from cosim.results.files import RUN_MARKER, FolderLock, OutputFolder, clear_run_folder, run_folder_marker
from cosim import scratch
from cosim.scratch import PREFIX, ScratchFolder, sweep_orphans

SHORT = ["--duration", "0.1", "--no-figures", "--set", "controller.N=5", "--set", "controller.backend=ipopt"]


def user_files(folder: Path) -> dict[str, str]:
    """A user's thesis, notes and data in ``folder``; returns what each holds."""
    files = {"thesis.tex": "\\documentclass{article}", "sub/data.csv": "1,2,3", "docs/paper.tex": "paper"}
    for rel, text in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)
    return files


def assert_intact(folder: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        assert (folder / rel).read_text() == text, rel


def a_run(folder: Path, kind: str = "run", fail: bool = False) -> None:
    """What a run does with its folder: claim it, write its outputs (then fail to start, if ``fail``)."""
    with pytest.raises(RuntimeError) if fail else _nothing():
        with OutputFolder(folder, overwrite=True, kind=kind, run_id="r1"):
            (folder / "metrics.json").write_text("{}")
            (folder / "figures").mkdir()
            (folder / "figures" / "trajectories.png").write_bytes(b"png")
            if fail:
                raise RuntimeError("start failed")


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


# -- A1: --overwrite ---------------------------------------------------------------------


def test_a_foreign_metrics_json_does_not_make_a_folder_clearable(tmp_path):
    files = {**user_files(tmp_path), "metrics.json": '{"mine": true}'}
    (tmp_path / "metrics.json").write_text(files["metrics.json"])
    with pytest.raises(ConfigError, match="not a run folder of dock-cosim"):
        with OutputFolder(tmp_path, overwrite=True):
            pass
    assert_intact(tmp_path, files)


@pytest.mark.parametrize("marker", ['{"tool": "other", "kind": "run"}', "not json", '["dock-cosim"]'])
def test_a_marker_of_another_tool_or_garbage_is_not_ours(tmp_path, marker):
    files = user_files(tmp_path)
    (tmp_path / RUN_MARKER).write_text(marker)
    with pytest.raises(ConfigError, match="not a run folder"):
        clear_run_folder(tmp_path)
    assert_intact(tmp_path, files)


def test_a_marked_run_folder_with_a_users_file_is_refused_naming_it_and_nothing_goes(tmp_path):
    a_run(tmp_path)
    files = user_files(tmp_path)
    with pytest.raises(ConfigError, match=r"holds (docs|sub|thesis)"):
        with OutputFolder(tmp_path, overwrite=True):
            pass
    assert_intact(tmp_path, files)
    assert (tmp_path / "metrics.json").exists()  # refused before anything was deleted


def test_a_users_file_inside_a_run_written_folder_is_refused(tmp_path):
    a_run(tmp_path)
    (tmp_path / "figures" / "my_drawing.svg").write_text("svg")
    with pytest.raises(ConfigError, match="figures/my_drawing.svg"):
        clear_run_folder(tmp_path)
    assert (tmp_path / "figures" / "my_drawing.svg").read_text() == "svg"


@pytest.mark.parametrize("link_name", ["figures", "metrics.json", "timeseries.parquet", "sub"])
def test_a_symlink_is_never_followed_out_of_the_folder(tmp_path, link_name):
    outside = tmp_path / "home"
    outside.mkdir()
    files = user_files(outside)
    out = tmp_path / "out"
    out.mkdir()
    a_run(out)
    target = outside if link_name in ("figures", "sub") else outside / "thesis.tex"
    if link_name == "figures":
        for p in (out / "figures").iterdir():
            p.unlink()
        (out / "figures").rmdir()
    elif link_name == "metrics.json":
        (out / "metrics.json").unlink()
    (out / link_name).symlink_to(target)
    with pytest.raises(ConfigError, match=f"symlink {link_name}"):
        with OutputFolder(out, overwrite=True):
            pass
    assert_intact(outside, files)


def test_an_output_folder_that_is_a_symlink_to_a_users_folder_is_refused(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    files = user_files(home)
    (tmp_path / "out").symlink_to(home)
    with pytest.raises(ConfigError):
        with OutputFolder(tmp_path / "out", overwrite=True):
            pass
    assert_intact(home, files)


def test_overwrite_of_a_runs_own_folder_removes_what_it_wrote(tmp_path):
    a_run(tmp_path)
    marker = run_folder_marker(tmp_path)
    assert marker["tool"] == "dock-cosim" and marker["run_id"] == "r1"
    assert {"metrics.json", "figures/", "figures/trajectories.png"} <= set(marker["files"])
    with OutputFolder(tmp_path, overwrite=True) as out:
        assert sorted(p.name for p in out.iterdir()) == [".cosim-run", ".lock"]


def test_a_killed_runs_folder_is_ours_by_its_marker_written_at_claim(tmp_path):
    """A run killed with SIGKILL never lists its files; its marker (written at claim) and kind still do."""
    script = (f"import os; from pathlib import Path; from cosim.results.files import OutputFolder\n"
              f"with OutputFolder(Path({str(tmp_path)!r}), kind='run', run_id='k'):\n"
              f"    Path({str(tmp_path)!r}, 'timeseries.parquet').write_bytes(b'PAR1')\n"
              f"    os.kill(os.getpid(), 9)\n")
    assert subprocess.run([sys.executable, "-c", script], env=os.environ).returncode == -9
    assert run_folder_marker(tmp_path)["files"] == []
    with OutputFolder(tmp_path, overwrite=True):
        assert not (tmp_path / "timeseries.parquet").exists()


def test_a_failed_hil_start_leaves_a_folder_overwrite_can_reuse(tmp_path):
    """Section E: .lock, can.blf, hil.log and an empty .tlog after a failed start; --overwrite reuses it."""
    with pytest.raises(RuntimeError):
        with OutputFolder(tmp_path, kind="hil", run_id="h"):
            for name in ("can.blf", "hil.log", "telemetry.tlog"):
                (tmp_path / name).write_bytes(b"" if name.endswith("tlog") else b"x")
            raise RuntimeError("the bus could not be opened")
    assert {"can.blf", "hil.log", "telemetry.tlog"} <= set(run_folder_marker(tmp_path)["files"])
    with OutputFolder(tmp_path, overwrite=True, kind="hil"):
        assert not (tmp_path / "can.blf").exists()


def test_cosim_run_overwrite_refuses_a_run_folder_a_user_added_to(tmp_path):
    out = tmp_path / "run"
    runner = CliRunner()
    assert runner.invoke(app, ["run", "docking", *SHORT, "--out", str(out)]).exit_code == 0
    assert {"metrics.json", "timeseries.parquet"} <= set(run_folder_marker(out)["files"])
    (out / "thesis.tex").write_text("mine")
    result = runner.invoke(app, ["run", "docking", *SHORT, "--out", str(out), "--overwrite"])
    assert result.exit_code == 2 and "thesis.tex" in result.stderr
    assert (out / "thesis.tex").read_text() == "mine" and (out / "metrics.json").exists()


# -- A2: campaign --resume ---------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke():
    return load_campaign("smoke")


def test_resume_refuses_a_folder_that_is_not_a_campaign(tmp_path, smoke):
    files = {**user_files(tmp_path)}
    (tmp_path / "notes.txt").write_text("notes")
    with FolderLock(tmp_path, "campaign"), pytest.raises(ConfigError, match="not a campaign folder"):
        prepare_out_dir(smoke, tmp_path, resume=True)
    assert run_folder_marker(tmp_path) is None  # not adopted: a later --overwrite still refuses it
    with pytest.raises(ConfigError, match="not a run folder"):
        prepare_out_dir(smoke, tmp_path, resume=False, overwrite=True)
    assert_intact(tmp_path, files)


def test_resume_refuses_a_foreign_campaign_json(tmp_path, smoke):
    (tmp_path / "campaign.json").write_text(json.dumps(smoke.manifest()))  # the same cases, but not made by us
    (tmp_path / "paper.tex").write_text("paper")
    with pytest.raises(ConfigError, match="not a campaign folder"):
        prepare_out_dir(smoke, tmp_path, resume=True)
    assert (tmp_path / "paper.tex").read_text() == "paper"


def test_resume_refuses_a_single_runs_folder(tmp_path, smoke):
    a_run(tmp_path)
    with pytest.raises(ConfigError, match="not a campaign folder"):
        prepare_out_dir(smoke, tmp_path, resume=True)


def test_resume_into_an_empty_folder_starts_and_marks_it(tmp_path, smoke):
    prepare_out_dir(smoke, tmp_path, resume=True)
    assert run_folder_marker(tmp_path, ("campaign",))["name"] == smoke.name
    prepare_out_dir(smoke, tmp_path, resume=True)  # its own folder: continued


def test_cli_resume_of_a_users_folder_is_refused_before_any_worker(tmp_path):
    files = user_files(tmp_path)
    result = CliRunner().invoke(app, ["campaign", "smoke", "--out", str(tmp_path), "--resume", "-j", "1"])
    assert result.exit_code == 2 and "not a campaign folder" in result.stderr
    assert not (tmp_path / "runs").exists()
    assert_intact(tmp_path, files)


# -- A3: the scratch sweep ---------------------------------------------------------------


def aged(folder: Path) -> Path:
    old = time.time() - 10 * 24 * 3600
    os.utime(folder, (old, old))
    return folder


def test_the_sweep_leaves_a_users_cosim_named_folders_alone(tmp_path):
    mine = [tmp_path / name for name in ("cosim-docking-results", "cosim-notes")]
    for folder in mine:
        folder.mkdir()
        (folder / "notes.txt").write_text("mine")
        aged(folder)
    locked_lookalike = tmp_path / "cosim-fmu-abcdefgh"
    locked_lookalike.mkdir()
    (locked_lookalike / ".cosim-owner.lock").write_text("")  # the lock's name alone proves nothing
    assert sweep_orphans(tmp_path) == []
    assert all((f / "notes.txt").exists() for f in mine) and locked_lookalike.exists()


def test_the_sweep_removes_a_dead_processes_scratch_folder_and_keeps_a_live_ones(tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    script = ("import os, tempfile; from cosim.scratch import ScratchFolder\n"
              "s = ScratchFolder('fmu'); print(s.path, flush=True); os.kill(os.getpid(), 9)\n")
    dead = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=os.environ)
    orphan = Path(dead.stdout.strip())
    assert orphan.parent == tmp_path and orphan.is_dir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(scratch, "_swept", True)  # (the sweep under test is the explicit one below)
    alive = ScratchFolder("ssp")
    try:
        assert sweep_orphans(tmp_path) == [orphan]
        assert alive.path.is_dir() and alive.path.name.startswith(PREFIX)
    finally:
        alive.close()


def a_campaign_folder(folder: Path, smoke) -> None:
    """What a campaign leaves: its marker, manifest, table and two committed runs (one with figures)."""
    from cosim.campaign.store import commit_run

    prepare_out_dir(smoke, folder, resume=False)
    (folder / "campaign.json").write_text("{}")
    (folder / "runs.parquet").write_bytes(b"PAR1")
    commit_run(folder, "aaaa", {"metrics.json": b"{}", "figures/trajectories.png": b"png"})
    commit_run(folder, "bbbb", {"metrics.json": b"{}", "timeseries.parquet": b"PAR1"})


def test_a_campaign_folder_is_cleared_by_its_markers(tmp_path, smoke):
    a_campaign_folder(tmp_path, smoke)
    assert run_folder_marker(tmp_path / "runs" / "aaaa")["files"] == ["figures/", "figures/trajectories.png", "metrics.json"]
    prepare_out_dir(smoke, tmp_path, resume=False, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".cosim-run"]


@pytest.mark.parametrize("planted", ["runs/aaaa/notes.txt", "runs/notes.txt", "mydir/data.csv"])
def test_a_users_file_in_a_campaign_folder_is_refused(tmp_path, smoke, planted):
    a_campaign_folder(tmp_path, smoke)
    (tmp_path / planted).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / planted).write_text("mine")
    if planted.startswith("mydir"):  # a forged run marker outside runs/ does not make it a run folder
        (tmp_path / "mydir" / RUN_MARKER).write_text(json.dumps({"tool": "dock-cosim", "kind": "run", "files": ["data.csv"]}))
    with pytest.raises(ConfigError, match="which no run wrote"):
        prepare_out_dir(smoke, tmp_path, resume=False, overwrite=True)
    assert (tmp_path / planted).read_text() == "mine" and (tmp_path / "runs" / "aaaa" / "metrics.json").exists()
