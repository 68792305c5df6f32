"""The fault matrix (`statrack faults`): its checks on what arrived at the simulator can fail,
and a few rows fly end to end in lockstep (the whole matrix runs in about four minutes and is
the README's table)."""

import json
import subprocess
import sys

import pytest

from companion.commands.fault_flight import FlightResult
from companion.commands.faults import ROWS, Row, wire_checks
from companion.safety import SafetyConfig


def _result(setpoints, fault_time=5.0):
    return FlightResult(report={"safety_events": [], "end_state": "hold"}, fault_time=fault_time,
                        setpoints=setpoints, sim_log="", mission_t0=0.0, lockstep=True, wall_s=0.0)


def _sp(t, n, e=0.0, d=0.0, rate=0.0):
    return {"t": t, "mono": t, "v": [n, e, d], "yaw_rate": rate}


def test_the_wire_checks_catch_unsafe_setpoints():
    row = Row("x", "zero after 0.5 s", zero_window=(0.5, None))
    safety = SafetyConfig()
    ok, worst = wire_checks(_result([_sp(4.0, 3.0), _sp(5.2, 1.0), _sp(5.6, 0.0)]), row, safety)
    assert ok == [] and worst == 1.0
    problems, _ = wire_checks(_result([_sp(4.0, "nan"), _sp(4.5, 20.0), _sp(4.6, 0, 0, 5.0), _sp(4.7, 0, 0, 0, 3.0),
                                       _sp(5.6, 0.4)]), row, safety)
    assert any("non-finite" in p for p in problems)
    assert sum("beyond the limits" in p for p in problems) == 3  # speed, vertical speed, yaw rate
    assert any("0.40 m/s reached the vehicle 0.60 s after the fault" in p for p in problems)


def test_every_row_says_what_it_expects_and_has_a_check():
    assert len({r.name for r in ROWS}) == len(ROWS) >= 22
    for row in ROWS:
        assert row.expect and row.check is not None, row.name


@pytest.mark.slow
def test_lockstep_rows_fly_and_pass_at_the_simulator(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "faults", "--only",
                           "camera_stops", "--only", "takeover", "--only", "tracker_nan", "--only", "takeover_in_hold",
                           "--only", "low_battery", "--only", "takeover_in_takeoff", "--out", str(tmp_path),
                           "--json"], capture_output=True, text=True, timeout=600)
    report = json.loads((tmp_path / "faults.json").read_text())
    assert proc.returncode == 0, (proc.stderr[-3000:], report)
    rows = {r["row"]: r for r in report["rows"]}
    assert set(rows) == {"camera_stops", "takeover", "tracker_nan", "takeover_in_hold", "low_battery",
                         "takeover_in_takeoff"}
    assert all(r["passed"] and r["lockstep"] for r in rows.values()), rows
    assert all(r["setpoints_received"] > 50 for name, r in rows.items() if name != "takeover_in_takeoff"), rows
    assert rows["takeover_in_takeoff"]["setpoints_received"] == 0  # the follow never began
    assert rows["low_battery"]["end_state"] == "returning"
    assert 0 < rows["camera_stops"]["time_to_safe_s"] <= 0.6
    assert rows["takeover"]["end_state"] == "released to the operator"
    assert "| `takeover` |" in (tmp_path / "faults.md").read_text()
    again = subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "faults", "--only",
                            "camera_stops", "--out", str(tmp_path / "again"), "--json"], capture_output=True,
                           text=True, timeout=600)
    assert again.returncode == 0
    first = json.loads((tmp_path / "again" / "faults.json").read_text())["rows"][0]
    for key in ("time_to_safe_s", "max_speed_after_fault", "end_state", "setpoints_received"):
        assert first[key] == rows["camera_stops"][key], key  # lockstep: the same on every run


def test_an_unknown_row_is_a_clear_error():
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "faults", "--only", "nope"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "unknown fault row" in proc.stderr and "camera_stops" in proc.stderr


@pytest.mark.slow
@pytest.mark.realtime
def test_a_link_that_loses_30_percent_keeps_the_follow(tmp_path):
    """Real time through the project's UDP proxy. With link loss judged by the 1 Hz heartbeat
    alone, two heartbeats lost in a row (9% per 2 s at 30% loss) stopped the setpoints and PX4
    failed safe to Hold; judged by any message from the autopilot, the follow goes on."""
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "faults", "--only",
                           "loss_30pct", "--out", str(tmp_path), "--json"], capture_output=True, text=True,
                          timeout=600)
    row = json.loads((tmp_path / "faults.json").read_text())["rows"][0]
    assert proc.returncode == 0 and row["passed"], row
    assert row["setpoints_received"] > 100


def test_the_link_is_alive_while_any_telemetry_arrives():
    from companion.vehicle.base import VehicleState

    state = VehicleState(last_heartbeat=10.0, position_time=12.5, attitude_time=11.0)
    assert state.last_heard == 12.5
    assert VehicleState().last_heard is None
