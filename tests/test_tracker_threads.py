"""`statrack fly` leaves a core to the rest of the companion: the tracker's torch threads default
to the CPU count less one. On two loaded cores, two OpenMP threads beside the simulator and the
recorder cut the mission's frame rate tenfold (2026-12-17); the int8 network loses ~10% with one."""

import pytest

from companion.commands.fly import tracker_threads


@pytest.mark.parametrize("cpus,threads", [(1, 1), (2, 1), (4, 3), (16, 15), (None, 1)])
def test_one_core_is_left_to_the_camera_link_and_recorder(cpus, threads):
    assert tracker_threads(cpus) == threads
