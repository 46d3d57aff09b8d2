"""A testing kit for your own CI: the co-pilot service on free ports, scripted pilots, and assertions.

Installing skill-copilot (with the ``testing`` extra: pytest, psutil, pandas) gives pytest the
``copilot_service`` and ``copilot_factory`` fixtures (``copilot.testing.plugin``). The rest is
plain Python, for pytest or anything else::

    from copilot.testing import assert_assisted, fly_profile

    def test_the_copilot_helps_a_novice(copilot_service):
        run = fly_profile(copilot_service, "novice-2", task="A")
        assert_assisted(run, "hover", below=0.7)

``docs/testing-kit.md`` has a complete example, a CI workflow and the fixture reference.
"""

from copilot.testing.checks import assert_assisted, assert_byte_identical, assert_never_unsafe
from copilot.testing.client import ApiClient, ApiError
from copilot.testing.flights import FlightFailed, fly_profile, record_flight
from copilot.testing.lockstep import fly_lockstep
from copilot.testing.run import Run
from copilot.testing.service import CopilotService, ServiceOptions

__all__ = ["ApiClient", "ApiError", "CopilotService", "FlightFailed", "Run", "ServiceOptions", "assert_assisted",
           "assert_byte_identical", "assert_never_unsafe", "fly_lockstep", "fly_profile", "record_flight"]
