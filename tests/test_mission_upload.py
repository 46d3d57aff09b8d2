"""The co-pilot's mission-upload client (sans-IO) against the simulator's mission store, frame by frame.

The client returns messages; the harness frames them as the proxy core does (``Component``), and
one test runs the upload through the core itself, checked by pymavlink's own signing receiver.
"""

from collections import Counter

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.component import Component, payload
from copilot.mavlink.core import ProxyCore
from copilot.mavlink.framing import Frame, FrameParser
from copilot.mavlink.mission import COPILOT_COMPONENT, Home, MissionUpload, mission_items, waypoints
from copilot.mavlink.signing import mavlink_timestamp
from copilot.skills.session import Sessions
from copilot.skills.task_mission import TaskMission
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
    own = Component(*COPILOT)
    sent, now = upload.start(0.0), 0.0
    count = 0
    while upload.state == "sending" and now < 30:
        for msgid, body in sent:
            count += 1
            if count in lose:
                continue
            for frame in store.answer(own.frame(msgid, body, 0.0), now):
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
    upload = MissionUpload(mission_items(points, HOME, VEHICLE), VEHICLE)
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
    upload = MissionUpload(mission_items(points, HOME, VEHICLE), VEHICLE)
    sent = fly(upload, store, lose={1, 3})  # the count and the second item
    assert upload.state == "done" and sent == 7 and len(store.store.lists[0]) == 4
    silent = MissionUpload([], VEHICLE, retry_s=1.0, tries=2)
    assert len(silent.start(0.0)) == 1 and silent.timer(0.5) == []
    assert len(silent.timer(1.0)) == 1 and len(silent.timer(2.0)) == 1 and silent.timer(3.0) == []
    assert silent.state == "failed: no answer after 2 tries"


def test_a_refused_upload_says_why():
    store = Store()
    upload = MissionUpload(mission_items(np.zeros((1001, 3)), HOME, VEHICLE), VEHICLE)  # over 1000
    fly(upload, store)
    assert upload.state == "failed: MAV_MISSION_NO_SPACE"


def test_a_message_payload_is_what_pymavlink_puts_on_the_wire():
    mav = mavlink.MAVLink(None, *COPILOT)
    for msg in (mavlink.MAVLink_mission_count_message(1, 1, 0, 0),  # all zero: one byte stays
                mavlink.MAVLink_mission_count_message(1, 1, 3, 0),  # trailing zeros cut
                *mission_items(np.array([[2.0, -1.0, -10.0]]), HOME, VEHICLE)):
        frame, = frames(msg.pack(mav))
        assert payload(msg) == frame.payload


def test_the_core_frames_the_upload_once_in_its_own_sequence_and_signing_stream():
    """The task path's upload through the proxy core, signed: pymavlink's receiver takes every frame
    (signature and rising timestamps), all from the co-pilot's component, numbered without a gap."""
    key, unix = bytes(range(32)), 1.8e9
    core = ProxyCore(["pilot"], "vehicle", max_thrust=30.0, pilot_key=key, unix_offset=unix)
    path = np.zeros((400, 3))
    path[:, 0], path[:, 2] = np.linspace(0.0, 5.0, 400), -10.0
    sessions = Sessions({"C": path})
    core.companion = TaskMission(sessions)
    vehicle = mavlink.MAVLink(None, *VEHICLE)
    store = MissionStore(vehicle, Counter())
    checker = mavlink.MAVLink(None)
    checker.signing.secret_key, checker.signing.timestamp = key, mavlink_timestamp(unix)
    home = vehicle.home_position_encode(473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
    core.receive("vehicle", home.pack(vehicle), 0.0)
    sessions.arm("C")
    seqs, now = [], 0.0
    queue = core.timer(now)
    while queue or core.companion.upload.state == "sending" and now < 10:
        answers = []
        for item in queue:
            if item.endpoint != "vehicle":
                continue
            msg = checker.decode(bytearray(item.data))  # raises on a bad CRC, signature or timestamp
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == COPILOT and msg.get_signed()
            seqs.append(msg.get_seq())
            for answer in store.answer(msg, now):
                answers += core.receive("vehicle", answer.pack(vehicle), now)
        now += 0.02
        queue = answers + core.timer(now)
    assert core.companion.upload.state == "done"
    assert len(store.lists[mavlink.MAV_MISSION_TYPE_MISSION]) == len(core.companion.upload.items) > 2
    assert seqs == list(range(len(seqs))) and len(seqs) == len(core.companion.upload.items) + 1
