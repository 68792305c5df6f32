"""`statrack fly --dry-run`: a whole flight on the ground, for checking a camera and a target
before take-off. The real link connects and its telemetry (pose, mode, heartbeat) feeds the
pipeline as in flight; the camera, tracker, filters, controller and safety governor run and are
recorded and reported as always. But nothing that could move the vehicle leaves the companion:
no arm, no mode change, no take-off, no setpoint. The setpoints that would have been sent are
in the recording (and so in the report's counts and the flight plot), not on the wire.
"""

from __future__ import annotations

import logging
from typing import Any

from .vehicle.base import VehicleState

log = logging.getLogger(__name__)


class DryRunLink:
    """Wraps a vehicle link: reads pass through, commands stop here (and are logged once each)."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self.name = f"{link.name} (dry run)"
        self.autopilot = link.autopilot
        self.clock = link.clock
        self.would_send = 0  # setpoints computed for the vehicle and kept back
        self._said: set[str] = set()

    def _would(self, what: str) -> None:
        if what not in self._said:
            self._said.add(what)
            log.info("dry run: would %s (not sent)", what)

    # -- reads: the real link --------------------------------------------------------------------
    def connect(self, timeout: float = 30.0) -> VehicleState:
        return self.link.connect(timeout)

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Only that the autopilot answers: readiness to arm is not needed on the ground."""

    def snapshot(self) -> VehicleState:
        return self.link.snapshot()

    def state_at(self, t: float) -> VehicleState:
        return self.link.state_at(t) if hasattr(self.link, "state_at") else self.link.snapshot()

    def follow_mode_active(self, state: VehicleState | None = None) -> bool:
        return True  # as if the follow mode had been entered: the governor sees no takeover

    # -- commands: kept back -----------------------------------------------------------------------
    def arm_and_takeoff(self, altitude_m: float, timeout: float = 60.0) -> None:
        self._would(f"arm and take off to {altitude_m:g} m")

    def start_follow(self) -> None:
        self._would("enter the follow mode")

    def send_velocity(self, north: float, east: float, down: float, yaw_rate: float) -> None:
        self.would_send += 1
        self._would("stream velocity setpoints")

    def hold(self) -> int:
        self._would("hold")
        return 0

    def return_home(self) -> int:
        self._would("return home")
        return 0

    def land(self) -> int:
        self._would("land")
        return 0

    def close(self) -> None:
        self.link.close()

    def __getattr__(self, name: str) -> Any:  # the link's other reads (tlog tap, gimbal, ...)
        return getattr(self.link, name)
