"""MAVLink fuzzing (companion/fuzzing.py): a few thousand seeded packets per target, and the
harness's own checks, each shown to catch what it is for.

The four findings of the first full run (benchmarks/bench_fuzz.py, docs/experiments/
2026-12-18-mavlink-fuzzing.md) are fixed, and each has a test of its own below; a finding that is
known and not yet fixed would go into companion.fuzzing.KNOWN_FINDINGS (empty now)."""

from __future__ import annotations

import math

import pytest

from companion.fuzzing import (COMPANION_COMPONENT, IMAGE_SIZE, M, MUTATIONS, LinkFuzzer, SimFuzzer, _mirror,
                               _parse_all, box_problem, fuzz_packet, state_problems)
from companion.vehicle.base import VehicleState

SEED = 1
# what the full run found, by target (see companion.fuzzing.KNOWN_FINDINGS):
# - link: PymavlinkLink stores ATTITUDE / LOCAL_POSITION_NED values as they come (NaN, inf, 1e38)
# - gcs: TRACK_POINT's box is not kept inside the image; REQUEST_MESSAGE with a NaN/inf param1
#   raises in int() and is never answered
# - sim: the simulator's command handler raises on NaN/inf/out-of-range parameters (survived,
#   logged, never answered)


@pytest.fixture(scope="module")
def link_report():
    return LinkFuzzer("link").run(3000, SEED)


@pytest.fixture(scope="module")
def gcs_report():
    return LinkFuzzer("gcs").run(3000, SEED)


@pytest.fixture(scope="module")
def sim_report():
    return SimFuzzer().run(2000, SEED)


def test_packets_are_a_pure_function_of_seed_and_index():
    for target in ("link", "gcs", "sim"):
        assert fuzz_packet(SEED, 17, target) == fuzz_packet(SEED, 17, target)
        assert fuzz_packet(SEED, 17, target).data != fuzz_packet(SEED + 1, 17, target).data
    packets = [fuzz_packet(SEED, i, "link") for i in range(600)]
    assert {p.mutation for p in packets} == {name for name, _ in MUTATIONS}
    assert any(p.mavlink1 for p in packets) and any(not p.mavlink1 for p in packets)
    # pymavlink's own encoder: the unmutated packets decode, with their CRCs
    valid = [p for p in packets if p.mutation == "valid"]
    for p in valid:
        msgs = [m for m in _parse_all(_mirror(), p.data) if m.get_type() != "BAD_DATA"]
        assert [m.get_type() for m in msgs] == [p.message], p.describe()
    # the signed flag is set without a signature: the frame says 13 bytes more than it has
    signed = next(p for p in packets if p.mutation == "signed_no_signature")
    assert signed.data[2] & M.MAVLINK_IFLAG_SIGNED and len(signed.data) == 10 + signed.data[1] + 2
    assert "seed 1 index" in signed.describe() and signed.data.hex() in signed.describe()


def test_state_and_box_checks_catch_what_they_are_for():
    st = VehicleState()
    assert state_problems(st) == set()
    st.roll = math.nan
    st.position_ned[1] = 3e38
    assert state_problems(st) == {"nonfinite:roll", "out_of_range:position_ned"}
    W, H = IMAGE_SIZE
    assert box_problem(None, W, H) is None
    assert box_problem((10, 10, 50, 40), W, H) is None
    assert "non-finite" in box_problem((math.nan, 0, 10, 10), W, H)
    assert "not inside" in box_problem((-5, 10, 50, 40), W, H)
    assert "empty" in box_problem((5, 10, 0, 40), W, H)


def test_link_survives_the_fuzz(link_report):
    r = link_report
    assert r.packets == 3000 and r.decoded.get("ATTITUDE", 0) > 100 and r.decoded.get("HEARTBEAT", 0) > 100
    unexpected = set(r.new_failures())
    assert not unexpected, "\n".join(str(f) for f in r.failures if f.check in unexpected)


def test_a_thread_that_raises_is_reported_with_seed_index_and_packet():
    r = LinkFuzzer("link", plant_fault_at=123).run(200, seed=5)
    escaped = [f for f in r.failures if f.check == "thread_exception"]
    assert escaped and escaped[0].index == 123 and escaped[0].seed == 5
    assert "planted fault" in escaped[0].detail
    assert escaped[0].packet_hex == fuzz_packet(5, 123, "link").data.hex()
    assert "seed 5 index 123" in str(escaped[0])
    assert "receiver_died" in r.failure_counts and not r.passed


def test_ground_station_path_survives_the_fuzz(gcs_report):
    r = gcs_report
    assert r.decoded.get("COMMAND_LONG", 0) > 500 and r.decoded.get("COMMAND_INT", 0) > 300
    unexpected = set(r.new_failures())
    assert not unexpected, "\n".join(str(f) for f in r.failures if f.check in unexpected)


def test_simulator_survives_the_fuzz(sim_report):
    r = sim_report
    assert r.decoded.get("COMMAND_LONG", 0) > 200
    unexpected = set(r.new_failures())
    assert not unexpected, "\n".join(str(f) for f in r.failures if f.check in unexpected)
    for f in r.failures:  # each handler exception names one packet, which rebuilds
        assert f.index is not None and f.packet_hex == fuzz_packet(SEED, f.index, "sim").data.hex(), str(f)


def test_a_simulator_that_dies_is_reported_with_its_batch():
    r = SimFuzzer(plant_fault_at=130).run(300, seed=5)
    died = [f for f in r.failures if f.check == "sim_died"]
    assert died and died[0].index == 100 and died[0].index_end == 200 and died[0].seed == 5
    assert "seed 5 packets 100..199" in str(died[0])


# -- the findings of the first full run, fixed: each stays a test ------------------------------------
def test_link_state_stays_finite(link_report):
    assert "state_nonfinite" not in link_report.failure_counts, str(
        next(f for f in link_report.failures if f.check == "state_nonfinite"))


def test_ground_station_box_stays_inside_the_image(gcs_report):
    assert "gcs_box" not in gcs_report.failure_counts, str(next(f for f in gcs_report.failures if f.check == "gcs_box"))


def test_every_command_for_the_companion_is_answered():
    from companion.gcs import GroundStationInterface

    class Link:  # the interface's one dependency: conn.mav to answer on
        class conn:
            mav = M.MAVLink(None)
            sent: list = []
            mav.file = type("F", (), {"write": lambda self, b: Link.conn.sent.append(b)})()

    gcs = GroundStationInterface(Link(), *IMAGE_SIZE)
    msg = M.MAVLink_command_long_message(1, COMPANION_COMPONENT, M.MAV_CMD_REQUEST_MESSAGE, 0, math.nan,
                                         0, 0, 0, 0, 0, 0)
    msg._header.srcSystem, msg._header.srcComponent = 255, 190
    gcs.handle(msg)
    acks = [m for b in Link.conn.sent for m in _parse_all(_mirror(), b) if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].result == M.MAV_RESULT_DENIED


def test_simulator_answers_every_command(sim_report):
    assert "sim_handler_exception" not in sim_report.failure_counts, str(sim_report.failures[0])
