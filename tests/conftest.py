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
terminated, and the suite fails. Python's own per-interpreter helper processes are not leaks:
multiprocessing's resource tracker (started by the evaluation's process pool) sleeps until the
interpreter exits, by design, and is left alone (``INTERPRETER_HELPERS``).
"""

import os
import shutil
import tempfile
import threading
import time

import psutil
import pytest

_folder = tempfile.mkdtemp(prefix="copilot-tests-progress-")
GRACE_S = 5.0
INTERPRETER_HELPERS = ("from multiprocessing.resource_tracker import main", "from multiprocessing.forkserver import main")
_left: dict = {}  # ("process", pid) or ("thread", Thread) -> (what, the test that left it)


def pytest_configure(config):
    os.environ["COPILOT_PROGRESS_DB"] = f"sqlite:///{_folder}/progress.db"


def pytest_unconfigure(config):
    shutil.rmtree(_folder, ignore_errors=True)


def pytest_sessionstart(session):
    import torch

    torch.set_num_threads(1)


def _running() -> dict:
    found = {}
    for child in psutil.Process().children(recursive=True):
        try:
            command = " ".join(child.cmdline())
        except psutil.Error:  # it ended meanwhile
            continue
        if not any(helper in command for helper in INTERPRETER_HELPERS):
            found["process", child.pid] = f"process {child.pid}: {command[:160]}"
    for thread in threading.enumerate():
        if thread is not threading.main_thread() and (not thread.daemon or thread.name.startswith("copilot-")):
            found["thread", thread] = f"thread {thread.name!r}" + (" (daemon)" if thread.daemon else "")
    return found


def _alive(key) -> bool:
    kind, what = key
    if kind == "thread":
        return what.is_alive()
    try:
        return psutil.Process(what).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    yield
    for key, what in _running().items():
        _left.setdefault(key, (what, item.nodeid))


def pytest_sessionfinish(session, exitstatus):
    deadline = time.monotonic() + GRACE_S
    while any(_alive(key) for key in _left) and time.monotonic() < deadline:
        time.sleep(0.1)
    leftovers = [(key, what, test) for key, (what, test) in _left.items() if _alive(key)]
    if not leftovers:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    reporter.write_line(f"\nFAILED: {len(leftovers)} process(es) or thread(s) left running by tests:", red=True)
    for (kind, pid), what, test in leftovers:
        reporter.write_line(f"  {test}: {what}", red=True)
        if kind == "process":
            try:
                psutil.Process(pid).terminate()
            except psutil.Error:
                pass
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
