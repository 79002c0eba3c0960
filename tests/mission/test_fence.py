"""Jammer keep-out fences and rally points (mavplan.mission.fence)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavplan.geodesy import GeodeticOrigin, enu_points_to_geodetic
from mavplan.mission.fence import FlownGeometry, jammer_fence, rally_at
from mavplan.mission.items import Firmware, MissionType, e7_to_deg

ORIGIN = GeodeticOrigin(-35.363261, 149.165230, 584.0)
JAMMERS = (("j1", "j2"), np.array([[0.0, 0.0, 0.0], [500.0, 300.0, 0.0]]), np.array([30.0, 60.0]))


def _geometry(path) -> FlownGeometry:
    g = FlownGeometry()
    g.add_polyline("timed path", np.asarray(path, dtype=float))
    return g


@pytest.mark.parametrize("firmware, frame", [(Firmware.ARDUPILOT, mavlink.MAV_FRAME_GLOBAL_INT), (Firmware.PX4, mavlink.MAV_FRAME_GLOBAL)])
def test_jammers_the_path_stays_clear_of_become_exclusion_circles(firmware, frame):
    geometry = _geometry([[-500, 200, 150], [1000, 200, 150]])  # 200 m north of j1, 100 m south of j2
    items, decisions = jammer_fence(geometry, *JAMMERS, margin_m=10.0, origin=ORIGIN, firmware=firmware)
    assert [d.included for d in decisions] == [True, True]
    assert [it.seq for it in items] == [0, 1]
    for it, radius, centre in zip(items, (40.0, 70.0), JAMMERS[1]):
        assert it.command == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION and it.frame == frame
        assert it.mission_type == MissionType.FENCE and it.param1 == radius
        lat, lon, _ = enu_points_to_geodetic(centre, ORIGIN)[0]
        assert (e7_to_deg(it.x), e7_to_deg(it.y)) == (pytest.approx(lat, abs=1e-7), pytest.approx(lon, abs=1e-7))


def test_on_px4_a_circle_within_its_breach_prediction_of_the_path_is_left_out_saying_why():
    """PX4 tests its fence 2 loiter radii ahead of a fixed wing (GF_PREDICT) and goes to Hold on a predicted
    breach: a route passing 12 m outside a circle did, in PX4 SIH.  ArduPlane's fence has no prediction."""
    geometry = _geometry([[-500, 100, 150], [1000, 100, 150]])  # 100 m north of j1 (r 30): 70 m outside it
    _, on_ardupilot = jammer_fence(geometry, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.ARDUPILOT)
    items, on_px4 = jammer_fence(geometry, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.PX4, predict_m=160.0)
    assert on_ardupilot[0].included and not on_px4[0].included
    assert [it.param1 for it in items] == []  # j2 (r 60) is 200 m off the route: within 160 m of its edge too
    assert on_px4[0].note("uav1") == ("fence: jammer j1 exclusion circle r=30 m left out: uav1's flown path (timed path) "
                                      "passes 70.0 m outside it, within the 160 m ahead where PX4 predicts a breach "
                                      "(2 x the loiter radius): it would go to Hold there")
    far = _geometry([[-500, 400, 150], [1000, 400, 150]])  # 400 m from j1, 100 m from j2 (r 60)
    _, decisions = jammer_fence(far, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.PX4, predict_m=160.0)
    assert [d.included for d in decisions] == [True, False]


def test_a_circle_the_path_passes_over_is_left_out_with_a_note_saying_how_close():
    # 150 m above j1: outside its 30 m half-ball, inside its vertical cylinder
    geometry = _geometry([[-500, 12, 150], [1000, 12, 150]])
    items, decisions = jammer_fence(geometry, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.ARDUPILOT)
    assert [d.jammer for d in decisions if not d.included] == ["j1"]
    assert len(items) == 1 and items[0].param1 == 60.0
    note = decisions[0].note("uav2")
    assert note == ("fence: jammer j1 exclusion circle r=30 m left out: uav2's flown path (timed path) "
                    "comes within 12.0 m of its centre, 18.0 m inside the cylinder")


def test_hold_circles_count_as_flown():
    geometry = _geometry([[-500, 500, 150], [1000, 500, 150]])
    geometry.circles.append(("hold", np.array([500.0, 400.0, 150.0]), 80.0))  # passes 20 m from j2's centre
    _, decisions = jammer_fence(geometry, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.PX4)
    j2 = decisions[1]
    assert not j2.included and j2.closest_part == "hold" and j2.clearance_m == pytest.approx(20.0)


def test_rally_point_sits_at_the_hold_relative_to_home():
    (item,) = rally_at(np.array([100.0, 200.0, 150.0]), np.array([0.0, 0.0, 0.0]), ORIGIN, z=150.0)
    assert item.command == mavlink.MAV_CMD_NAV_RALLY_POINT and item.mission_type == MissionType.RALLY
    assert item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and item.z == 150.0 and item.seq == 0


def test_a_loiter_entered_at_its_centre_counts_as_its_whole_disk():
    # the end loiter starts at the last trajectory point, its centre, and spirals out to its circle:
    # j1 (30 m) sits 45 m from the centre of an 80 m loiter, 35 m inside the circle -- the ring alone
    # would clear it, the way out to the ring may not
    ring, disk = _geometry([[-500, 500, 150], [-400, 500, 150]]), _geometry([[-500, 500, 150], [-400, 500, 150]])
    centre = np.array([45.0, 0.0, 150.0])
    ring.circles.append(("end loiter", centre, 80.0))
    disk.disks.append(("end loiter", centre, 80.0))
    _, by_ring = jammer_fence(ring, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.PX4)
    _, by_disk = jammer_fence(disk, *JAMMERS, margin_m=0.0, origin=ORIGIN, firmware=Firmware.PX4)
    assert by_ring[0].included and by_ring[0].clearance_m == pytest.approx(35.0)
    assert not by_disk[0].included and by_disk[0].clearance_m == 0.0 and by_disk[0].closest_part == "end loiter"
