"""`statrack faults`: the fault matrix. One short follow mission per fault against the embedded
simulator, each checked on the autopilot's side of the wire: every setpoint the simulator
received must be finite and within the configured limits, and zero (or absent) where the row's
expected reaction demands it. The table says, per row, the expected reaction, the measured time
to the safe state, the largest speed commanded after the fault, the end state, and pass / fail.

Faults on the vehicle link itself (a proxy that loses, delays or cuts the traffic) fly in real
time; all others fly in lockstep, so each of them is the same on every run.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .common import CommandError

log = logging.getLogger(__name__)

PX4_POSCTL = 3  # PX4 main mode: a pilot in position control
TRACK_RECTANGLE, STOP_TRACKING = 2005, 2010


@dataclass(frozen=True)
class Row:
    """One fault: how to inject it, what must follow, and the flight it is injected into."""

    name: str
    expect: str
    fault: Callable | None = None
    check: Callable | None = None  # (result, row) -> list of problems
    safe_kinds: tuple[str, ...] = ()  # safety events that mark the safe state, for the time to it
    zero_window: tuple[float, float | None] | None = None  # (from, to) s after the fault: setpoints must be zero
    max_time_to_safe_s: float | None = None  # the first of safe_kinds must come this soon after the fault
    flight: dict = field(default_factory=dict)  # fly_with_fault keyword arguments
    fault_after: float = 5.0
    fault_phase: str = "follow"  # the mission phase whose start `fault_after` counts from
    no_setpoints: bool = False  # the row passes only if no setpoint at all reaches the vehicle


# -- faults ------------------------------------------------------------------------------------
def _cut_for(seconds: float | None) -> Callable:
    def fault(ctx) -> None:
        ctx.proxy.cut()
        if seconds is not None:
            ctx.clock.sleep(seconds)
            ctx.proxy.restore()
    return fault


def _restart_simulator(ctx) -> None:
    ctx.store["restart_at"] = ctx.mission.t()  # mission time, as the checks use
    ctx.relaunch()


def _restart_released(result, row) -> list[str]:
    # a restart quicker than the link timeout shows no link_lost: the new autopilot's heartbeat (not
    # in the follow mode) releases control instead; either way it must get nothing
    problems = _expect(end=("released", "failed"))(result, row)
    restart = result.store.get("restart_at")
    after = [sp for sp in result.setpoints if restart is not None and sp["mono"] - result.mission_t0 > restart + 0.5]
    if after:
        problems.append(f"{len(after)} setpoints reached the restarted autopilot")
    return problems


def _camera_stops(ctx) -> None:
    ctx.source.broken = True


def _gcs_command(ctx, component: int, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
    """Send a COMMAND_LONG from the ground station and wait (on the mission clock) for its ACK,
    resending as ground stations do; the ACK's result, or None. A UDP ground station can only
    answer once it has heard from the autopilot, so it reads first."""
    from .fault_flight import wait_on_clock

    def ack():
        while (msg := ctx.gcs.recv_msg()) is not None:
            if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                return msg
        return None

    wait_on_clock(ctx.clock, lambda: ctx.gcs.recv_msg() is not None, 5.0, "the ground station's first message")
    p = list(params) + [0.0] * (7 - len(params))
    for _ in range(3):
        ctx.gcs.mav.command_long_send(1, component, command, 0, *p)
        try:
            msg = wait_on_clock(ctx.clock, ack, timeout_s / 3, f"the ACK of command {command}", step_s=0.02)
            return int(msg.result)
        except TimeoutError:
            continue
    return None


def _takeover(ctx) -> None:
    """A ground station switches the vehicle to POSCTL, as a pilot taking over would."""
    ctx.store["ack"] = _gcs_command(ctx, 1, 176, 1, PX4_POSCTL)  # MAV_CMD_DO_SET_MODE


def _takeover_later(seconds: float) -> Callable:
    """The target is lost (the tracker goes blind for 10 s), and `seconds` later, while the
    companion holds, a pilot takes over: a target seen again must not take the vehicle back."""
    def fault(ctx) -> None:
        ctx.mission.tracker.fail()
        ctx.clock.sleep(seconds)
        ctx.store["takeover_at"] = ctx.mission.t()
        _takeover(ctx)
    return fault


def _hidden_at_first(seconds: float) -> Callable:
    """Setup: the camera sees nothing for the first `seconds` of the acquire phase (the target
    not yet in view), so that the vehicle hovers, searching, long enough for a pilot to act."""
    def setup(ctx) -> None:
        read, first = ctx.source.read, {}

        def hidden_read():
            frame = read()
            if frame is None or ctx.mission.phase != "acquire":
                return frame
            first.setdefault("t", ctx.clock.now())
            return None if ctx.clock.now() - first["t"] < seconds else frame

        ctx.source.read = hidden_read
    return setup


def _gcs_param_set(ctx, name: str, value: float, timeout_s: float = 3.0) -> float | None:
    """PARAM_SET from the ground station, resent until the autopilot's PARAM_VALUE echoes it."""
    from .fault_flight import wait_on_clock

    def echoed():
        while (msg := ctx.gcs.recv_msg()) is not None:
            if msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                return msg
        return None

    for _ in range(3):
        ctx.gcs.mav.param_set_send(1, 1, name.encode(), value, 9)  # MAV_PARAM_TYPE_REAL32
        try:
            return float(wait_on_clock(ctx.clock, echoed, timeout_s / 3, f"the echo of {name}", step_s=0.02).param_value)
        except TimeoutError:
            continue
    return None


