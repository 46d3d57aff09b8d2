"""``copilot pilot --input manual``: the same pilot through QGroundControl's joystick, against the real vehicle."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_pilots import _transfer

from copilot.mavlink.sticks import PARAM_NAMES, StickParams, Sticks, decode_stabilized, sticks_from_axes
from copilot.vehicle_defaults import MAX_THRUST
from sim.joystick import joystick_axes, qgc_axes
from sim.pilot_session import Phase, PilotSession
from sim.profile_files import get_profile
from sim.tasks import get_task
from sim.vehicle import FlightMode, Vehicle


def test_qgroundcontrol_truncates_its_axes_toward_zero():
    assert qgc_axes(Sticks(roll=0.9999, pitch=-0.0019, yaw=0.5, throttle=-1.0)) == (-1, 999, 0, 500)
    assert qgc_axes(Sticks(throttle=1.0)) == (0, 0, 1000, 0)


def test_joystick_axes_ask_for_the_command_to_the_wires_resolution():
    params, max_thrust = StickParams(thr_hover=0.4), MAX_THRUST
    u = np.array([0.2, -0.1, 0.5, 13.0])
    axes = joystick_axes(u, params, max_thrust)
    flown = decode_stabilized(sticks_from_axes(*axes), params)
    np.testing.assert_allclose([*flown[:3], flown[3] * max_thrust], u, atol=0.05)
    assert joystick_axes([2.0, 0, 0, 99.0], params, max_thrust)[1:3] == (1000, 1000)  # clamped to the sticks


class Recording(Vehicle):
    """The real vehicle, keeping what the pilot sent it (message, vehicle time)."""

    def __init__(self):
        super().__init__()
        self.heard = []

    def receive(self, data, now, link=None):
        self.heard.extend((msg, now) for msg in mavlink.MAVLink(None).parse_buffer(data) or ())
        return super().receive(data, now, link)


@pytest.mark.parametrize("profile", ["expert-1", "novice-2"])
def test_a_manual_pilot_flies_the_task_like_the_same_attitude_pilot(profile):
    task = get_task("A")
    reports = {}
    for pilot_input in ("attitude", "manual"):
        vehicle = Recording()
        session = PilotSession(get_profile(profile), task, seed=1, input=pilot_input)
        _transfer(session, vehicle, until=120.0)
        assert session.phase is Phase.DONE, session.report.error
        reports[pilot_input] = session.report
    assert reports["manual"].ticks == len(task)
    assert abs(reports["manual"].rmse / reports["attitude"].rmse - 1) < 0.25, (reports["manual"].rmse,
                                                                              reports["attitude"].rmse)
    kinds = [msg.get_type() for msg, _ in vehicle.heard]
    assert "SET_ATTITUDE_TARGET" not in kinds
    asked = {msg.param_id for msg, _ in vehicle.heard if msg.get_type() == "PARAM_REQUEST_READ"}
    assert asked == set(PARAM_NAMES)
    (mode,) = {(m.param1, m.param2) for m, _ in vehicle.heard if m.get_type() == "COMMAND_LONG" and m.command == 176}
    assert mode == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, FlightMode.STABILIZED.value[0])
    sticks = [(m, t) for m, t in vehicle.heard if m.get_type() == "MANUAL_CONTROL"]
    gaps = np.diff([t for _, t in sticks])
    assert np.median(gaps) == pytest.approx(0.04) and gaps.max() <= 0.041  # QGroundControl's 25 Hz
    assert all(-1000 <= m.x <= 1000 and -1000 <= m.y <= 1000 and 0 <= m.z <= 1000 and -1000 <= m.r <= 1000
               and m.target == 1 for m, _ in sticks)
