"""Ground-station side of the MAVLink camera-tracking protocol (the MAVLink camera protocol's
"Camera Tracking" section, messages of the common message set): the companion is an onboard
controller that

- answers CAMERA_INFORMATION requests with the tracking capability flags,
- accepts MAV_CMD_CAMERA_TRACK_RECTANGLE / TRACK_POINT as the target to follow,
- streams CAMERA_TRACKING_IMAGE_STATUS while tracking,
- obeys MAV_CMD_CAMERA_STOP_TRACKING.

Its HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) is sent by the vehicle link.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2: the camera-tracking messages do not exist in 1.0
from pymavlink import mavutil  # noqa: E402

log = logging.getLogger(__name__)
mav = mavutil.mavlink

CAP_TRACKING = mav.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT | mav.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE


class GroundStationInterface:
    def __init__(self, link, width: int, height: int, status_hz: float = 10.0) -> None:
        self.link, self.width, self.height = link, width, height
        self._now = getattr(link, "clock", None).now if getattr(link, "clock", None) is not None else time.monotonic
        self.status_period = 1.0 / status_hz
        self._lock = threading.Lock()
        self.requested_box: tuple[float, float, float, float] | None = None
        self.stop_requested = False
        # False until the mission is ready to acquire: a rectangle drawn during the climb refers to a
        # view that is gone by the time the vehicle hovers, so it is answered TEMPORARILY_REJECTED
        self.accepting_targets = True
        self._last_status = -math.inf
        link.on_message = self.handle

    @property
    def mav(self):
        return self.link.conn.mav

    def handle(self, msg) -> None:
        cmd = int(msg.command)
        result = mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE and not math.isfinite(float(msg.param1)):
            result = mav.MAV_RESULT_DENIED  # a message id that is no number: refused, and said so
        elif (cmd == mav.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == mav.MAVLINK_MSG_ID_CAMERA_INFORMATION) \
                or cmd == mav.MAV_CMD_REQUEST_CAMERA_INFORMATION:
            self._send_information()
        elif cmd in (mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, mav.MAV_CMD_CAMERA_TRACK_POINT) \
                and not self.accepting_targets:
            result = mav.MAV_RESULT_TEMPORARILY_REJECTED
            log.info("ground station target refused: the vehicle is not yet ready to acquire")
        elif cmd == mav.MAV_CMD_CAMERA_TRACK_RECTANGLE:
            x0, y0, x1, y1 = (float(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4))
            if not all(map(math.isfinite, (x0, y0, x1, y1))) or not (0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1):
                result = mav.MAV_RESULT_DENIED
            else:
                with self._lock:
                    self.requested_box = (x0 * self.width, y0 * self.height, (x1 - x0) * self.width,
                                          (y1 - y0) * self.height)
                log.info("ground station asks to track rectangle %s", self.requested_box)
        elif cmd == mav.MAV_CMD_CAMERA_TRACK_POINT:
            x, y, r = (float(v) for v in (msg.param1, msg.param2, msg.param3))
            # the protocol's ranges: point and radius in 0..1 of the image
            if not all(map(math.isfinite, (x, y, r))) or not (0 <= x <= 1 and 0 <= y <= 1 and 0 <= r <= 1):
                result = mav.MAV_RESULT_DENIED
            else:
                side = min(max(r, 0.03) * self.width, self.width, self.height)
                # a square around the point, moved inside the image where the point is near an edge
                left = min(max(x * self.width - side / 2, 0.0), self.width - side)
                top = min(max(y * self.height - side / 2, 0.0), self.height - side)
                with self._lock:
                    self.requested_box = (left, top, side, side)
        elif cmd == mav.MAV_CMD_CAMERA_STOP_TRACKING:
            with self._lock:
                self.stop_requested = True
            log.info("ground station stopped tracking")
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        try:
            self.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        except OSError:
            pass

    def take_requested_box(self) -> tuple[float, float, float, float] | None:
        with self._lock:
            box, self.requested_box = self.requested_box, None
        return box

    def _send_information(self) -> None:
        name = list(b"statrack".ljust(32, b"\0"))
        model = list(b"spiking follow camera".ljust(32, b"\0"))
        self.mav.camera_information_send(int(self._now() * 1000) & 0xFFFFFFFF, name, model, 0, float("nan"),
                                         float("nan"), float("nan"), self.width, self.height, 0, CAP_TRACKING, 0, b"")

    def stream_status(self, box: tuple[float, float, float, float] | None, coasting: bool = False) -> None:
        now = self._now()
        if now - self._last_status < self.status_period:
            return
        self._last_status = now
        nan = float("nan")
        try:
            if box is None:
                self.mav.camera_tracking_image_status_send(mav.CAMERA_TRACKING_STATUS_FLAGS_IDLE,
                                                           mav.CAMERA_TRACKING_MODE_NONE, 0, nan, nan, nan, nan, nan,
                                                           nan, nan)
                return
            x, y, w, h = box
            W, H = float(self.width), float(self.height)
            status = mav.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
            self.mav.camera_tracking_image_status_send(status, mav.CAMERA_TRACKING_MODE_RECTANGLE,
                                                       mav.CAMERA_TRACKING_TARGET_DATA_IN_STATUS,
                                                       (x + w / 2) / W, (y + h / 2) / H, max(w / W, h / H) / 2,
                                                       x / W, y / H, (x + w) / W, (y + h) / H)
        except OSError:
            pass
