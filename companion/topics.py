"""The topic names of a flight recording, in one place: the mission writes the pipeline topics,
the recorder the rest, and the reader, the replay and the benchmarks look them up by these
names. A module of its own, without the recorder's MCAP and protobuf imports, so the mission
can name its topics without importing the recorder."""

from __future__ import annotations

# what the mission's pipeline saw and did, enough to run it again (`statrack replay`)
INIT = "/companion/init"
ACTIVATE = "/companion/activate"
MEASUREMENT = "/companion/measurement"
TICK = "/companion/tick"
PIPELINE = (INIT, ACTIVATE, MEASUREMENT, TICK)

# what the recorder adds around them
CONFIG = "/run/config"
SUMMARY = "/run/summary"
IMAGE = "/camera/image"
ANNOTATIONS = "/camera/annotations"
TRUTH = "/sim/truth"
SAFETY = "/safety/events"
MAVLINK_IN = "/mavlink/in"
MAVLINK_OUT = "/mavlink/out"
