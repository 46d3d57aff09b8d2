"""The co-pilot's mission-upload client (sans-IO) against the simulator's mission store, frame by frame."""

from collections import Counter

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.framing import Frame, FrameParser
from copilot.mavlink.mission import COPILOT_COMPONENT, Home, MissionUpload, mission_items, waypoints
from sim.missions import MissionStore

VEHICLE, COPILOT = (1, 1), (1, COPILOT_COMPONENT)
HOME = Home(47.397742, 8.545594, 488.0, (2.0, -1.0, 0.0))


def frames(raw: bytes) -> list[Frame]:
    return [f for f in FrameParser(datagram=True).feed(raw) if isinstance(f, Frame)]


class Store:
    """The simulator's mission store behind pymavlink's parser and encoder, as the vehicle runs it."""

    def __init__(self):
        self.mav = mavlink.MAVLink(None, *VEHICLE)
        self.parser = mavlink.MAVLink(None)
        self.store = MissionStore(self.mav, Counter())

    def answer(self, raw: bytes, now: float) -> list[Frame]:
        out = []
        for msg in self.parser.parse_buffer(raw) or ():
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == COPILOT  # the co-pilot's own identity
            out += [f for answer in self.store.answer(msg, now) for f in frames(answer.pack(self.mav))]
        return out


def fly(upload: MissionUpload, store: Store, lose=()) -> int:
    """Run the upload to its end; frames whose sequence is in ``lose`` vanish. Returns how many were sent."""
    sent, now = upload.start(0.0), 0.0
    count = 0
    while upload.state == "sending" and now < 30:
        for raw in sent:
            count += 1
            if count in lose:
                continue
            for frame in store.answer(raw, now):
                sent_back = upload.receive(frame.msgid, frame.payload, now)
                sent = sent + sent_back
        sent = upload.timer(now)
        now += 0.1
    return count


def test_waypoints_keep_one_point_per_metre_of_travel_and_the_end():
    path = np.zeros((500, 3))
    path[100:300, 0] = np.linspace(0, 4.5, 200)  # 4.5 m north, then a hold
    path[300:, 0] = 4.5
    points = waypoints(path)
    steps = np.diff(points[:, 0])
    assert points[0, 0] == 0.0 and points[-1, 0] == 4.5 and len(points) == 6  # the hold adds none
    assert np.all((steps[:-1] >= 1.0) & (steps[:-1] < 1.03)) and 0 < steps[-1] < 1.0


def test_the_path_uploads_to_the_vehicle_and_is_its_mission_geodetic_from_home():
    points = np.array([[2.0, -1.0, -10.0], [3.0, -1.0, -10.0], [3.0, 0.0, -11.0]])
    store = Store()
    upload = MissionUpload(mission_items(points, HOME, VEHICLE), VEHICLE, COPILOT)
    fly(upload, store)
    assert upload.state == "done"
    kept = store.store.lists[mavlink.MAV_MISSION_TYPE_MISSION]
    assert len(kept) == 3
    first, _, last = kept
    assert (first.x, first.y, first.z) == (round(HOME.lat * 1e7), round(HOME.lon * 1e7), 10.0)  # home: at home
    assert last.x - first.x == round(1 / 6378137.0 * 180 / np.pi * 1e7) and last.z == 11.0
    assert all(item.command == mavlink.MAV_CMD_NAV_WAYPOINT and item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
               for item in kept)


def test_a_lost_frame_is_sent_again_and_a_silent_vehicle_fails_the_upload():
    points = np.zeros((4, 3))
    store = Store()
    upload = MissionUpload(mission_items(points, HOME, VEHICLE), VEHICLE, COPILOT)
    sent = fly(upload, store, lose={1, 3})  # the count and the second item
    assert upload.state == "done" and sent == 7 and len(store.store.lists[0]) == 4
    silent = MissionUpload([], VEHICLE, COPILOT, retry_s=1.0, tries=2)
    assert len(silent.start(0.0)) == 1 and silent.timer(0.5) == []
    assert len(silent.timer(1.0)) == 1 and len(silent.timer(2.0)) == 1 and silent.timer(3.0) == []
    assert silent.state == "failed: no answer after 2 tries"


def test_a_refused_upload_says_why():
    store = Store()
    upload = MissionUpload(mission_items(np.zeros((1001, 3)), HOME, VEHICLE), VEHICLE, COPILOT)  # over 1000
    fly(upload, store)
    assert upload.state == "failed: MAV_MISSION_NO_SPACE"
