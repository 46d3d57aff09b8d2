"""QGroundControl's connect sequence, replayed by pymavlink against `copilot demo` over UDP on 127.0.0.1.

The requests, their order and their addressing follow QGroundControl's own source
(``src/Vehicle/InitialConnectStateMachine``: AUTOPILOT_VERSION, PROTOCOL_VERSION, the
standard modes, component information, the parameters, then the mission, geofence and rally
point downloads of ``PlanManager``, each closed by a MISSION_ACK), plus the older QGC's
MAV_CMD_REQUEST_PROTOCOL_VERSION. Like QGC, the script listens on a UDP port the demo's pilot
link sends to, so the frames pass the real proxy (and its co-pilot) to the real simulator and
back. Every request must be answered, with what PX4 would answer, and nothing may warn.
"""

import signal
import subprocess
import sys
import time

import pytest
from copilot.testing.ports import free_udp_port
from copilot.testing.processes import stop
from pymavlink import mavutil
from pymavlink.dialects.v10 import common as common_v1
from pymavlink.dialects.v20 import common as common_v2

from copilot.mavlink.extra_messages import (
    MAVLINK_MSG_ID_PROTOCOL_VERSION,
    MAVLink_protocol_version_message,
)

mavlink = mavutil.mavlink
QGC = (255, 190)  # QGroundControl's system and component ids
AUTOPILOT = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)


class Qgc:
    """The replaying ground station: send a request, wait for the message that answers it."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=QGC[0],
                                               source_component=QGC[1], dialect="common")
        self.warnings: list[str] = []

    def close(self) -> None:
        self.conn.close()

    def wait(self, kind: str, condition=lambda m: True, timeout: float = 5.0):
        """The first ``kind`` message meeting ``condition``, or None; warnings seen meanwhile are kept."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=[kind, "STATUSTEXT"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT" and kind != "STATUSTEXT":
                if msg.severity <= mavlink.MAV_SEVERITY_WARNING:
                    self.warnings.append(msg.text)
            elif condition(msg):
                return msg
        return None

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)

    def request_message(self, msg_id: int, *params: float, then: str | None = None):
        """REQUEST_MESSAGE as Vehicle::requestMessage sends it; returns (ACK, the message or None)."""
        return self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id, *params, then=then)

    def command(self, command: int, *params: float, then: str | None = None):
        params = (list(params) + [0.0] * 7)[:7]
        self.conn.mav.command_long_send(*AUTOPILOT, command, 0, *params)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command)
        assert ack is not None, f"command {command} ({params[0]:g}) got no COMMAND_ACK"
        assert (ack.target_system, ack.target_component) == QGC
        answer = self.wait(then) if then and ack.result == mavlink.MAV_RESULT_ACCEPTED else None
        return ack, answer

    def download(self, mission_type: int):
        """PlanManager's download: MISSION_REQUEST_LIST, the MISSION_COUNT, each MISSION_REQUEST_INT, then
        MISSION_ACK; returns the count and the items' (lat, lon, alt)."""
        self.conn.mav.mission_request_list_send(*AUTOPILOT, mission_type)
        count = self.wait("MISSION_COUNT", lambda m: m.mission_type == mission_type)
        assert count is not None, f"MISSION_REQUEST_LIST of type {mission_type} got no MISSION_COUNT"
        items = []
        for seq in range(count.count):
            self.conn.mav.mission_request_int_send(*AUTOPILOT, seq, mission_type)
            item = self.wait("MISSION_ITEM_INT", lambda m, seq=seq: m.seq == seq)
            assert item is not None, f"MISSION_REQUEST_INT {seq} got no MISSION_ITEM_INT"
            items.append((item.x, item.y, item.z))
        self.conn.mav.mission_ack_send(*AUTOPILOT, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return count, items


@pytest.fixture
def demo(tmp_path, monkeypatch):
    """`copilot demo` whose one pilot link sends to a port the test listens on, as QGC listens on 14550."""
    port = free_udp_port()
    log = (tmp_path / "demo.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpout:127.0.0.1:{port}", "--stats-every", "0",
         "--api", "127.0.0.1:0"], stdout=log, stderr=subprocess.STDOUT, text=True)
    qgc = Qgc(port)
    for dialect in (common_v1, common_v2):  # mavutil starts on v1 and switches at the first MAVLink 2 frame
        monkeypatch.setitem(dialect.mavlink_map, MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message)
    try:
        yield qgc
    finally:
        qgc.close()
        stop(process, signal.SIGINT, 15)
        assert process.returncode == 0, (tmp_path / "demo.log").read_text()
        log.close()


