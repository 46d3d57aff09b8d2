"""The vehicle keeps a mission: the MAVLink mission protocol in memory, with real pymavlink frames."""

import math

from pymavlink.dialects.v20 import common as mavlink
from test_vehicle import Pilot

from sim.missions import RETRY_S, TIMEOUT_S
from sim.vehicle import Vehicle

MISSION, FENCE, RALLY = 0, 1, 2
WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
REL_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
HOME = (473977420, 85455940)  # degE7


def path(n: int) -> list[tuple[int, int, float]]:
    """n waypoints east of home, 2 m apart, at 3 m."""
    return [(HOME[0], HOME[1] + 265 * i, 3.0) for i in range(n)]


def item(pilot: Pilot, seq: int, lat: int, lon: int, alt: float, frame=REL_ALT, mission_type=MISSION):
    return pilot.mav.mission_item_int_encode(1, 1, seq, frame, WAYPOINT, 0, 1, 0.0, 0.5, 0.0, math.nan, lat, lon, alt,
                                             mission_type)


def upload(pilot: Pilot, points, mission_type=MISSION):
    """QGroundControl's upload: MISSION_COUNT, then each requested item; returns the final MISSION_ACK."""
    pilot.send(pilot.mav.mission_count_encode(1, 1, len(points), mission_type))
    for _ in points:
        (request,) = pilot.take("MISSION_REQUEST_INT")
        assert request.mission_type == mission_type and (request.target_system, request.target_component) == (255, 190)
        pilot.send(item(pilot, request.seq, *points[request.seq], mission_type=mission_type))
    (ack,) = pilot.take("MISSION_ACK")
    return ack


def download(pilot: Pilot, mission_type=MISSION, use_int=True):
    pilot.send(pilot.mav.mission_request_list_encode(1, 1, mission_type))
    (count,) = pilot.take("MISSION_COUNT")
    items = []
    for seq in range(count.count):
        if use_int:
            pilot.send(pilot.mav.mission_request_int_encode(1, 1, seq, mission_type))
            (got,) = pilot.take("MISSION_ITEM_INT")
        else:
            pilot.send(pilot.mav.mission_request_encode(1, 1, seq, mission_type))
            (got,) = pilot.take("MISSION_ITEM")
        items.append(got)
    pilot.send(pilot.mav.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type))
    assert not pilot.take("MISSION_ACK")
    return count, items


def test_lists_start_empty_as_px4_answers_them():
    pilot = Pilot()
    for mission_type in (MISSION, FENCE, RALLY):  # QGroundControl's connect downloads all three
        count, items = download(pilot, mission_type)
        assert (count.count, count.mission_type, count.target_system, count.target_component) == (0, mission_type, 255, 190)
    answers = {  # (message, expected MISSION_ACK type); every answer echoes the mission type
        "empty upload": (pilot.mav.mission_count_encode(1, 1, 0, FENCE), mavlink.MAV_MISSION_ACCEPTED),
        "too many": (pilot.mav.mission_count_encode(1, 1, 9, RALLY), mavlink.MAV_MISSION_NO_SPACE),
        "clear all": (pilot.mav.mission_clear_all_encode(1, 1, mavlink.MAV_MISSION_TYPE_ALL), mavlink.MAV_MISSION_ACCEPTED),
        "item of an empty list": (pilot.mav.mission_request_int_encode(1, 1, 0, RALLY), mavlink.MAV_MISSION_ERROR),
        "unknown type": (pilot.mav.mission_request_list_encode(1, 1, 7), mavlink.MAV_MISSION_UNSUPPORTED),
    }
    for name, (msg, result) in answers.items():
        pilot.send(msg)
        (ack,) = pilot.take("MISSION_ACK")
        assert (ack.type, ack.mission_type, ack.target_system) == (result, msg.mission_type, 255), name
    # PX4's addressing: the mission planner component is us too; broadcast or another system is not.
    pilot.send(pilot.mav.mission_request_list_encode(1, mavlink.MAV_COMP_ID_MISSIONPLANNER, 0))
    assert pilot.take("MISSION_COUNT")
    pilot.send(pilot.mav.mission_request_list_encode(0, 0, 0))
    pilot.send(pilot.mav.mission_request_list_encode(2, 1, 0))
    assert not pilot.inbox and pilot.vehicle.counters["not_for_us"] == 2


