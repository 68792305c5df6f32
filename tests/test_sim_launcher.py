"""The one way the simulator is started as a child process (`statrack fly --sim` and the tests'
sim_helpers use it): its links, its start-up check, and how it is stopped."""

import subprocess
import sys

import pytest

from companion.commands.common import CommandError
from companion.commands.sim import loopback_links, start_simulator, stop_simulator
from companion.cli import build_parser
from sim_bridge.autopilot import PX4, ArduCopter
from sim_bridge.boot_times import BOOT_TIME_S


def test_px4_links_are_udp_to_the_client_and_ardupilot_links_tcp_servers():
    sim, client = loopback_links("px4", 3)
    ports = [int(u.rsplit(":", 1)[1]) for u in sim]
    assert [u.rsplit(":", 1)[0] for u in sim] == ["udpout:127.0.0.1"] * 3
    assert client == [f"udpin:127.0.0.1:{p}" for p in ports] and len(set(ports)) == 3
    sim, client = loopback_links("ardupilot", 2)
    ports = [int(u.rsplit(":", 1)[1]) for u in sim]
    assert sim == [f"tcpin:127.0.0.1:{p}" for p in ports] and client == [f"tcp:127.0.0.1:{p}" for p in ports]


def test_a_simulator_that_exits_at_once_is_a_clear_error(tmp_path):
    log = tmp_path / "sim.log"
    with pytest.raises(CommandError, match="exited at once with status 2"):
        start_simulator("px4", ["udpout:127.0.0.1:1"], ["--speed", "0"], log_path=log)
    assert "--speed must be positive" in log.read_text()


def test_stop_returns_the_exit_status_and_kills_what_ignores_sigterm():
    code = "import signal, sys, time; signal.signal(signal.SIGTERM, {}); print('ready', flush=True); time.sleep(60)"
    polite = subprocess.Popen([sys.executable, "-c", code.format("lambda *a: sys.exit(0)")], stdout=subprocess.PIPE)
    stubborn = subprocess.Popen([sys.executable, "-c", code.format("signal.SIG_IGN")], stdout=subprocess.PIPE)
    for proc in (polite, stubborn):
        assert proc.stdout.readline() == b"ready\n"  # the handler is in place
    assert stop_simulator(polite, timeout_s=10.0) == 0
    assert stop_simulator(stubborn, timeout_s=0.5) is None
    assert stubborn.returncode == -9
    for proc in (polite, stubborn):
        proc.stdout.close()


def test_boot_times_are_the_autopilots_and_the_help_states_them(capsys):
    assert PX4.boot_time_s == BOOT_TIME_S["px4"] and ArduCopter.boot_time_s == BOOT_TIME_S["ardupilot"]
    with pytest.raises(SystemExit):
        build_parser().parse_args(["sim", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"px4 {BOOT_TIME_S['px4']:g} s, ardupilot {BOOT_TIME_S['ardupilot']:g} s" in text
