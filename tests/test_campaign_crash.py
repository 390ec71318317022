"""One crashing case must not charge healthy ones (issue 23, A4).

A sweep of a case whose worker segfaults (a real SIGSEGV: ``ctypes.string_at(0)``),
a case whose run raises, and a healthy case, at ``-j 2`` on the local executor:
each break of the process pool fails every case in flight, so the cases it
hit are run again alone, and only the one that crashed alone is charged.
"""

from __future__ import annotations

from crash_helpers import CRASH_KEY, CRASH_VALUE, crash_or_run

from cosim.campaign.executors import LocalExecutor
from cosim.campaign.runner import MAX_ATTEMPTS, run_campaign
from cosim.campaign.spec import campaign_from_dict
from cosim.campaign.store import read_runs
from links.mavlink.connection import free_ports


class CrashingExecutor(LocalExecutor):
    """The local executor, its tasks wrapped so the marked case's worker really segfaults."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.submitted: list[int] = []

    def submit(self, fn, arg):
        self.submitted.append(arg["case"])
        return super().submit(crash_or_run, arg)


def test_a_segfaulting_case_is_charged_alone_and_the_others_finish(tmp_path, built_fmus):
    failing = {"telemetry.connection": f"tcp:127.0.0.1:{free_ports('127.0.0.1', kind='tcp')[0]}"}
    spec = {"name": "crash", "base": "docking", "figures": False,
            "set": {"duration_s": 0.2, "controller.N": 5, "controller.backend": "ipopt"},
            "cases": [{CRASH_KEY: CRASH_VALUE}, {"controller.L": 2, **failing}, {"controller.L": 2}]}
    campaign = campaign_from_dict(spec)
    with CrashingExecutor(2) as executor:
        result = run_campaign(campaign, tmp_path / "out", executor)
    df = read_runs(tmp_path / "out").set_index("case")
    assert (result.ran, result.failed) == (3, 2)
    assert df.loc[0, "status"] == "failed" and "WorkerLost" in df.loc[0, "error"] and "alone" in df.loc[0, "error"]
    assert df.loc[1, "status"] == "failed" and "WorkerLost" not in df.loc[1, "error"]  # its own error
    assert df.loc[2, "status"] == "ok"
    assert executor.submitted.count(0) == 1 + MAX_ATTEMPTS  # the first, in the pool, then alone each time