def test_upload_then_download_round_trips_every_field():
    pilot = Pilot()
    points = path(5)
    ack = upload(pilot, points)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    count, items = download(pilot)
    assert count.count == 5
    assert [(i.seq, i.x, i.y, i.z, i.frame, i.command) for i in items] == [
        (seq, *p, REL_ALT, WAYPOINT) for seq, p in enumerate(points)]
    assert items[0].param2 == 0.5 and math.isnan(items[0].param4) and items[0].autocontinue == 1
    # The deprecated float form answers too, in the float frame.
    _, floats = download(pilot, use_int=False)
    assert floats[2].frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT and abs(floats[2].y - points[2][1] * 1e-7) < 1e-6
    # Another component (the co-pilot's, QGroundControl's) downloads the same list.
    other = Pilot(pilot.vehicle)
    other.mav = mavlink.MAVLink(None, 1, 191)
    assert download(other)[0].count == 5
    # A new upload replaces it; clearing empties it.
    assert upload(pilot, path(2)).type == mavlink.MAV_MISSION_ACCEPTED
    assert download(pilot)[0].count == 2
    pilot.send(pilot.mav.mission_clear_all_encode(1, 1, MISSION))
    assert pilot.take("MISSION_ACK")[0].type == mavlink.MAV_MISSION_ACCEPTED and download(pilot)[0].count == 0


def test_fence_and_rally_are_separate_lists():
    pilot = Pilot()
    upload(pilot, path(3))
    assert upload(pilot, path(4), FENCE).type == mavlink.MAV_MISSION_ACCEPTED
    assert [download(pilot, kind)[0].count for kind in (MISSION, FENCE, RALLY)] == [3, 4, 0]


def test_a_lost_item_is_asked_for_again_and_a_stalled_upload_times_out_keeping_the_old_list():
    pilot = Pilot()
    upload(pilot, path(2))
    pilot.send(pilot.mav.mission_count_encode(1, 1, 3, MISSION))
    assert pilot.take("MISSION_REQUEST_INT")[0].seq == 0
    pilot.send(item(pilot, 0, *path(3)[0]))
    assert pilot.take("MISSION_REQUEST_INT")[0].seq == 1
    pilot.send(item(pilot, 2, *path(3)[2]))  # out of order: ignored
    assert not pilot.take("MISSION_REQUEST_INT")
    pilot.fly(RETRY_S + 0.02)
    assert [r.seq for r in pilot.take("MISSION_REQUEST_INT")] == [1]  # asked again
    pilot.fly(TIMEOUT_S)
    retries = pilot.take("MISSION_REQUEST_INT")
    assert {r.seq for r in retries} == {1} and len(retries) >= TIMEOUT_S / RETRY_S - 2
    (ack,) = pilot.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED and ack.target_system == 255
    assert any("timed out" in m.text for m in pilot.take("STATUSTEXT"))
    assert download(pilot)[0].count == 2  # the old list stands
    pilot.fly(1.0)
    assert not pilot.take("MISSION_REQUEST_INT")  # and nothing more is asked


def test_bad_items_end_the_upload_with_the_spec_error():
    cases = {
        "local frame": (dict(frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        "NaN altitude": (dict(alt=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7),
        "latitude": (dict(lat=910_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        "longitude": (dict(lon=-1_810_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        "type": (dict(mission_type=RALLY), mavlink.MAV_MISSION_INVALID),
    }
    for name, (change, result) in cases.items():
        pilot = Pilot()
        upload(pilot, path(1))
        pilot.send(pilot.mav.mission_count_encode(1, 1, 1, MISSION))
        pilot.take("MISSION_REQUEST_INT")
        fields = dict(zip(("lat", "lon", "alt"), path(1)[0])) | change
        pilot.send(item(pilot, 0, **fields))
        (ack,) = pilot.take("MISSION_ACK")
        assert (ack.type, ack.mission_type) == (result, MISSION), name
        assert download(pilot)[0].count == 1, name  # the old list stands
        pilot.fly(TIMEOUT_S + 0.1)
        assert not pilot.take("MISSION_REQUEST_INT") and not pilot.take("MISSION_ACK"), name


def test_one_upload_at_a_time():
    vehicle = Vehicle()
    first, second = Pilot(vehicle), Pilot(vehicle)
    second.mav = mavlink.MAVLink(None, 1, 191)
    first.send(first.mav.mission_count_encode(1, 1, 2, MISSION))
    first.take("MISSION_REQUEST_INT")
    second.send(second.mav.mission_count_encode(1, 1, 1, MISSION))
    (ack,) = second.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_DENIED and ack.target_component == 191
    first.inbox.clear()
    first.send(item(first, 0, *path(2)[0]))
    first.send(item(first, 1, *path(2)[1]))
    assert first.take("MISSION_ACK")[-1].type == mavlink.MAV_MISSION_ACCEPTED
