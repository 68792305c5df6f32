"""A MAVLink connection of the companion's own for the ground station's camera-tracking protocol,
for vehicle links that keep their MAVLink to themselves (MAVSDK's).

The pymavlink vehicle link carries the protocol itself: it sends the companion's HEARTBEAT and
hands on the commands addressed to the companion's component. MAVSDK offers no such hook, so
with `--link mavsdk` the companion opens a second connection to the autopilot (its second
MAVLink port; both PX4 and ArduPilot route between their ports), sends its HEARTBEAT there as an
onboard controller, and `companion.gcs.GroundStationInterface` answers through it.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from .vehicle.base import LinkError  # noqa: E402
from .vehicle.urls import parse_mavlink_url  # noqa: E402

log = logging.getLogger(__name__)
mav = mavutil.mavlink


class GroundStationLink:
    """`conn`, `clock` and `on_message` as `GroundStationInterface` expects of a link."""

    def __init__(self, url: str, clock: Any, source_system: int = 1, source_component: int = 191) -> None:
        parsed = parse_mavlink_url(url)
        self.url, self.clock, self.source_component = parsed.pymavlink, clock, source_component
        try:
            self.conn = mavutil.mavlink_connection(self.url, source_system=source_system,
                                                   source_component=source_component, retries=10,
                                                   baud=parsed.baud or 57600)
        except Exception as exc:  # pymavlink raises many types for bad URLs / refused sockets
            raise LinkError(f"cannot open the ground-station connection {url!r}: {exc}") from None
        self.on_message: Callable[[object], None] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-link", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()  # the heartbeat is for people and ground stations: wall time
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                try:
                    self.conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 mav.MAV_STATE_ACTIVE)
                except OSError:
                    pass
            try:
                msg = self.conn.recv_match(type=["COMMAND_LONG", "COMMAND_INT"], blocking=True, timeout=0.1)
            except (OSError, ValueError) as exc:
                log.debug("ground-station link receive error: %s", exc)
                self._stop.wait(0.1)
                continue
            if msg is not None and msg.target_component == self.source_component and self.on_message is not None:
                try:
                    self.on_message(msg)
                except Exception:  # a bad command must not end the link's thread
                    log.exception("ground-station command failed")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:
            pass
