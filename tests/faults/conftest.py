"""Fault suite helpers.

``fault(name, tmp_path)`` (fixture) runs scenario ``name`` of
scenarios.SCENARIOS, skips the test when the machine cannot inject it
(scenarios.Unavailable), checks what every fault must keep (no collision,
separation >= 2 r_Q, every captured photo stored exactly once, a consistent
store, the mission completed) and returns the FaultResult for the fault's
own expectations.
"""

from __future__ import annotations

import json

import pytest

from .scenarios import R_Q_M, SCENARIOS, FaultResult, Unavailable


def check_common(res: FaultResult) -> None:
    info = json.dumps({"facts": res.facts, "phases": res.phases}, default=str)[:3000]
    assert res.completed, f"{res.name}: mission not completed; {info}"
    # thesis eq. 6.1: two UAVs of radius r_Q never closer than 2 r_Q (simulation truth)
    assert res.min_separation_m is not None and res.min_separation_m >= 2 * R_Q_M, \
        f"{res.name}: min separation {res.min_separation_m} m < 2 r_Q; run {res.run_dir}"
    assert res.captured > 0, f"{res.name}: no photo captured"  # else the photo checks prove nothing
    # store-and-forward is exactly-once into the store (agent/forwarder): none lost, none twice
    assert res.lost == 0, f"{res.name}: {res.lost} photos lost {res.facts.get('lost_ids')}"
    assert res.duplicates == 0, f"{res.name}: {res.duplicates} duplicates"
    assert res.stored == res.captured
    assert res.store_ok, f"{res.name}: store inconsistent {res.facts.get('verify')}"


@pytest.fixture
def fault():
    async def _run(name: str, tmp_path) -> FaultResult:
        try:
            res = await SCENARIOS[name](tmp_path / "run")
        except Unavailable as exc:
            pytest.skip(f"{name}: {exc}")
        print(json.dumps({"row": res.row(), "facts": res.facts}, default=str))
        check_common(res)
        return res

    return _run
