"""``vision-rc adapter check`` against live adapters: our sim and the reference adapter
pass; each deliberately broken adapter fails on the line that names its fault."""

from __future__ import annotations

import pytest

from vision_rc.apps.adapter import Check
from vision_rc.wire.auth import RunSecret

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def failed(result) -> set[str]:
    return {name for name, row in result["rows"].items() if row["verdict"] == "fail"}


def test_our_sim_passes_the_check(cell):
    cell.sim()
    result = cell.check()
    assert result["passed"] and result["exit"] == 0, result["checks"]
    assert result["contract"] == 2 and result["mode"] == "lockstep"
    assert set(result["rows"]) == set(Check)


def test_our_sim_passes_the_check_in_realtime(cell):
    cell.sim("--mode", "realtime")
    result = cell.check("--mode", "realtime")
    assert result["passed"] and result["exit"] == 0, result["checks"]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_reference_adapter_passes_the_check(cell, mode):
    cell.reference("--mode", mode)
    result = cell.check("--mode", mode)
    assert result["passed"] and result["exit"] == 0, result["checks"]
    assert all(row["verdict"] == "pass" for row in result["checks"]), result["checks"]


def test_joint_states_in_degrees_fail_the_tracking_line_naming_degrees(cell):
    cell.broken("degrees")
    result = cell.check()
    assert result["exit"] == 1 and not result["passed"]
    tracking = result["rows"][Check.TRACKING]
    assert tracking["verdict"] == "fail"
    assert "degrees" in tracking["measured"] and "radians" in tracking["measured"]
    resume = result["rows"][Check.RESUME]
    assert "degrees" in resume["measured"]
    assert failed(result) == {Check.TRACKING, Check.RESUME}  # its stamps and refusals pass


def test_stale_stamps_fail_the_monotonicity_line(cell):
    cell.broken("stale-stamps")
    result = cell.check()
    assert result["exit"] == 1
    stamps = result["rows"][Check.STAMPS]
    assert stamps["verdict"] == "fail" and "do not advance" in stamps["measured"]
    assert failed(result) == {Check.STAMPS}  # what needs the stamps is skipped, not failed
    assert result["rows"][Check.TRACKING]["verdict"] == "skip"


def test_a_robot_that_keeps_moving_on_an_underrun_fails_the_hold_line(cell):
    cell.broken("ignores-hold", "--mode", "realtime")
    result = cell.check("--mode", "realtime")
    assert result["exit"] == 1
    hold = result["rows"][Check.UNDERRUN]
    assert hold["verdict"] == "fail" and "from the last setpoint" in hold["measured"]
    assert failed(result) == {Check.UNDERRUN}


def test_an_adapter_that_executes_a_forged_chunk_fails_the_forged_line(cell):
    cell.broken("trusts-anyone")
    result = cell.check()
    assert result["exit"] == 1
    forged = result["rows"][Check.FORGED]
    assert forged["verdict"] == "fail" and "taken: buffer_end grew" in forged["measured"]
    assert failed(result) == {Check.FORGED}


def test_a_check_without_the_adapters_secret_is_refused_as_auth_on_the_first_chunk(
        cell, tmp_path):
    cell.reference()
    other = RunSecret.new().write(tmp_path / "other-secret")
    result = cell.check(secret=other)
    assert result["exit"] == 1
    hold = result["rows"][Check.HOLD]
    assert hold["verdict"] == "fail" and "other_run +1" in hold["measured"]


def test_an_insecure_adapter_is_checked_unsigned_and_the_forged_line_skipped(cell):
    cell.sim(secret=False)
    result = cell.check(secret=False)
    assert result["passed"], result["checks"]
    assert result["rows"][Check.FORGED]["verdict"] == "skip"
