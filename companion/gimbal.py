"""A camera gimbal's reported attitude: parsing GIMBAL_DEVICE_ATTITUDE_STATUS and ArduPilot's
legacy MOUNT_STATUS, and a time history of the reports so the geometry can use the gimbal's
attitude at a frame's capture time, as it uses the vehicle's (`companion.vehicle.base.PoseHistory`).

Frames, as each message is taken here (angles in radians, ZYX Euler as MAVLink's ATTITUDE):

- GIMBAL_DEVICE_ATTITUDE_STATUS (mavlink.io common.xml, message 285): `q` (w, x, y, z) has roll
  and pitch relative to the horizon in every case. Its yaw (and so the whole quaternion) is
  relative to the vehicle's heading when `flags` has GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, and
  relative to North when it has GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME. With neither (the spec's
  backwards-compatible case, older PX4 and ArduPilot) GIMBAL_DEVICE_FLAGS_YAW_LOCK decides: set,
  North; clear, the vehicle's heading. Both flags set is not allowed by the spec: such a report
  is refused. `delta_yaw` is not used: a vehicle-frame yaw is turned into an earth-frame one with
  the vehicle's own yaw at the frame's capture time (`GimbalAttitude.earth`), which is right for
  a gimbal that follows the vehicle's heading even when its report is a little older than the
  frame.
- MOUNT_STATUS (ardupilotmega.xml, message 158; ArduPilot 4.2 and older: 4.3 sends
  GIMBAL_DEVICE_ATTITUDE_STATUS instead): `pointing_a` pitch, `pointing_b` roll, `pointing_c` yaw,
  in centidegrees. Taken as ArduPilot's stabilised gimbal drivers report them: roll and pitch
  relative to the horizon, yaw relative to the vehicle's heading (the frame ArduPilot's own
  GIMBAL_DEVICE_ATTITUDE_STATUS later made explicit: "an earth-frame quaternion rotated such that
  yaw is in body-frame"). ArduPilot's servo driver (AP_Mount_Servo) reports its servo angles in
  the body frame instead, which this reading does not describe. The message has no timestamp:
  it is stamped when it arrives.

The camera looks along the gimbal's x axis (its "forward"), so a gimbal at roll 0, pitch -45 deg,
yaw 0 in the vehicle frame sees what a camera on a fixed -45 deg mount of a level vehicle sees.

Non-finite values, a quaternion far from unit length and angles no gimbal can have are refused
(a corrupted or hostile packet must not reach the geometry), as `telemetry_plausible` refuses
vehicle attitude.
"""

from __future__ import annotations

import bisect
import logging
import math
import threading
from dataclasses import dataclass
from typing import Any, Mapping

from pymavlink.quaternion import QuaternionBase

log = logging.getLogger(__name__)

# GIMBAL_DEVICE_FLAGS (common.xml)
FLAG_YAW_LOCK = 16
FLAG_YAW_IN_VEHICLE_FRAME = 32
FLAG_YAW_IN_EARTH_FRAME = 64

