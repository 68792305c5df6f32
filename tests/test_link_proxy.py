"""The bad-radio proxies on their own: loss from a seed, delay and jitter (which reorders),
cuts, both directions, UDP and TCP. Polled with deadlines."""

import socket
import time

import pytest

from companion.commands.sim import free_port
from sim_bridge.link_proxy import Impairment, TcpProxy, UdpProxy


def _udp(port=0):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.05)
    return s


def _drain(sock, want: int, deadline_s: float = 5.0) -> list[tuple[float, bytes]]:
    got, end = [], time.monotonic() + deadline_s
    while len(got) < want and time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(65535)
            got.append((time.monotonic(), data))
        except socket.timeout:
            pass
    return got


def _through_lossy_proxy(seed):
    listen, forward = free_port(), free_port()
    companion = _udp(forward)
    proxy = UdpProxy(listen, forward, to_companion=Impairment(loss=0.3), seed=seed)
    autopilot = _udp()
    try:
        got = []
        for k in range(400):  # one at a time, read as they come: only the proxy may lose them, not a full buffer
            autopilot.sendto(k.to_bytes(2, "big"), ("127.0.0.1", listen))
            end = time.monotonic() + 5.0
            while proxy.counts["to_companion"] + proxy.counts["lost"] <= k and time.monotonic() < end:
                time.sleep(0.0002)
            got += _drain(companion, proxy.counts["to_companion"] - len(got), deadline_s=1.0)
        return [int.from_bytes(d, "big") for _, d in got], proxy.counts
    finally:
        proxy.close()
        companion.close()
        autopilot.close()


def test_udp_loss_is_the_configured_share_and_the_same_for_a_seed():
    first, counts = _through_lossy_proxy(seed=4)
    again, _ = _through_lossy_proxy(seed=4)
    assert 240 <= len(first) <= 320 and counts["lost"] == 400 - len(first)
    assert first == again  # the same datagrams lost
    assert first == sorted(first)  # no delay: order kept


def test_udp_delay_jitter_reorder_and_the_way_back():
    listen, forward = free_port(), free_port()
    companion = _udp(forward)
    proxy = UdpProxy(listen, forward, to_companion=Impairment(delay_s=0.2, jitter_s=0.05),
                     to_autopilot=Impairment(delay_s=0.1), seed=1)
    autopilot = _udp()
    try:
        sent = time.monotonic()
        for k in range(50):
            autopilot.sendto(bytes([k]), ("127.0.0.1", listen))
        got = _drain(companion, 50)
        assert len(got) == 50 and min(t for t, _ in got) - sent >= 0.2
        order = [d[0] for _, d in got]
        assert order != sorted(order), "a jitter larger than the spacing reorders"
        start = time.monotonic()
        companion.sendto(b"ack", ("127.0.0.1", proxy._inner.getsockname()[1]))
        back = _drain(autopilot, 1)
        assert back and back[0][1] == b"ack" and back[0][0] - start >= 0.1
    finally:
        proxy.close()
        companion.close()
        autopilot.close()


def test_udp_cut_drops_everything_until_restored():
    listen, forward = free_port(), free_port()
    companion = _udp(forward)
    proxy = UdpProxy(listen, forward)
    autopilot = _udp()
    try:
        proxy.cut()
        for k in range(20):
            autopilot.sendto(b"x", ("127.0.0.1", listen))
        assert _drain(companion, 1, deadline_s=0.5) == [] and proxy.counts["cut"] == 20
        proxy.restore()
        autopilot.sendto(b"y", ("127.0.0.1", listen))
        assert [d for _, d in _drain(companion, 1)] == [b"y"]
    finally:
        proxy.close()
        companion.close()
        autopilot.close()


def test_tcp_delay_keeps_order_and_a_cut_stalls_without_losing():
    server_port, listen = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_STREAM)
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", server_port))
    server.listen(1)
    proxy = TcpProxy(listen, server_port, to_autopilot=Impairment(delay_s=0.1, jitter_s=0.05), seed=2)
    client = socket.create_connection(("127.0.0.1", listen), timeout=5)
    server.settimeout(5)
    conn, _ = server.accept()
    conn.settimeout(0.05)
    try:
        start = time.monotonic()
        for k in range(20):
            client.sendall(bytes([k]))
        data, end = b"", time.monotonic() + 5
        while len(data) < 20 and time.monotonic() < end:
            try:
                data += conn.recv(100)
            except socket.timeout:
                pass
        assert data == bytes(range(20)) and time.monotonic() - start >= 0.1
        proxy.cut()
        conn.sendall(b"held")
        client.settimeout(0.3)
        with pytest.raises(socket.timeout):
            client.recv(10)
        proxy.restore()
        client.settimeout(5)
        assert client.recv(10) == b"held"
    finally:
        proxy.close()
        client.close()
        conn.close()
        server.close()


def test_tcp_cannot_lose():
    with pytest.raises(ValueError, match="TCP loses nothing"):
        TcpProxy(free_port(socket.SOCK_STREAM), 1, to_companion=Impairment(loss=0.1))
