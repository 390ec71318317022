"""The one run session (issue 21): ``cosim run``, a campaign case and ``cosim hil`` write the same records.

Each writes ``metrics.json`` with the same common fields, ``timeseries.parquet``
with the same columns, and ``events.parquet`` whenever there is a modem
network; they differ only in the pacer, the plant and their own extra fields.
A campaign case hands its identity and swept values to the writer as constant
columns instead of rewriting the table.
"""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
import yaml

from cosim.campaign.worker import execute_case
from cosim.config.hil import load_hil_config
from cosim.config.scenario import load_scenario
from cosim.hil.runtime import run_hil
from cosim.loop.session import run_scenario

# A small distributed problem over an emulated optical modem: every writer has
# a network to log. IPOPT, so no code generation is needed for the solver.
OVER_A_MODEM = ["controller.N=8", "controller.L=3", "controller.backend=ipopt", "network.preset=optical_bluecomm200"]
DURATION_S = 0.5


@pytest.fixture(scope="module")
def three_writers(tmp_path_factory, built_fmus):
    """The same scenario written by ``cosim run``'s session, a campaign worker and ``cosim hil`` (SIL, virtual bus)."""
    root = tmp_path_factory.mktemp("writers")
    paths = {model: versions["2.0"] for model, versions in built_fmus.items()}
    hil_file = root / "sil.yaml"
    hil_file.write_text(yaml.safe_dump({
        "scenario": "docking", "overrides": OVER_A_MODEM, "duration_s": DURATION_S,
        "actuation": {"mode": "dronecan", "bus": {"interface": "virtual"}},
        "runtime": {"max_consecutive_misses": 1000},
    }))
    hil, hil_cfg = load_hil_config(hil_file)
    run_hil(hil, hil_cfg, root / "hil", paths)

    cfg = load_scenario("docking", OVER_A_MODEM + ["actuation.mode=dronecan"], duration_s=DURATION_S)
    run_scenario(cfg, root / "run", paths, figures=False)
    task = {"run_id": cfg.run_id(), "case": 7, "values": {"network.preset": "optical_bluecomm200"},
            "config": cfg.model_dump(mode="json"), "figures": False}
    case_dir = root / "case"
    case_dir.mkdir()
    for rel, data in execute_case(task)["files"].items():
        (case_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        (case_dir / rel).write_bytes(data)
    return {name: root / name for name in ("run", "case", "hil")}


def _metrics(folder) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def test_every_writer_records_events_over_a_modem_network(three_writers):
    for name, folder in three_writers.items():
        events = pq.read_table(folder / "events.parquet")
        assert events.num_rows > 0, name
        assert {"send", "delivery"} <= set(events.column("event").to_pylist()), name
        assert _metrics(folder)["wire_bits_per_s"], name  # the communication metrics, HIL's included


def test_the_common_metrics_fields_are_the_same_for_run_campaign_and_hil(three_writers):
    run, case, hil = (set(_metrics(three_writers[n])) for n in ("run", "case", "hil"))
    assert run <= case, sorted(run - case)
    # What the plant and the pacer add is theirs: the virtual clock's loop time and the bits its
    # timed bus serialized; HIL reports its wall-clock pacing as fields of its own instead.
    common = run - {"wall_time_s", "bus_bits_sent"}
    assert common <= hil, sorted(common - hil)
    assert _metrics(three_writers["case"])["campaign"] == {"case": 7, "values": {"network.preset": "optical_bluecomm200"}}
    assert _metrics(three_writers["hil"])["mode"] == "hil"


def test_a_campaign_case_adds_its_identity_as_constant_columns_to_the_same_table(three_writers):
    run = pq.read_table(three_writers["run"] / "timeseries.parquet")
    case = pq.read_table(three_writers["case"] / "timeseries.parquet")
    hil = pq.read_table(three_writers["hil"] / "timeseries.parquet")
    assert set(case.column_names) - set(run.column_names) == {"run_id", "case", "network.preset"}
    assert set(run.column_names) <= set(hil.column_names)
    assert set(case.column("case").to_pylist()) == {7}
    assert case.schema.metadata[b"run_id"] == run.schema.metadata[b"run_id"]
    for column in ("v1.N", "v2.psi", "v1.tau_X"):  # same virtual clock, same loop: the same numbers
        assert case.column(column).to_pylist() == run.column(column).to_pylist()
