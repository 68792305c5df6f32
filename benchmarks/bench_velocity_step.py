"""The embedded simulator's velocity response: a 2 m/s step command, as a follow controller asks.

    python benchmarks/bench_velocity_step.py [--speed 2.0] [--seconds 6] [--json FILE]

For each personality (PX4, ArduPilot) the simulator is started in lockstep, a pymavlink link
arms, climbs to 10 m, enters the follow mode (OFFBOARD / GUIDED) and streams a north velocity
setpoint at 20 Hz; the speed the vehicle reports (LOCAL_POSITION_NED) is read at each setpoint
tick. Printed: the speed 0.5, 1, 2, 3 and 5 s after the step and the time to 90% of it. Real
PX4 SIH was seen to reach about 1.5-1.7 m/s of a 2 m/s command over 5 s (drag); compare before
tuning a follow on the embedded simulator for a real autopilot.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from companion.clock import LockstepClock  # noqa: E402
from companion.commands.sim import loopback_links, start_simulator, stop_simulator  # noqa: E402
from companion.vehicle.pymavlink_link import PymavlinkLink  # noqa: E402
from tracker.bench import cpu_model  # noqa: E402

MARKS_S = (0.5, 1.0, 2.0, 3.0, 5.0)


def step_response(autopilot: str, speed: float, seconds: float, workdir: Path) -> dict:
    sim_urls, urls = loopback_links(autopilot, 1)
    proc = start_simulator(autopilot, sim_urls, ["--lockstep", "--boot-time", "2"],
                           log_path=workdir / f"{autopilot}.log")
    clock = LockstepClock(step_ms=10)
    link = PymavlinkLink(urls[0], autopilot, clock=clock)
    try:
        with clock.participant():
            link.connect(timeout=30.0)
            link.request_streams()
            link.wait_ready(timeout=60.0)
            link.arm_and_takeoff(10.0)
            link.start_follow()
            for _ in range(40):  # settle in the follow mode at zero velocity
                link.send_velocity(0.0, 0.0, 0.0, 0.0)
                clock.sleep(0.05)
            start = clock.now()
            times, speeds = [], []
            while clock.now() - start < seconds:
                link.send_velocity(speed, 0.0, 0.0, 0.0)
                clock.sleep(0.05)
                state = link.snapshot()
                times.append(clock.now() - start)
                speeds.append(float(state.velocity_ned[0]))
            link.hold()
    finally:
        link.close()
        stop_simulator(proc)
    t, v = np.array(times), np.array(speeds)
    reached = np.nonzero(v >= 0.9 * speed)[0]
    return {"speed_at_s": {f"{m:g}": round(float(np.interp(m, t, v)), 3) for m in MARKS_S if m <= seconds},
            "time_to_90pct_s": round(float(t[reached[0]]), 2) if len(reached) else None,
            "final_m_s": round(float(v[-1]), 3)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--speed", type=float, default=2.0, help="the commanded north speed, m/s")
    parser.add_argument("--seconds", type=float, default=6.0, help="how long the step is held")
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args(argv)
    print(f"{cpu_model()}, {os.cpu_count()} CPUs; a {args.speed:g} m/s north step at 10 m, lockstep")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for autopilot in ("px4", "ardupilot"):
            results[autopilot] = step_response(autopilot, args.speed, args.seconds, Path(tmp))
    header = " | ".join(f"{m:g} s" for m in MARKS_S if m <= args.seconds)
    print(f"| personality | {header} | to 90% |")
    print("|---|" + "---|" * (len(header.split("|")) + 1))
    for autopilot, r in results.items():
        cells = " | ".join(f"{v:.2f}" for v in r["speed_at_s"].values())
        to90 = "never" if r["time_to_90pct_s"] is None else f"{r['time_to_90pct_s']:.2f} s"
        print(f"| {autopilot} | {cells} | {to90} |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