EARTH, VEHICLE = "earth", "vehicle"
MAX_QUATERNION_NORM_ERROR = 0.1  # |q| within 1 +- this; a float32 quaternion is unit to ~1e-7
MAX_REPORT_AGE_S = 1.0  # a report older than this at a frame's capture time is not the gimbal's attitude then


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class GimbalAttitude:
    """A gimbal's attitude: roll and pitch relative to the horizon, yaw relative to North
    (`yaw_frame` "earth") or to the vehicle's heading ("vehicle"); radians."""

    roll: float
    pitch: float
    yaw: float
    yaw_frame: str = VEHICLE

    def __post_init__(self) -> None:
        if self.yaw_frame not in (EARTH, VEHICLE):
            raise ValueError(f"yaw_frame must be {EARTH!r} or {VEHICLE!r}, not {self.yaw_frame!r}")

    def earth(self, vehicle_yaw: float) -> tuple[float, float, float]:
        """(roll, pitch, yaw) of the camera in the earth frame (NED), given the vehicle's yaw at
        the same instant: what the geometry turns a pixel into a ray with."""
        yaw = self.yaw if self.yaw_frame == EARTH else self.yaw + vehicle_yaw
        return self.roll, self.pitch, _wrap(yaw)

    def to_dict(self) -> dict:
        return {"roll": self.roll, "pitch": self.pitch, "yaw": self.yaw, "yaw_frame": self.yaw_frame}

    @classmethod
    def from_dict(cls, data: Mapping) -> "GimbalAttitude":
        return cls(float(data["roll"]), float(data["pitch"]), float(data["yaw"]), str(data["yaw_frame"]))


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion (w, x, y, z), ZYX Euler angles as MAVLink's
    ATTITUDE and ATTITUDE_QUATERNION relate them (pymavlink's conversion)."""
    roll, pitch, yaw = QuaternionBase([float(v) for v in q]).euler
    return float(roll), float(pitch), float(yaw)


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of ZYX Euler angles: the inverse of `euler_from_quaternion`."""
    return tuple(float(v) for v in QuaternionBase([roll, pitch, yaw]).q)  # type: ignore[return-value]


def yaw_frame_of(flags: int) -> str | None:
    """The frame GIMBAL_DEVICE_ATTITUDE_STATUS's yaw is in, from its flags (see the module's
    notes); None for the combination the spec does not allow (both frame flags)."""
    vehicle, earth = bool(flags & FLAG_YAW_IN_VEHICLE_FRAME), bool(flags & FLAG_YAW_IN_EARTH_FRAME)
    if vehicle and earth:
        return None
    if vehicle:
        return VEHICLE
    if earth:
        return EARTH
    return EARTH if flags & FLAG_YAW_LOCK else VEHICLE  # the spec's backwards-compatible reading


def from_gimbal_device_attitude_status(msg: Any) -> GimbalAttitude | None:
    """The attitude a GIMBAL_DEVICE_ATTITUDE_STATUS reports, or None when it is not one a gimbal
    can have (non-finite or non-unit quaternion, contradictory frame flags)."""
    try:
        q = [float(v) for v in msg.q]
        flags = int(msg.flags)
    except (TypeError, ValueError, AttributeError):
        return None
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        return None
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > MAX_QUATERNION_NORM_ERROR:
        return None
    frame = yaw_frame_of(flags)
    if frame is None:
        return None
    roll, pitch, yaw = euler_from_quaternion([v / norm for v in q])
    return GimbalAttitude(roll, pitch, yaw, frame)


def from_mount_status(msg: Any) -> GimbalAttitude | None:
    """The attitude an ArduPilot MOUNT_STATUS reports (centidegrees: pointing_a pitch, pointing_b
    roll, pointing_c yaw relative to the vehicle), or None for angles no gimbal has: a pitch beyond
    +-90 deg, a roll beyond +-180 deg or a yaw beyond a turn (very old ArduPilot put a GPS point's
    latitude and longitude in these fields)."""
    try:
        pitch_cd, roll_cd, yaw_cd = int(msg.pointing_a), int(msg.pointing_b), int(msg.pointing_c)
    except (TypeError, ValueError, AttributeError, OverflowError):
        return None
    if abs(pitch_cd) > 9000 or abs(roll_cd) > 18000 or abs(yaw_cd) > 36000:
        return None
    return GimbalAttitude(math.radians(roll_cd / 100.0), math.radians(pitch_cd / 100.0),
                          _wrap(math.radians(yaw_cd / 100.0)), VEHICLE)


def parse_gimbal_message(msg: Any) -> GimbalAttitude | None:
    """GIMBAL_DEVICE_ATTITUDE_STATUS or MOUNT_STATUS -> attitude; None for anything else or a
    report refused as implausible."""
    kind = msg.get_type()
    if kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
        return from_gimbal_device_attitude_status(msg)
    if kind == "MOUNT_STATUS":
        return from_mount_status(msg)
    return None


class GimbalHistory:
    """Recent gimbal reports by time (the link's clock), so the geometry can take the gimbal's
    attitude at a frame's capture time. `at(t)` interpolates between the reports around t (roll
    and pitch linearly, yaw the short way round; the nearer report when they differ in yaw frame
    or lie more than `max_age_s` apart), holds the newest one for up to `max_age_s` after it, and
    is None when no report is that close to t: then the geometry uses the fixed mount. It logs
    one line whenever that choice changes (first use of the gimbal, falling back, no gimbal at
    all), not one per frame."""

    def __init__(self, maxlen: int = 64, max_age_s: float = MAX_REPORT_AGE_S) -> None:
        self.maxlen = maxlen
        self.max_age_s = max_age_s
        self._times: list[float] = []
        self._samples: list[GimbalAttitude] = []
        self._lock = threading.Lock()
        self.reports = 0  # reports accepted
        self.refused = 0  # reports refused as implausible
        self.used = 0  # lookups answered with the gimbal's attitude
        self.fallbacks = 0  # lookups answered None: the fixed mount
        self._using: bool | None = None  # what the last lookup chose (None: no lookup yet)

    def add(self, t: float, attitude: GimbalAttitude | None) -> None:
        """One report at time t; None counts a refused one."""
        with self._lock:
            if attitude is None:
                self.refused += 1
                if self.refused in (1, 10, 100, 1000):
                    log.warning("refused %d implausible gimbal report(s) (non-finite or out of range)", self.refused)
                return
            i = bisect.bisect_right(self._times, t)
            self._times.insert(i, t)
            self._samples.insert(i, attitude)
            if len(self._times) > self.maxlen:
                del self._times[0], self._samples[0]
            self.reports += 1

    def _lookup(self, t: float) -> tuple[GimbalAttitude | None, float | None]:
        """(attitude at t or None, the newest report's time)."""
        with self._lock:
            times, samples = list(self._times), list(self._samples)
        if not times:
            return None, None
        newest = times[-1]
        i = bisect.bisect_left(times, t)
        if i < len(times) and times[i] == t:
            return samples[i], newest
        before = i - 1 if i > 0 else None
        after = i if i < len(times) else None
        if before is not None and after is not None:
            t0, t1 = times[before], times[after]
            a0, a1 = samples[before], samples[after]
            if t1 - t0 <= self.max_age_s and a0.yaw_frame == a1.yaw_frame:
                w = (t - t0) / max(t1 - t0, 1e-9)
                return GimbalAttitude(a0.roll + w * (a1.roll - a0.roll), a0.pitch + w * (a1.pitch - a0.pitch),
                                      _wrap(a0.yaw + w * _wrap(a1.yaw - a0.yaw)), a0.yaw_frame), newest
        candidates = [(abs(t - times[k]), k) for k in (before, after) if k is not None]
        gap, k = min(candidates)
        return (samples[k] if gap <= self.max_age_s else None), newest

    def at(self, t: float) -> GimbalAttitude | None:
        attitude, newest = self._lookup(t)
        using = attitude is not None
        if using:
            self.used += 1
        else:
            self.fallbacks += 1
        if using != self._using:
            if using:
                log.info("camera geometry uses the gimbal's reported attitude (%s yaw frame)", attitude.yaw_frame)
            elif newest is None:
                log.info("no gimbal attitude reported (GIMBAL_DEVICE_ATTITUDE_STATUS or MOUNT_STATUS): camera "
                         "geometry uses the fixed mount")
            else:
                log.warning("no gimbal report within %.1f s of a frame (the newest is %.2f s from it): camera "
                            "geometry falls back to the fixed mount", self.max_age_s, abs(t - newest))
            self._using = using
        return attitude