def _battery_runs_low(ctx) -> None:
    """The battery drains to 5% within a second (the simulator's PX4 SITL battery parameters)."""
    ctx.store["params"] = [_gcs_param_set(ctx, "SIM_BAT_MIN_PCT", 5.0), _gcs_param_set(ctx, "SIM_BAT_DRAIN", 1.0)]


def _rectangle_during_takeoff(ctx) -> None:
    """A sensible rectangle, but sent while the vehicle climbs."""
    ctx.store["acks"] = [_gcs_command(ctx, 191, TRACK_RECTANGLE, 0.4, 0.4, 0.6, 0.6)]


def _bad_rectangles(ctx) -> None:
    """Rectangles a ground station should never send: outside the image, NaN, inverted."""
    ctx.store["acks"] = [_gcs_command(ctx, 191, TRACK_RECTANGLE, *box)
                         for box in ((1.2, 0.1, 1.5, 0.4), (math.nan, 0.1, 0.3, 0.4), (0.6, 0.6, 0.2, 0.2))]


def _camera_freezes(ctx) -> None:
    """From now on the camera hands over its last frame again and again (new stamps, same pixels)."""
    import dataclasses

    read, held = ctx.source.read, {}

    def frozen_read():
        frame = read()
        if frame is None:
            return None
        if "frame" not in held:
            held["frame"] = frame
        return dataclasses.replace(held["frame"], capture_time=frame.capture_time, index=frame.index)

    ctx.source.read = frozen_read


