"""The live status of `statrack fly`: one line in place in a terminal, log lines otherwise."""

import io
import logging

from companion.status_line import StatusLine, format_status

STATUS = {"phase": "follow", "t": 12.34, "frames": 40, "score": 0.87, "distance_m": 15.2,
          "setpoint": [1.0, -0.5, 0.0, 0.1], "action": "follow"}


def test_the_line_says_phase_rate_score_distance_setpoint_and_safety():
    line = format_status(STATUS, 19.5)
    for part in ("follow", "t=  12.3s", "19.5 fps", "score 0.87", "target  15.2 m", "v=(+1.0,-0.5,+0.0) m/s",
                 "safety follow"):
        assert part in line, (part, line)
    assert "score -" in format_status({"phase": "takeoff", "t": 1.0}, None)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_terminal_gets_the_line_rewritten_in_place():
    out = _Terminal()
    status = StatusLine(lambda: STATUS, stream=out)
    status.show_once()
    status.show_once()
    assert out.getvalue().count("\r\033[K") == 2 and "\n" not in out.getvalue()


def test_a_pipe_gets_log_lines_every_few_seconds(caplog):
    status = StatusLine(lambda: STATUS, stream=io.StringIO())
    assert not status.tty and status.period == 5.0
    with caplog.at_level(logging.INFO, logger="companion.status"):
        status.show_once()
    assert any("score 0.87" in r.getMessage() for r in caplog.records)
