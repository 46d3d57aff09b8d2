"""Our offboard app with the skill-copilot co-pilot in front of the vehicle, and a novice it must help.

Run: `pytest -n 2` (two workers side by side: every port and folder is the test's own).
"""

import pytest

import offboard_app
from copilot.testing import assert_assisted, assert_byte_identical, assert_never_unsafe, fly_lockstep, record_flight


@pytest.mark.copilot(mode="md-sc", speed=2.0)
@pytest.mark.parametrize("copilot_service", [{"in_process": True}, {"in_process": False}], indirect=True,
                         ids=["in-process", "copilot-demo"])  # the service in this process, or the command
def test_our_app_flies_through_the_copilot_untouched(copilot_service):
    with record_flight(copilot_service) as flight:
        height = offboard_app.fly(copilot_service.pymavlink_url)
    assert height > 1.0, f"climbed to {height:.2f} m only"
    assert copilot_service.client.health()["guard"] == {"pilot": {}, "assist": {}}  # the guard refused nothing
    assert_never_unsafe(flight.run)  # nothing reached the vehicle that the command guard would refuse
    assert_byte_identical(flight.run)  # no session: the co-pilot leaves every frame as the app sent it


def test_a_novice_is_assisted_in_the_hover():
    # vehicle, proxy, co-pilot and pilot on one clock, deterministic: the take-off and 18 s of task A
    run = fly_lockstep("novice-2", task="A", seed=0, seconds=30)
    assert_assisted(run, "hover", below=0.7)
    assert_never_unsafe(run)
    assert_byte_identical(run)  # where alpha was 1, the novice's own frames reached the vehicle