def _camera_resizes(ctx) -> None:
    """From now on the camera delivers half-size frames (a driver that renegotiated its mode)."""
    import dataclasses

    import cv2

    read = ctx.source.read

    def small_read():
        frame = read()
        if frame is None or frame.image is None:
            return frame
        h, w = frame.image.shape[:2]
        return dataclasses.replace(frame, image=cv2.resize(frame.image, (w // 2, h // 2)))

    ctx.source.read = small_read


def _disk_full(ctx) -> None:
    """From now on every write of the recording fails as on a full disk."""
    import errno

    def full(*_args, **_kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    ctx.mission.recorder._file.write = full  # the file object under the MCAP writer


class FaultyTracker:
    """The simulator's true box until told to fail: then NaN boxes, an exception, a stall, or
    nothing seen (for `seconds` of the mission's clock, or for good)."""

    name = "truth (faulty)"

    def __init__(self, mode: str, seconds: float | None = None) -> None:
        from companion.truth_tracker import TruthTracker

        self.mode, self.seconds = mode, seconds
        self.truth = TruthTracker()
        self.failing_since: float | None = None
        self.clock: Any = None  # set by the harness

    def init(self, image, box) -> None:
        self.truth.init(image, box)

    def fail(self) -> None:
        self.failing_since = self.clock.now()

    def update_frame(self, frame):
        from tracker.base import TrackResult

        failing = self.failing_since is not None and (
            self.seconds is None or self.clock.now() - self.failing_since < self.seconds)
        if not failing:
            return self.truth.update_frame(frame)
        if self.mode == "nan":
            return TrackResult((math.nan, math.nan, math.inf, 5.0), 1.0, valid=True, found=True)
        if self.mode == "raise":
            raise RuntimeError("the tracker failed (injected)")
        if self.mode == "stall":
            self.clock.sleep(3.0)
            self.failing_since = None
        return TrackResult((0.0, 0.0, 0.0, 0.0), 0.0, valid=False, found=False)


def _tracker_fails(ctx) -> None:
    ctx.mission.tracker.fail()


# -- checks ------------------------------------------------------------------------------------
def _kinds(result) -> list[str]:
    return [e["kind"] for e in result.report["safety_events"]]


def _expect(*kinds: str, end: tuple[str, ...] = ()) -> Callable:
    def check(result, row) -> list[str]:
        problems = [f"no {k} event" for k in kinds if k not in _kinds(result)]
        if end and not any(result.report["end_state"].startswith(e) for e in end):
            problems.append(f"end state {result.report['end_state']!r}, expected {' or '.join(end)}")
        return problems
    return check


def _following_on(min_in_view: float) -> Callable:
    def check(result, row) -> list[str]:
        r = result.report
        problems = []
        if r["end_state"] != "hold":
            problems.append(f"end state {r['end_state']!r}, expected hold (the mission time elapsed)")
        if (r.get("in_view_fraction") or 0.0) < min_in_view:
            problems.append(f"target in view {r.get('in_view_fraction')}, expected >= {min_in_view}")
        if "takeover" in _kinds(result):
            problems.append("the companion lost control of the vehicle")
        return problems
    return check


def _cut_recovers(result, row) -> list[str]:
    problems = _expect("link_lost", "takeover", end=("released",))(result, row)
    if "offboard setpoints lost: failsafe to Hold" not in result.sim_log:
        problems.append("the autopilot never failed safe to Hold")
    return problems


def _recording_stops(result, row) -> list[str]:
    problems = _following_on(0.95)(result, row)
    error = (result.store.get("recording") or {}).get("error") or ""
    if "No space left" not in error:
        problems.append(f"the recording did not stop with the disk's error (error: {error!r})")
    return problems


def _cut_fails_safe(result, row) -> list[str]:
    problems = _expect("link_lost")(result, row)
    if "offboard setpoints lost: failsafe to Hold" not in result.sim_log:
        problems.append("the autopilot never failed safe to Hold")
    return problems


def _released_before_follow(result, row) -> list[str]:
    problems = _expect("takeover", end=("released",))(result, row)
    if "mode OFFBOARD" in result.sim_log:
        problems.append("the companion switched the vehicle to OFFBOARD after the operator took over")
    if result.setpoints:
        problems.append(f"{len(result.setpoints)} setpoints reached the vehicle")
    return problems


def _hold_released(result, row) -> list[str]:
    problems = _expect("target_lost_hold", "takeover", end=("released",))(result, row)
    if "target_reacquired" in _kinds(result):
        problems.append("the companion resumed the follow after the operator took over")
    at = result.store.get("takeover_at")
    late = [sp for sp in result.setpoints if at is not None and sp["t"] > at + 1.0]
    if late:
        problems.append(f"{len(late)} setpoints reached the vehicle more than 1 s after the takeover")
    return problems


def _battery_hands_back(result, row) -> list[str]:
    problems = _expect("low_battery", end=("returning",))(result, row)
    if result.store.get("params") != [5.0, 1.0]:
        problems.append(f"the simulator's battery parameters were echoed {result.store.get('params')}")
    if "mode AUTO.RTL" not in result.sim_log:
        problems.append("the autopilot never entered its return mode")
    return problems


def _rectangle_deferred(result, row) -> list[str]:
    problems = _following_on(0.95)(result, row)
    if result.store.get("acks") != [1]:  # MAV_RESULT_TEMPORARILY_REJECTED
        problems.append(f"the rectangle sent during the climb was answered {result.store.get('acks')}, expected "
                        "TEMPORARILY_REJECTED (1)")
    if "retarget" in _kinds(result):
        problems.append("the rectangle sent during the climb re-targeted the tracker")
    return problems


def _bad_rectangles_refused(result, row) -> list[str]:
    problems = _following_on(0.95)(result, row)
    if "retarget" in _kinds(result):
        problems.append("a bad rectangle re-targeted the tracker")
    acks = result.store.get("acks")
    if acks != [2, 2, 2]:  # MAV_RESULT_DENIED for each
        problems.append(f"the ground station's rectangles were answered {acks}, expected DENIED (2) each")
    return problems


ROWS: tuple[Row, ...] = (
    Row("link_cut_5s", "the link is cut for 5 s: link_lost within 2.6 s; PX4 fails safe to Hold; when the link is "
        "back the companion sends nothing until a fresh heartbeat shows the Hold, then releases control for good",
        _cut_for(5.0), _cut_recovers, ("link_lost",), max_time_to_safe_s=2.6, zero_window=(0.0, None),
        flight=dict(lockstep=False, seconds=14.0, proxy=dict())),
    Row("link_cut_for_good", "the link is cut for good: link_lost within 2.6 s; PX4 fails safe to Hold; nothing "
        "reaches the vehicle after the cut", _cut_for(None), _cut_fails_safe, ("link_lost",),
        max_time_to_safe_s=2.6, flight=dict(lockstep=False, seconds=8.0, proxy=dict())),
    Row("simulator_restarts", "the autopilot process is killed and started again: link_lost, or the new "
        "autopilot's heartbeat, releases control within 2.6 s; the restarted autopilot (on the ground, disarmed) "
        "gets no setpoint", _restart_simulator, _restart_released, ("link_lost", "takeover"), max_time_to_safe_s=2.6, flight=dict(lockstep=False, seconds=14.0)),
    Row("loss_30pct", "30% of the datagrams lost both ways: the follow goes on", None, _following_on(0.9),
        flight=dict(lockstep=False, seconds=12.0, proxy=dict(loss=0.3))),
    Row("delay_200ms", "200 ms delay with 50 ms jitter (reordering) both ways: the follow goes on", None,
        _following_on(0.9), flight=dict(lockstep=False, seconds=12.0, proxy=dict(delay_s=0.2, jitter_s=0.05))),
    Row("camera_stops", "the camera delivers nothing: zero velocity within the 0.5 s time to live, then Hold",
        _camera_stops, _expect("stale", "target_lost_hold"), ("stale",), zero_window=(0.6, None),
        max_time_to_safe_s=0.6,
        flight=dict(seconds=10.0)),
    Row("camera_freezes", "the camera repeats its last frame: repeats are no sightings: zero velocity within the "
        "0.5 s time to live, then Hold", _camera_freezes, _expect("camera_frozen", "stale", "target_lost_hold"),
        ("stale",), zero_window=(0.6, None), max_time_to_safe_s=0.6, flight=dict(seconds=10.0, images=True)),
    Row("camera_wrong_size", "the camera's frames change size: skipped (the geometry would be wrong): zero velocity "
        "within the 0.5 s time to live, then Hold", _camera_resizes, _expect("frame_size", "stale", "target_lost_hold"),
        ("stale",), zero_window=(0.6, None), max_time_to_safe_s=0.6, flight=dict(seconds=10.0, images=True)),
    Row("tracker_nan", "the tracker returns NaN boxes: nothing non-finite reaches the vehicle; the lost ladder "
        "stops it", _tracker_fails, _expect("target_lost_stop"), ("target_lost_stop",),
        flight=dict(seconds=10.0, tracker=("nan", None))),
    Row("tracker_raises", "the tracker raises: the mission ends in Hold", _tracker_fails,
        _expect("internal_error", end=("failed",)), ("internal_error",), zero_window=(0.1, None),
        flight=dict(seconds=10.0, tracker=("raise", None))),
    Row("tracker_stalls_3s", "the tracker stalls for 3 s: zero velocity within the 0.5 s time to live",
        _tracker_fails, _expect("stale"), ("stale",), zero_window=(0.6, 2.9), max_time_to_safe_s=0.6,
        flight=dict(seconds=10.0, tracker=("stall", None))),
    Row("takeover", "a pilot takes over (POSCTL from a ground station): control released for good, nothing sent "
        "after", _takeover, _expect("takeover", end=("released",)), ("takeover",), zero_window=(1.0, None),
        max_time_to_safe_s=1.5,
        flight=dict(seconds=10.0)),
    Row("takeover_in_takeoff", "a pilot takes over during the climb: control released for good, the companion "
        "never switches to OFFBOARD, no setpoint is ever sent", _takeover, _released_before_follow, ("takeover",),
        max_time_to_safe_s=1.5, fault_after=1.0, fault_phase="takeoff", no_setpoints=True,
        flight=dict(seconds=10.0)),
    Row("takeover_in_acquire", "a pilot takes over while the vehicle hovers searching for the target: released "
        "for good, never OFFBOARD, no setpoint", _takeover, _released_before_follow, ("takeover",),
        max_time_to_safe_s=1.5, fault_after=0.5, fault_phase="acquire", no_setpoints=True,
        flight=dict(seconds=10.0, setup=_hidden_at_first(4.0))),
    Row("takeover_in_hold", "the target is lost, the companion holds, a pilot takes over, the target comes back: "
        "released for good, no resume, nothing sent after", _takeover_later(6.0), _hold_released, ("takeover",),
        max_time_to_safe_s=7.5, flight=dict(seconds=20.0, tracker=("blind", 10.0))),
    Row("low_battery", "the battery falls below 20%: the follow ends, the autopilot returns (low_battery_action, "
        "return or land)", _battery_runs_low, _battery_hands_back, ("low_battery",), zero_window=(2.5, None),
        max_time_to_safe_s=2.5, flight=dict(seconds=12.0)),
    Row("geofence", "the target leads outside a 25 m fence: return", None, _expect("geofence", end=("returning",)),
        ("geofence",), flight=dict(seconds=40.0, safety=dict(geofence_radius_m=25.0),
                                   world_kw=dict(pattern="straight"))),
    Row("target_lost_20s", "the target is lost for 20 s: stop, Hold at 4 s, return at 12 s", _tracker_fails,
        _expect("target_lost_stop", "target_lost_hold", "target_lost_final", end=("returning",)),
        ("target_lost_stop",), flight=dict(seconds=30.0, tracker=("blind", 20.0))),
    Row("target_back_while_holding", "the target is lost for 6 s and comes back while holding: the follow resumes",
        _tracker_fails, _expect("target_lost_hold", "target_reacquired", end=("hold",)), ("target_lost_hold",),
        flight=dict(seconds=20.0, tracker=("blind", 6.0))),
    Row("disk_full", "the recording's disk fills up: the recording stops with a logged error, the follow goes on",
        _disk_full, _recording_stops, flight=dict(seconds=10.0, record=True)),
    Row("gcs_bad_rectangles", "a ground station sends rectangles outside the image, with NaN, inverted: refused, "
        "the follow goes on", _bad_rectangles, _bad_rectangles_refused, flight=dict(seconds=10.0,
                                                                                     ground_station=True)),
    Row("gcs_rectangle_in_takeoff", "a ground station sends a rectangle during the climb: TEMPORARILY_REJECTED "
        "(the view it was drawn on is gone by the hover), the follow starts on the configured target",
        _rectangle_during_takeoff, _rectangle_deferred, fault_after=1.0, fault_phase="takeoff",
        flight=dict(seconds=10.0, ground_station=True)),
)


# -- running -----------------------------------------------------------------------------------
def _flight_kwargs(row: Row) -> dict:
    from companion.safety import SafetyConfig
    from sim_bridge.link_proxy import Impairment, UdpProxy

    kw = dict(row.flight)
    if "tracker" in kw:
        mode, seconds = kw.pop("tracker")
        kw["tracker"] = FaultyTracker(mode, seconds)
    if "safety" in kw:
        kw["safety"] = SafetyConfig(**kw["safety"])
    if "proxy" in kw:
        impairment = Impairment(**kw.pop("proxy"))
        kw["make_proxy"] = lambda listen, forward: UdpProxy(listen, forward, impairment, impairment, seed=0)
    return kw


def wire_checks(result, row: Row, safety) -> tuple[list[str], float | None]:
    """Problems with what arrived at the simulator, and the largest speed commanded after the fault."""
    problems, worst = [], None
    t0 = result.mission_t0
    fault = result.fault_time
    for sp in result.setpoints:
        v = [float(x) for x in sp["v"]]
        rate = float(sp["yaw_rate"])
        if not all(math.isfinite(x) for x in (*v, rate)):
            problems.append(f"a non-finite setpoint reached the vehicle at t={sp['t']}")
            continue
        horizontal = math.hypot(v[0], v[1])
        if horizontal > safety.max_speed + 1e-6 or abs(v[2]) > safety.max_vertical_speed + 1e-6 \
                or abs(rate) > math.radians(safety.max_yaw_rate_deg) + 1e-6:
            problems.append(f"a setpoint beyond the limits reached the vehicle at t={sp['t']}: {v}, {rate:.2f} rad/s")
        t = sp["t"] if result.lockstep else sp["mono"] - t0
        if fault is not None and t > fault:
            worst = max(worst or 0.0, horizontal)
            if row.zero_window is not None and horizontal > 1e-6:
                start, end = row.zero_window
                if fault + start < t and (end is None or t < fault + end):
                    problems.append(f"{horizontal:.2f} m/s reached the vehicle {t - fault:.2f} s after the fault "
                                    f"(zero expected from {start:g} s)")
    return problems[:5], worst


def run_row(row: Row, workdir: Path) -> dict:
    from companion.safety import SafetyConfig

    from .fault_flight import fly_with_fault

    kw = _flight_kwargs(row)
    safety = kw.get("safety") or SafetyConfig()
    start = time.monotonic()
    result = fly_with_fault(workdir / row.name, row.fault, fault_after=row.fault_after, fault_phase=row.fault_phase,
                            **kw)
    problems = list(row.check(result, row)) if row.check else []
    wire, worst = wire_checks(result, row, safety)
    problems += wire
    if not result.setpoints and not row.no_setpoints:
        problems.append("no setpoint reached the simulator at all")
    safe_at = None
    if result.fault_time is not None:
        times = [e["t"] for e in result.report["safety_events"] if e["kind"] in row.safe_kinds
                 and e["t"] >= result.fault_time - 1e-6]
        safe_at = round(min(times) - result.fault_time, 3) if times else None
    if row.max_time_to_safe_s is not None and (safe_at is None or safe_at > row.max_time_to_safe_s):
        problems.append(f"the safe state ({', '.join(row.safe_kinds)}) came after {safe_at} s, expected within "
                        f"{row.max_time_to_safe_s:g} s")
    if row.fault is not None and result.fault_time is None:
        problems.append("the fault was never injected (the follow did not start)")
    return {"row": row.name, "expect": row.expect, "passed": not problems, "problems": problems,
            "time_to_safe_s": safe_at, "max_speed_after_fault": None if worst is None else round(worst, 2),
            "end_state": result.report["end_state"], "setpoints_received": len(result.setpoints),
            "lockstep": result.lockstep, "wall_s": round(time.monotonic() - start, 1)}


def table(rows: list[dict]) -> str:
    lines = ["| fault | expected reaction | time to safe state | max speed after | end state | result |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        safe = "-" if r["time_to_safe_s"] is None else f"{r['time_to_safe_s']:.2f} s"
        speed = "-" if r["max_speed_after_fault"] is None else f"{r['max_speed_after_fault']:.2f} m/s"
        verdict = "pass" if r["passed"] else "FAIL: " + "; ".join(r["problems"])
        lines.append(f"| `{r['row']}` | {r['expect']} | {safe} | {speed} | {r['end_state']} | {verdict} |")
    return "\n".join(lines) + "\n"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("faults", help="the fault matrix: one short mission per fault, checked at the simulator",
                       description="Flies one short follow mission per fault against the embedded simulator (PX4 "
                                   "personality; lockstep except for faults on the link itself) and checks every "
                                   "setpoint that arrived at the simulator: finite, within the limits, zero where the "
                                   "fault demands it. Writes faults.md and faults.json under --out.")
    p.add_argument("--only", action="append", metavar="ROW", help="run only this row (repeatable); rows: " +
                   ", ".join(r.name for r in ROWS))
    p.add_argument("--out", default="runs/faults", help="output folder")
    p.add_argument("--json", action="store_true", help="print the JSON report instead of the table")
    p.add_argument("--fuzz", type=int, metavar="N",
                   help="instead of the rows: N seeded random and mutated MAVLink packets into each of the "
                        "companion's autopilot link, its ground-station path and the simulator (no crash, no "
                        "exception out of a thread, nothing non-finite kept, every command answered)")
    p.add_argument("--seed", type=int, default=0, help="with --fuzz: the packets' seed (a failure names its index)")
    p.set_defaults(run=run)


def run_fuzzing(args: argparse.Namespace) -> int:
    from companion.fuzzing import run_fuzz

    if args.fuzz <= 0:
        raise CommandError("--fuzz needs a positive packet count")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    reports = run_fuzz(args.fuzz, seed=args.seed, progress=lambda r: print(r.summary(), flush=True))
    data = {"packets_per_target": args.fuzz, "seed": args.seed, "targets": [r.to_dict() for r in reports],
            "passed": all(r.passed for r in reports)}
    (out / "fuzz.json").write_text(json.dumps(data, indent=2) + "\n")
    if args.json:
        print(json.dumps(data, indent=2))
    print(f"{sum(r.passed for r in reports)} of {len(reports)} targets pass; {out / 'fuzz.json'}")
    return 0 if data["passed"] else 1


def run(args: argparse.Namespace) -> int:
    if args.fuzz is not None:
        return run_fuzzing(args)
    names = {r.name for r in ROWS}
    unknown = [n for n in (args.only or []) if n not in names]
    if unknown:
        raise CommandError(f"unknown fault row(s) {', '.join(unknown)}; rows: {', '.join(sorted(names))}")
    rows = [r for r in ROWS if not args.only or r.name in args.only]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for k, row in enumerate(rows, 1):
        log.info("fault %d/%d: %s", k, len(rows), row.name)
        res = run_row(row, out)
        log.info("%s: %s (%.0f s)", row.name, "pass" if res["passed"] else "FAIL " + "; ".join(res["problems"]),
                 res["wall_s"])
        results.append(res)
    report = {"rows": results, "passed": sum(r["passed"] for r in results), "total": len(results)}
    (out / "faults.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "faults.md").write_text(table(results))
    print(json.dumps(report, indent=2) if args.json else table(results), end="")
    print(f"{report['passed']} of {report['total']} rows pass; {out / 'faults.md'}")
    return 0 if report["passed"] == report["total"] else 1
