"""The MAVSDK link's part in lockstep with the embedded simulator.

Lockstep lets simulated time run many times faster than the wall clock. MAVSDK sends the link's
setpoints from its own threads, so without a say in each step the simulator could run a second
of simulated time between two of them and declare the offboard stream lost. As a lockstep
endpoint the link sends each step's allowance (SYSTEM_TIME, as the pymavlink link does) through
MAVSDK's MavlinkDirect on the same connection, after the setpoints already handed to MAVSDK, and
waits for the simulator's end-of-step marker on it; so the simulator has what the link sent
before time moves past it.

MAVSDK's own periodic traffic (its setpoint re-sends, heartbeats, telemetry subscriptions) still
runs on its threads, so a MAVSDK flight is close to, not bit-for-bit, the same on every run.
"""

from __future__ import annotations

import json
import logging
import threading
from typing import Any

log = logging.getLogger(__name__)


class MavsdkLockstepEndpoint:
    """`companion.clock.LockstepEndpoint` over a MAVSDK system's MavlinkDirect plugin."""

    def __init__(self, system: Any, autopilot_system: int = 1) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkDirect

        self.autopilot_system = autopilot_system
        self.direct = MavlinkDirect(system)
        self._marker_ms = -1
        self._cv = threading.Condition()
        self.direct.subscribe_message("SYSTEM_TIME", self._on_system_time)

    def _on_system_time(self, message: Any, _user_data: Any = None) -> None:
        if message.system_id != self.autopilot_system or message.component_id != 1:
            return
        try:
            t_ms = int(json.loads(message.fields_json)["time_boot_ms"])
        except (ValueError, KeyError, TypeError) as exc:
            log.debug("unreadable SYSTEM_TIME from MAVSDK: %s", exc)
            return
        with self._cv:
            self._marker_ms = max(self._marker_ms, t_ms)
            self._cv.notify_all()

    def lockstep_request(self, t_ms: int) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        self.direct.send_message(MavlinkMessage(message_name="SYSTEM_TIME", target_system_id=0, target_component_id=0,
                                                fields_json=json.dumps({"time_unix_usec": 0,
                                                                        "time_boot_ms": int(t_ms)})))

    def lockstep_marker(self, t_ms: int, wait_s: float) -> int:
        with self._cv:
            self._cv.wait_for(lambda: self._marker_ms >= t_ms, wait_s)
            return self._marker_ms