def test_qgroundcontrols_connect_sequence_is_answered_as_px4_answers_it(demo):
    qgc = demo
    heartbeat = qgc.wait("HEARTBEAT", lambda m: (m.get_srcSystem(), m.get_srcComponent()) == AUTOPILOT, timeout=30)
    assert heartbeat is not None, "no HEARTBEAT from copilot demo"  # it sends first: QGC only listens
    assert heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 and heartbeat.type == mavlink.MAV_TYPE_QUADROTOR
    qgc.heartbeat()

    ack, version = qgc.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, then="AUTOPILOT_VERSION")
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and version is not None
    assert version.flight_sw_version >> 24 == 1  # PX4 v1.x: QGC's PX4 plugin
    for capability in ("MAVLINK2", "MISSION_INT", "MISSION_FENCE", "MISSION_RALLY", "PARAM_ENCODE_BYTEWISE"):
        assert version.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{capability}"), capability

    ack, protocol = qgc.request_message(MAVLINK_MSG_ID_PROTOCOL_VERSION, then="PROTOCOL_VERSION")
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and protocol is not None
    assert protocol.max_version == 200  # QGC then speaks MAVLink 2
    ack, protocol = qgc.command(mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1, then="PROTOCOL_VERSION")  # older QGC
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and protocol.max_version == 200

    # Standard modes (AVAILABLE_MODES, mode 1) and component metadata: not here, refused at once as PX4
    # refuses a message it has no stream for, so QGC falls back to its PX4 plugin's modes and metadata.
    for msg_id, params in ((435, (1,)), (397, ()), (395, ())):
        ack, _ = qgc.request_message(msg_id, *params)
        assert ack.result == mavlink.MAV_RESULT_DENIED, msg_id

    qgc.conn.mav.param_request_list_send(AUTOPILOT[0], mavlink.MAV_COMP_ID_ALL)
    first = qgc.wait("PARAM_VALUE")
    assert first is not None, "PARAM_REQUEST_LIST got no PARAM_VALUE"
    names = {first.param_index: first.param_id}
    while len(names) < first.param_count and (value := qgc.wait("PARAM_VALUE")) is not None:
        names[value.param_index] = value.param_id
    assert sorted(names) == list(range(first.param_count))  # every index: QGC re-requests none
    assert {"SYS_AUTOSTART", "MAV_SYS_ID", "COM_OF_LOSS_T"} <= set(names.values())

    # The demo arms a session on task C: its path is the mission once the co-pilot has seen the
    # vehicle's home (HOME_POSITION, every 2 s) and uploaded it; a download before that finds none.
    deadline = time.monotonic() + 5.0
    while (count := qgc.download(mavlink.MAV_MISSION_TYPE_MISSION)[0]).count == 0 and time.monotonic() < deadline:
        time.sleep(0.5)
    assert count.count > 40 and (count.target_system, count.target_component) == QGC  # task C, a waypoint a metre
    for mission_type in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        count, _ = qgc.download(mission_type)
        assert count.count == 0 and (count.target_system, count.target_component) == QGC

    assert not qgc.warnings, qgc.warnings  # initial connect complete, and clean

    # What QGC's plan view does next: clear, upload a plan (each item as the vehicle asks), download it again.
    qgc.conn.mav.mission_clear_all_send(*AUTOPILOT, mavlink.MAV_MISSION_TYPE_ALL)
    ack = qgc.wait("MISSION_ACK")
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED
    plan = [(473977420 + 90 * i, 85455940, 3.0 + i) for i in range(3)]  # 1 m apart northwards
    qgc.conn.mav.mission_count_send(*AUTOPILOT, len(plan), mavlink.MAV_MISSION_TYPE_MISSION)
    for seq, (lat, lon, alt) in enumerate(plan):
        request = qgc.wait("MISSION_REQUEST_INT", lambda m, seq=seq: m.seq == seq)
        assert request is not None and (request.target_system, request.target_component) == QGC
        qgc.conn.mav.mission_item_int_send(*AUTOPILOT, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                           mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, lat, lon, alt)
    ack = qgc.wait("MISSION_ACK")
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED
    count, items = qgc.download(mavlink.MAV_MISSION_TYPE_MISSION)
    assert count.count == len(plan) and items == plan
    assert not qgc.warnings, qgc.warnings
