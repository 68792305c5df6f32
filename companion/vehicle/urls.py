"""One MAVLink connection URL for both links: pymavlink's spelling and MAVSDK's are both accepted
and translated to whichever library opens the link.

| meaning                     | MAVSDK                       | pymavlink                 |
|-----------------------------|------------------------------|---------------------------|
| listen on a UDP port        | `udpin://0.0.0.0:14540`      | `udpin:0.0.0.0:14540`     |
| send to a UDP port          | `udpout://127.0.0.1:14550`   | `udpout:127.0.0.1:14550`  |
| connect to a TCP server     | `tcpout://127.0.0.1:5760`    | `tcp:127.0.0.1:5760`      |
| serve TCP                   | `tcpin://0.0.0.0:5760`       | `tcpin:0.0.0.0:5760`      |
| serial port at a baud rate  | `serial:///dev/ttyACM0:57600`| `/dev/ttyACM0` + baud     |

MAVSDK's deprecated `udp://:14540` (empty or 0.0.0.0 host: listen, else send) and `tcp://H:P`
(connect) are read as MAVSDK reads them. A URL that fits none of these is a `LinkError` naming
the forms that work, raised before anything is opened.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

from .base import LinkError

UDP_IN, UDP_OUT, TCP_OUT, TCP_IN, SERIAL = "udpin", "udpout", "tcpout", "tcpin", "serial"
FORMS = ("udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://HOST:PORT, serial:///dev/DEVICE:BAUD "
         "(or pymavlink's udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT)")
_PYMAVLINK_SCHEMES = {"udpin": UDP_IN, "udp": UDP_IN, "udpout": UDP_OUT, "tcp": TCP_OUT, "tcpin": TCP_IN}
_MAVSDK_SCHEMES = {"udpin": UDP_IN, "udpout": UDP_OUT, "tcpout": TCP_OUT, "tcpin": TCP_IN}
_HOST = re.compile(r"^[A-Za-z0-9.\-]*$")


@dataclass(frozen=True)
class MavlinkUrl:
    """A parsed connection: `kind` (udpin, udpout, tcpout, tcpin, serial) and where."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def pymavlink(self) -> str:
        """The URL as `pymavlink.mavutil.mavlink_connection` takes it (serial: the device; the baud
        goes as its own argument, `baud`)."""
        if self.kind == SERIAL:
            return self.device
        scheme = {UDP_IN: "udpin", UDP_OUT: "udpout", TCP_OUT: "tcp", TCP_IN: "tcpin"}[self.kind]
        return f"{scheme}:{self.host}:{self.port}"

    @property
    def mavsdk(self) -> str:
        """The URL as MAVSDK's `add_any_connection` takes it."""
        if self.kind == SERIAL:
            return f"serial://{self.device}:{self.baud}"
        return f"{self.kind}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.mavsdk


def _port(text: str, url: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise LinkError(f"bad port in MAVLink URL {url!r}: {text!r} (1-65535)")
    return int(text)


def _host_port(rest: str, url: str, listen: bool) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep:
        raise LinkError(f"MAVLink URL {url!r} has no port; use {FORMS}")
    if not host:
        if not listen:
            raise LinkError(f"MAVLink URL {url!r} has no host to connect to")
        host = "0.0.0.0"
    if not _HOST.match(host):
        raise LinkError(f"bad host in MAVLink URL {url!r}: {host!r}")
    return host, _port(port, url)


def _serial(rest: str, url: str) -> MavlinkUrl:
    device, sep, baud = rest.rpartition(":")
    if not sep or not device.startswith("/") or not baud.isdigit() or int(baud) <= 0:
        raise LinkError(f"serial MAVLink URL {url!r} needs a device and a baud rate: serial:///dev/ttyACM0:57600")
    return MavlinkUrl(SERIAL, device=device, baud=int(baud))


def _is_any(host: str) -> bool:
    if host in ("", "0.0.0.0"):
        return True
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False


def parse_mavlink_url(url: str) -> MavlinkUrl:
    """Either library's spelling of a connection; LinkError for anything else."""
    text = (url or "").strip()
    if "://" in text:
        scheme, _, rest = text.partition("://")
        if scheme == "serial" or scheme == "serial_flowcontrol":
            return _serial(rest, text)
        if scheme in _MAVSDK_SCHEMES:
            kind = _MAVSDK_SCHEMES[scheme]
            return MavlinkUrl(kind, *_host_port(rest, text, listen=kind in (UDP_IN, TCP_IN)))
        if scheme == "udp":  # deprecated in MAVSDK: an empty or any-address host listens
            host, port = _host_port(rest, text, listen=True)
            return MavlinkUrl(UDP_IN if _is_any(host) else UDP_OUT, host, port)
        if scheme == "tcp":  # deprecated in MAVSDK: connect
            return MavlinkUrl(TCP_OUT, *_host_port(rest, text, listen=False))
        raise LinkError(f"unknown MAVLink URL scheme {scheme!r} in {text!r}; use {FORMS}")
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _PYMAVLINK_SCHEMES:
        kind = _PYMAVLINK_SCHEMES[scheme]
        return MavlinkUrl(kind, *_host_port(rest, text, listen=kind in (UDP_IN, TCP_IN)))
    if text.startswith("/dev/") or text.upper().startswith("COM"):
        raise LinkError(f"a serial port needs its baud rate: serial://{text}:57600")
    raise LinkError(f"cannot read MAVLink URL {text!r}; use {FORMS}")
