"""Suite-wide set-up: one torch thread, as the service runs, and a throwaway progress store.

A test that runs torch on pytest's main thread at its default two threads (tests/test_bundle.py
classifies there) left a later in-process flight (tests/test_copilot_e2e.py, the dashboard's) with
stalls that tripped the vehicle's 0.5 s offboard failsafe at takeoff; ``copilot proxy`` sets one
thread before its first tick (``copilot.service.build_core``), and so does the suite.

Sessions the tests fly never land in the developer's own progress store: ``copilot demo`` and
``copilot proxy`` store each finished session in the default one
(``copilot.progress.store.default_url``) unless told otherwise, so every test, and every
``copilot`` process a test starts, gets a throwaway SQLite file through ``$COPILOT_PROGRESS_DB``.
"""

import os
import shutil
import tempfile

_folder = tempfile.mkdtemp(prefix="copilot-tests-progress-")


def pytest_configure(config):
    os.environ["COPILOT_PROGRESS_DB"] = f"sqlite:///{_folder}/progress.db"


def pytest_unconfigure(config):
    shutil.rmtree(_folder, ignore_errors=True)


def pytest_sessionstart(session):
    import torch

    torch.set_num_threads(1)
