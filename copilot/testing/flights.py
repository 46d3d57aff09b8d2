"""Scripted pilots through a running ``CopilotService``, each flight returned as a ``Run``.

``fly_profile`` flies a synthetic pilot as ``copilot pilot --copilot-api`` does (the same
``PilotSession`` over UDP; the co-pilot's session clock starts when the pilot's task does, or
with the co-pilot's own go where the service armed a session). ``record_flight`` puts the same
recording around a loop of your own::

    with record_flight(service) as flight:
        my_offboard_app(service.pymavlink_url)
    assert_byte_identical(flight.run)
"""

from __future__ import annotations

import asyncio
import contextlib
import time

__all__ = ["FlightFailed", "fly_profile", "record_flight"]


class FlightFailed(AssertionError):
    """The scripted pilot gave its flight up (a refused command, a failsafe, a timeout): its report says why."""


def fly_profile(service, profile: str = "novice-2", task: str = "A", seed: int = 0, input: str = "attitude",
                timeout: float | None = 300.0):
    """Fly ``profile`` (a shipped one, or one of the service's ``profiles`` file) on ``task`` through ``service``.

    ``input``: "attitude" (SET_ATTITUDE_TARGET in OFFBOARD at 50 Hz) or "manual" (QGroundControl's
    joystick: MANUAL_CONTROL in STABILIZED at 25 Hz). Raises ``FlightFailed`` if the flight fails.
    """
    from sim.pilot_endpoint import fly_session
    from sim.pilot_session import PilotSession
    from sim.profile_files import get_profile, load_profiles
    from sim.tasks import get_task

    profiles = load_profiles(service.options.profiles) if service.options.profiles else ()
    session = PilotSession(get_profile(profile, profiles), get_task(task), seed=seed, input=input)
    start = time.monotonic()
    report = asyncio.run(fly_session(session, service.pymavlink_url, timeout=timeout, copilot_api=service.api_url))
    end = time.monotonic()
    if report.error:
        raise FlightFailed(f"{report.summary()}\n(service log: {service.log if service.log.exists() else 'in process'})")
    return service.run_between(start, end, report)


class _Flight:
    run = None  # the Run, once the block has ended


@contextlib.contextmanager
def record_flight(service):
    """``with record_flight(service) as flight:`` your own loop; ``flight.run`` is its ``Run`` afterwards."""
    flight = _Flight()
    start = time.monotonic()
    yield flight
    flight.run = service.run_between(start, time.monotonic())
