"""One short follow mission against the embedded simulator with one fault injected, and what
arrived at the simulator: the harness of `statrack faults` (and of the safety tests).

The simulator runs as its own process with four links (the companion's, the camera bridge's, a
ground station's, and a spare one for a ground-station connection of the companion's own); the
mission runs here, with the simulator's true box as the tracker unless the fault says otherwise.
In lockstep (the default) the fault is injected at a moment of simulated time by a thread that
takes part in lockstep, so a row is the same on every run; faults on the link itself (a proxy
that loses, delays or cuts) fly in real time, where such a fault means something.

What the vehicle received is read from the simulator's own log of every velocity setpoint it
took in (`statrack sim --setpoint-log`), not from the companion.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from companion.clock import LockstepClock, MonotonicClock
from companion.control import FollowConfig
from companion.gcs import GroundStationInterface
from companion.geometry import CameraModel
from companion.mission import Mission, MissionConfig
from companion.safety import SafetyConfig
from companion.sources import SimulatedCamera
from companion.truth_score import TruthScore
from companion.truth_tracker import TruthTracker
from companion.vehicle.pymavlink_link import PymavlinkLink

from .sim import free_port, loopback_links, start_simulator, stop_simulator

log = logging.getLogger(__name__)

BOOT_S = {"px4": 2.0, "ardupilot": 4.0}


@dataclass
class FaultContext:
    """What a fault may act on, handed to it at the moment it strikes."""

    proc: Any  # the simulator process
    mission: Mission
    source: SimulatedCamera
    link: Any
    clock: Any
    gcs: Any  # a plain pymavlink ground-station client on the simulator's third link
    proxy: Any = None  # the link proxy, for rows that need one
    store: dict = field(default_factory=dict)
    relaunch: Callable[[], Any] | None = None  # kill the simulator and start it again on the same links


@dataclass
class FlightResult:
    report: dict
    fault_time: float | None  # mission time of the fault
    setpoints: list[dict]  # what the simulator received: {t (its time), n, e, d, yaw_rate, link}
    sim_log: str
    mission_t0: float  # the mission clock's reading at t = 0 (real time: monotonic, as the log's `mono`)
    lockstep: bool  # True: the simulator's time is the mission's clock (the log's `t`)
    wall_s: float
    store: dict = field(default_factory=dict)  # what the fault kept (e.g. the ACKs it got)


def wait_on_clock(clock: Any, predicate: Callable[[], Any], timeout_s: float, what: str, step_s: float = 0.05):
    """Poll `predicate` every `step_s` of `clock` until it holds (a wall-clock guard catches a
    clock that stopped)."""
    end, wall_end = clock.now() + timeout_s, time.monotonic() + 120.0
    while clock.now() < end and time.monotonic() < wall_end:
        value = predicate()
        if value:
            return value
        clock.sleep(step_s)
    raise TimeoutError(f"timed out waiting for {what}")


def read_setpoint_log(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue  # a line cut by a killed simulator
    return rows


def fly_with_fault(workdir: Path, fault: Callable[[FaultContext], None] | None = None, fault_after: float = 6.0,
                   fault_phase: str = "follow",
                   seconds: float = 15.0, autopilot: str = "px4", tracker: Any = None,
                   safety: SafetyConfig | None = None, end_action: str = "hold", world_kw: dict | None = None,
                   lockstep: bool = True, make_proxy: Callable[[int, int], Any] | None = None,
                   ground_station: bool = False, setup: Callable[[FaultContext], None] | None = None,
                   record: bool = False, images: bool | None = None) -> FlightResult:
    """Fly one mission with `fault` injected `fault_after` s (mission clock) into `fault_phase`
    (a Mission phase: takeoff, acquire, follow).

    `make_proxy(listen_port, forward_port)` (PX4 only, UDP): a proxy between the simulator and the
    companion's link. `setup(ctx)` runs before the mission starts (e.g. to wrap the camera)."""
    from pymavlink import mavutil

    from sim_bridge.bridge import SimCameraBridge
    from sim_bridge.camera import CameraConfig
    from sim_bridge.world import World, WorldConfig

    workdir.mkdir(parents=True, exist_ok=True)
    sim_urls, urls = loopback_links(autopilot, 4)
    setpoint_log = workdir / "setpoints.jsonl"
    setpoint_log.unlink(missing_ok=True)
    sim_log = workdir / "sim.log"
    extra = ["--boot-time", str(BOOT_S[autopilot]), "--setpoint-log", str(setpoint_log)]
    # in lockstep, time starts once the vehicle's and the camera's links have both joined
    extra += ["--lockstep", "--lockstep-clients", "2"] if lockstep else []
    for url in sim_urls[1:]:
        extra += ["--mavlink", url]
    proxy = None
    api_url = urls[0]
    if make_proxy is not None:
        if autopilot != "px4" or lockstep:
            raise ValueError("a link proxy needs the PX4 personality (UDP) in real time")
        companion_port = free_port()
        proxy = make_proxy(int(urls[0].rsplit(":", 1)[1]), companion_port)  # the simulator sends to the proxy
        api_url = f"udpin:127.0.0.1:{companion_port}"
    clock = LockstepClock(step_ms=10, latency_s=0.005) if lockstep else MonotonicClock()
    procs = [start_simulator(autopilot, [sim_urls[0]], extra, log_path=sim_log)]

    def relaunch():
        procs[-1].kill()
        procs[-1].wait()
        with open(sim_log, "a") as out:
            out.write("--- killed and started again ---\n")
        restarted = workdir / "sim-restarted.log"
        procs.append(start_simulator(autopilot, [sim_urls[0]], extra, log_path=restarted))
        return procs[-1]

    proc = procs[0]
    result: dict = {"fault_time": None}
    source = link = gcs = gcs_link = mission = recorder = ctx = None
    wall_start = time.monotonic()
    try:
        world = World.build(WorldConfig(seed=3, start_ne=(10.0, 0.0), start_delay_s=BOOT_S[autopilot] + 12.0,
                                        cruise_speed=3.0, **(world_kw or {})))
        cam = CameraConfig()
        tracker = tracker or TruthTracker()
        images = (not isinstance(tracker, TruthTracker)) if images is None else images
        source = SimulatedCamera(SimCameraBridge(urls[1], world, cam, clock=clock, images=images), clock=clock)
        link = PymavlinkLink(api_url, autopilot, clock=clock)
        gcs = mavutil.mavlink_connection(urls[2], source_system=255, source_component=190, retries=10)
        interface = None
        if ground_station:
            interface = GroundStationInterface(link, cam.width, cam.height)
        cfg = MissionConfig(seconds=seconds, end_action=end_action,
                            follow=FollowConfig(standoff_m=10.0, height_m=10.0),
                            safety=safety or SafetyConfig(), ready_timeout_s=60)
        camera = CameraModel(cam.width, cam.height, cam.hfov_deg, cam.mount_pitch_deg)
        if record:
            from dataclasses import asdict

            from companion.recording import Recorder

            recorder = Recorder(workdir / "flight.mcap", {"mission": {"seconds": seconds}, "camera": asdict(camera)},
                                clock=clock)
        mission = Mission(link, source, tracker, camera, cfg, clock=clock, observer=TruthScore(10.0, 10.0),
                          gcs=interface, recorder=recorder)
        ctx = FaultContext(proc, mission, source, link, clock, gcs, proxy, relaunch=relaunch)
        if hasattr(tracker, "clock"):
            tracker.clock = clock  # a faulty tracker stalls in the mission's time
        if setup is not None:
            setup(ctx)

        def inject() -> None:
            wait_on_clock(clock, lambda: mission.phase == fault_phase or mission.stop.is_set(), 120.0,
                          f"the {fault_phase} phase", step_s=0.01)
            clock.sleep(fault_after)
            if mission.stop.is_set():
                return
            result["fault_time"] = mission.t()
            log.info("fault at t=%.2f s", result["fault_time"])
            fault(ctx)

        if fault is not None:
            clock.start_thread(inject, name="fault")
        report = mission.run()
    finally:
        if recorder is not None and ctx is not None:
            ctx.store["recording"] = recorder.close(summary=mission.report() if mission is not None else None)
        for closable in (gcs_link, source, link):
            if closable is not None:
                closable.close()
        if gcs is not None:
            gcs.close()
        if proxy is not None:
            proxy.close()
        for p in procs:
            if p.poll() is None:
                stop_simulator(p)
    logs = sim_log.read_text() + ((workdir / "sim-restarted.log").read_text() if len(procs) > 1 else "")
    return FlightResult(report, result["fault_time"], read_setpoint_log(setpoint_log), logs,
                        mission.t0, lockstep, time.monotonic() - wall_start, ctx.store)
