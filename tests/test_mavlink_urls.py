"""One MAVLink URL for both links: MAVSDK's and pymavlink's spellings both read, each translated
to the other library's, and anything else a one-line error before anything opens."""

import pytest

from companion.vehicle.base import LinkError
from companion.vehicle.urls import parse_mavlink_url


@pytest.mark.parametrize("url, pymavlink, mavsdk", [
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540"),
    ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540"),
    ("udpout://127.0.0.1:14550", "udpout:127.0.0.1:14550", "udpout://127.0.0.1:14550"),
    ("tcpout://127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("tcpin:0.0.0.0:5760", "tcpin:0.0.0.0:5760", "tcpin://0.0.0.0:5760"),
    ("udp://:14540", "udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540"),  # MAVSDK's deprecated form: listen
    ("udp://10.0.0.2:14550", "udpout:10.0.0.2:14550", "udpout://10.0.0.2:14550"),  # ... or send
    ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("serial:///dev/ttyACM0:57600", "/dev/ttyACM0", "serial:///dev/ttyACM0:57600"),
])
def test_both_spellings_translate(url, pymavlink, mavsdk):
    parsed = parse_mavlink_url(url)
    assert parsed.pymavlink == pymavlink and parsed.mavsdk == mavsdk
    assert parse_mavlink_url(parsed.pymavlink if parsed.kind != "serial" else parsed.mavsdk) == parsed


@pytest.mark.parametrize("url, says", [
    ("", "cannot read"),
    ("14540", "cannot read"),
    ("udpin://0.0.0.0", "no port"),
    ("udpin://0.0.0.0:99999", "bad port"),
    ("tcpout://:5760", "no host"),
    ("http://127.0.0.1:5760", "unknown MAVLink URL scheme"),
    ("serial:///dev/ttyACM0", "baud"),
    ("/dev/ttyUSB0", "baud"),
    ("udpin:0.0.0.0:abc", "bad port"),
])
def test_anything_else_is_a_clear_error(url, says):
    with pytest.raises(LinkError, match=says):
        parse_mavlink_url(url)
