"""Lockstep: simulated time that moves only with the companion, so a flight is reproducible from
its seed on any machine. The clock on its own; the simulator's side of the lockstep protocol,
driven by a plain pymavlink client that is not the companion; and whole `statrack fly --lockstep`
flights, run twice and compared field by field and setpoint by setpoint."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from companion.clock import LockstepClock, LockstepError, MonotonicClock
from companion.commands.sim import loopback_links
from companion.recording_reader import read_recording
from companion.topics import MEASUREMENT, TICK
from tests.sim_helpers import Client, simulator

WALL_FIELDS = {"wall_time_s", "recording"}  # what measures the machine, not the flight


def test_participants_take_turns_in_simulated_time():
    """Two threads interleave by simulated time alone, however long each takes on the wall clock."""
    rng = np.random.default_rng(7)

    def run_once() -> list[tuple[str, float]]:
        clock = LockstepClock(step_ms=10)
        log: list[tuple[str, float]] = []

        def ticker() -> None:
            for _ in range(5):
                log.append(("tick", clock.now()))
                time.sleep(float(rng.uniform(0, 0.01)))  # wall time spent must not matter
                clock.sleep(0.05)

        with clock.participant():
            thread = clock.start_thread(ticker, "ticker")
            for _ in range(3):
                log.append(("main", clock.now()))
                time.sleep(float(rng.uniform(0, 0.01)))
                clock.sleep(0.08)
            clock.join(thread, timeout=10.0)
        assert not thread.is_alive()
        return log

    expected = [("main", 0.0), ("tick", 0.0), ("tick", 0.05), ("main", 0.08), ("tick", 0.1), ("tick", 0.15),
                ("main", 0.16), ("tick", 0.2)]
    assert run_once() == expected
    assert run_once() == expected


def test_charged_work_takes_the_configured_latency():
    clock = LockstepClock(step_ms=10, latency_s=0.04)
    with clock.participant():
        clock.sleep(0.013)  # rounded up to whole milliseconds
        start = clock.now()
        assert start == pytest.approx(0.013)
        time.sleep(0.05)  # the work itself, on the wall clock
        clock.charge(start)
        assert clock.now() == pytest.approx(0.053)


def test_a_thread_outside_lockstep_neither_blocks_nor_moves_time():
    clock = LockstepClock(step_ms=10)
    done = threading.Event()

    def outsider() -> None:
        clock.sleep(5.0)  # not a participant: returns at once
        done.set()

    threading.Thread(target=outsider, daemon=True).start()
    assert done.wait(2.0)
    assert clock.now() == 0.0


def test_the_wall_clock_charges_nothing():
    clock = MonotonicClock()
    start = clock.now()
    clock.charge(start - 10.0)
    assert clock.now() - start < 1.0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        LockstepClock(step_ms=0)
    with pytest.raises(ValueError):
        LockstepClock(latency_s=float("nan"))


def _step(client: Client, t_ms: int, deadline_s: float = 10.0) -> int:
    """Allow the simulator to t_ms and wait for its end-of-step marker (resending, as UDP needs)."""
    client.conn.mav.system_time_send(0, t_ms)
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        msg = client.conn.recv_match(type=["SYSTEM_TIME", "HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.2)
        if msg is None:
            client.conn.mav.system_time_send(0, t_ms)
            continue
        if msg.get_type() == "HEARTBEAT":
            client.autopilot_heartbeat = msg
        elif msg.get_type() == "ATTITUDE":
            assert msg.time_boot_ms <= t_ms, "telemetry from beyond the allowed step"
        elif msg.time_boot_ms >= t_ms:
            return int(msg.time_boot_ms)
    raise AssertionError(f"no lockstep marker for {t_ms} ms")


def test_the_simulator_keeps_still_until_allowed_and_boots_in_simulated_time(tmp_path):
    """A plain pymavlink client drives the PX4 personality in lockstep: no step happens unasked,
    every marker is the time allowed, and the 5 s boot takes 5 s of simulated time however fast
    the client steps."""
    sim_urls, urls = loopback_links("px4", 1)
    with simulator("px4", sim_urls[0], tmp_path / "sim.log", "--lockstep"):
        client = Client(urls[0])
        hb = client.wait_heartbeat()
        assert hb.system_status == 1  # MAV_STATE_BOOT (STANDBY, 3, would be armable)
        time.sleep(0.5)  # wall time passes, simulated time must not
        assert _step(client, 10) == 10
        wall = time.monotonic()
        for t in range(20, 4010, 10):
            assert _step(client, t) == t
        assert client.autopilot_heartbeat.system_status == 1, "armable before 5 s of simulated time"
        for t in range(4010, 5510, 10):
            _step(client, t)
        assert client.autopilot_heartbeat.system_status == 3, "not armable after 5.5 s of simulated time"
        assert time.monotonic() - wall < 60.0  # 550 steps, far faster than real time on any machine
        client.close()


def test_a_lockstep_client_that_left_no_longer_holds_simulated_time(tmp_path):
    """Two lockstep clients step together; one falls silent for good (a companion that exited,
    its second link still counted): after --lockstep-timeout of silence the other steps alone,
    and the log says why."""
    sim_urls, urls = loopback_links("px4", 2)
    log_path = tmp_path / "sim.log"
    with simulator("px4", sim_urls[0], log_path, "--lockstep", "--lockstep-timeout", "1.5", "--mavlink", sim_urls[1]):
        staying, leaving = Client(urls[0]), Client(urls[1])
        staying.wait_heartbeat()
        leaving.wait_heartbeat()
        for t in range(10, 110, 10):  # both take part: the allowance is the smaller of the two
            leaving.conn.mav.system_time_send(0, t)
            assert _step(staying, t) == t
        leaving.close()
        wall = time.monotonic()
        assert _step(staying, 500, deadline_s=20.0) == 500, "the departed client still holds simulated time"
        assert time.monotonic() - wall >= 1.0, "stepped on without waiting for the silent client"
        staying.close()
    assert "simulated time no longer waits for it" in log_path.read_text()


def test_simulated_time_starts_only_when_every_lockstep_client_has_joined(tmp_path):
    """With --lockstep-clients 2 a client that joins first gets no step until the second joins (a
    companion's camera link that heard the simulator late would otherwise join a step later on
    some runs, and ask for its telemetry then: the same seed flew differently on a busy machine)."""
    sim_urls, urls = loopback_links("px4", 2)
    with simulator("px4", sim_urls[0], tmp_path / "sim.log", "--lockstep", "--lockstep-clients", "2",
                   "--mavlink", sim_urls[1]):
        first, second = Client(urls[0]), Client(urls[1])
        first.wait_heartbeat()  # the discovery heartbeat: the first client can now send
        first.conn.mav.system_time_send(0, 100)
        end = time.monotonic() + 1.5  # long enough for many steps, were time moving
        while time.monotonic() < end:
            msg = first.conn.recv_match(type=["SYSTEM_TIME", "ATTITUDE"], blocking=True, timeout=0.2)
            assert msg is None or msg.get_type() == "SYSTEM_TIME" and msg.time_boot_ms == 0 \
                or msg.get_type() == "ATTITUDE" and msg.time_boot_ms == 0, \
                f"time moved with one of two lockstep clients: {msg}"
            first.conn.mav.system_time_send(0, 100)
        second.wait_heartbeat()
        assert _step(second, 100) == 100
        second.conn.mav.system_time_send(0, 200)  # both allow the next step: both see it close
        assert _step(first, 200) == 200 and _step(second, 200) == 200
        first.close()
        second.close()


@pytest.mark.parametrize("count", ["0", "3"])
def test_more_lockstep_clients_than_links_is_a_clear_error(count):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "sim", "--lockstep", "--lockstep-clients", count,
                           "--mavlink", "udpout:127.0.0.1:9", "--mavlink", "udpout:127.0.0.1:10"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--lockstep-clients must be between 1 and the number of --mavlink links (2)" \
        in proc.stderr, proc.stderr


def _fly(tmp_path, name: str, *args: str) -> tuple[dict, object]:
    report, flight = tmp_path / f"{name}.json", tmp_path / f"{name}.mcap"
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "--sim", "--lockstep", *args,
                           "--record", str(flight), "--report", str(report)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(report.read_text()), read_recording(flight)


def _assert_same_flight(tmp_path, *args: str) -> dict:
    (r1, rec1), (r2, rec2) = _fly(tmp_path, "a", *args), _fly(tmp_path, "b", *args)
    differ = sorted(k for k in set(r1) | set(r2) if k not in WALL_FIELDS and r1.get(k) != r2.get(k))
    assert not differ, {k: (r1.get(k), r2.get(k)) for k in differ}
    for topic in (TICK, MEASUREMENT):
        a, b = rec1.of(topic), rec2.of(topic)
        assert len(a) == len(b) > 0, topic
        first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
        assert first is None, (topic, a[first], b[first])
    return r1


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_lockstep_flight_is_the_same_twice(tmp_path, autopilot):
    r = _assert_same_flight(tmp_path, "--autopilot", autopilot, "--tracker", "truth", "--seconds", "12", "--seed", "4")
    assert r["lockstep"] and r["sim_latency_ms"] == 5.0
    assert r["end_state"] == "hold" and r["in_view_fraction"] == 1.0, r
    assert r["frames"] == 12 * 20 + 1  # the 20 Hz grid in simulated time, every frame (+1 as the follow starts)
    assert r["setpoint_rate_hz"] == pytest.approx(20.0, abs=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_mavsdk_lockstep_flight_is_close_to_its_rerun(tmp_path, autopilot):
    """MAVSDK passes telemetry on from its own threads, so a rerun is close, not identical: the same
    frames, setpoints and outcome, and distances within a millimetre (seen: 0.2 mm apart, three
    ArduPilot flights at once on two cores)."""
    args = ("--autopilot", autopilot, "--link", "mavsdk", "--tracker", "truth", "--seconds", "12", "--seed", "4")
    (r1, _), (r2, _) = _fly(tmp_path, "a", *args), _fly(tmp_path, "b", *args)
    for r in (r1, r2):
        assert r["end_state"] == "hold" and r["in_view_fraction"] == 1.0 and r["link"] == "mavsdk", r
        assert r["frames"] == 12 * 20 + 1
    for key in ("frames", "frames_not_found", "end_state", "in_view_fraction", "safety_events"):
        assert r1[key] == r2[key], key
    assert abs(r1["setpoints_sent"] - r2["setpoints_sent"]) <= 2
    for key in ("distance_error_m", "height_error_m"):
        assert r1[key]["n"] == r2[key]["n"] and abs(r1[key]["rms"] - r2[key]["rms"]) < 1e-3, (r1[key], r2[key])


@pytest.mark.slow
def test_a_lockstep_flight_with_the_spiking_model_is_the_same_twice(tmp_path):
    r = _assert_same_flight(tmp_path, "--scenario", "demo", "--tracker", "demo", "--seconds", "8", "--seed", "0",
                            "--sim-latency-ms", "60")
    assert r["sim_latency_ms"] == 60.0 and r["end_state"] == "hold", r
    # one frame each 60 ms of charged tracking, on the camera's 50 ms grid: every second frame
    assert r["frames"] == 8 * 10 + 1


def test_lockstep_needs_the_embedded_simulator(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "--connect", "udpin:127.0.0.1:1",
                           "--lockstep", "--source", "0", "--box", "1,1,5,5", "--report", str(tmp_path / "r.json")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--lockstep needs the embedded simulator" in proc.stderr, proc.stderr[-2000:]
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "--sim", "--sim-latency-ms", "20",
                           "--report", str(tmp_path / "r.json")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--sim-latency-ms needs --lockstep" in proc.stderr, proc.stderr[-2000:]


def test_a_lockstep_step_that_is_never_answered_fails_clearly(tmp_path):
    """A simulator that stopped answering fails the clock's step with a clear error, not a hang:
    a real simulator process is started, then killed, under a lockstep link."""
    from companion.vehicle.pymavlink_link import PymavlinkLink

    sim_urls, urls = loopback_links("px4", 1)
    clock = LockstepClock(step_ms=10, wall_timeout_s=2.0)
    with simulator("px4", sim_urls[0], tmp_path / "sim.log", "--lockstep", killed_by_test=True) as proc:
        link = PymavlinkLink(urls[0], "px4", clock=clock)
        try:
            with clock.participant():
                clock.sleep(0.5)  # the simulator answers
                assert clock.now() == 0.5
                proc.kill()
                proc.wait(10)
                with pytest.raises(LockstepError, match="no answer from the simulator"):
                    clock.sleep(0.5)
        finally:
            link.close()
