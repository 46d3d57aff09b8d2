"""The pytest plugin of the testing kit (entry point ``pytest11``: installing skill-copilot enables it).

Fixtures:

``copilot_service``
    A started ``CopilotService``: simulator, proxy, co-pilot and API on free ports in a temporary
    folder. Its ``ServiceOptions`` come from the test's ``@pytest.mark.copilot(...)`` marker and, over
    those, an indirect parameter (``@pytest.mark.parametrize("copilot_service", [{...}], indirect=True)``).
``copilot_factory``
    ``copilot_factory(**options)`` starts one more (several per test if you like).

At teardown every service the test started is stopped, and the test fails (an error at
teardown) if one failed in flight, or if a process or thread that was not running when the
fixture began is still running ``GRACE_S`` later (``copilot.testing.processes.running``); such
processes are terminated.
"""

from __future__ import annotations

import pytest

from copilot.testing.processes import GRACE_S, left_running, running, terminate

MARKER = "copilot"


def pytest_addoption(parser):
    parser.addini("copilot_grace_s", f"seconds a process or thread left at teardown gets to end (default {GRACE_S:g})",
                  default=str(GRACE_S))


def pytest_configure(config):
    config.addinivalue_line("markers", f"{MARKER}(**options): ServiceOptions of the copilot_service fixture "
                            "(mode, task, bundle, profiles, speed, in_process, progress_db, authority, trainee)")


@pytest.fixture
def copilot_factory(tmp_path_factory, pytestconfig):
    """``copilot_factory(**options)``: a started ``CopilotService`` with ``ServiceOptions(**options)``."""
    from copilot.testing.service import CopilotService, ServiceOptions

    before = set(running())
    started = []

    def start(**options):
        service = CopilotService(tmp_path_factory.mktemp("copilot"), ServiceOptions(**options))
        started.append(service)
        return service.start()

    yield start
    problems = []
    for service in reversed(started):
        try:
            service.stop()
        except BaseException as error:  # each is stopped; every failure is reported
            problems.append(f"the service in {service.folder} failed: {error!r}")
    what = running()
    grace = float(pytestconfig.getini("copilot_grace_s"))
    for key in left_running([key for key in what if key not in before], grace):
        problems.append(f"left running: {what[key]}")
        terminate(key)
    if problems:
        pytest.fail("\n".join(problems), pytrace=False)


@pytest.fixture
def copilot_service(request, copilot_factory):
    """A started ``CopilotService``; options from ``@pytest.mark.copilot(...)`` and an indirect parameter."""
    options = {}
    for marker in reversed(list(request.node.iter_markers(MARKER))):  # the closest marker wins
        options.update(marker.kwargs)
    options.update(getattr(request, "param", None) or {})
    return copilot_factory(**options)
