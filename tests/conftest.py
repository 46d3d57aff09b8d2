"""Suite-wide set-up: one torch thread, as the service runs, a throwaway progress store, and a
check that no test leaves a process or a thread running.

A test that runs torch on pytest's main thread at its default two threads (tests/test_bundle.py
classifies there) left a later in-process flight (tests/test_copilot_e2e.py, the dashboard's) with
stalls that tripped the vehicle's 0.5 s offboard failsafe at takeoff; ``copilot proxy`` sets one
thread before its first tick (``copilot.service.build_core``), and so does the suite. The setting
is per thread: a thread of a test's own that runs torch sets it there too.

Sessions the tests fly never land in the developer's own progress store: ``copilot demo`` and
``copilot proxy`` store each finished session in the default one
(``copilot.progress.store.default_url``) unless told otherwise, so every test, and every
``copilot`` process a test starts, gets a throwaway SQLite file through ``$COPILOT_PROGRESS_DB``.

Leftovers: a child process or a thread a test leaves running takes CPU from every later test (a
flight beside it misses its ticks) and hides the leak. After each test the child processes and
the threads still running (non-daemon ones, and the service's own ``copilot-*`` threads, daemon or
not) are noted with the test that left them; at the end of the session whatever of those is still
running after ``GRACE_S`` (an executor finishing its shutdown) is listed, the processes are
terminated, and the suite fails (``copilot.testing.processes``, which the testing kit's fixtures
use per test: Python's own helper processes are not leaks).

The kit's pytest plugin (``copilot.testing.plugin``) is named here too, so a source checkout whose
installed metadata lacks its ``pytest11`` entry point gets its fixtures as well.
"""

import os
import shutil
import tempfile

import pytest

from copilot.testing.processes import left_running, running, terminate

pytest_plugins = ["copilot.testing.plugin"]
_folder = tempfile.mkdtemp(prefix="copilot-tests-progress-")
_left: dict = {}  # ("process", pid) or ("thread", Thread) -> (what, the test that left it)


def pytest_configure(config):
    os.environ["COPILOT_PROGRESS_DB"] = f"sqlite:///{_folder}/progress.db"


def pytest_unconfigure(config):
    shutil.rmtree(_folder, ignore_errors=True)


def pytest_sessionstart(session):
    import torch

    torch.set_num_threads(1)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    yield
    for key, what in running().items():
        _left.setdefault(key, (what, item.nodeid))


def pytest_sessionfinish(session, exitstatus):
    leftovers = left_running(list(_left))
    if not leftovers:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    reporter.write_line(f"\nFAILED: {len(leftovers)} process(es) or thread(s) left running by tests:", red=True)
    for key in leftovers:
        what, test = _left[key]
        reporter.write_line(f"  {test}: {what}", red=True)
        terminate(key)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
