"""Suite-wide set-up: sessions the tests fly never land in the developer's own progress store.

``copilot demo`` and ``copilot proxy`` store each finished session in the default progress store
(``copilot.progress.store.default_url``) unless told otherwise; every test, and every ``copilot``
process a test starts, gets a throwaway SQLite file instead through ``$COPILOT_PROGRESS_DB``.
"""

import os
import shutil
import tempfile

_folder = tempfile.mkdtemp(prefix="copilot-tests-progress-")


def pytest_configure(config):
    os.environ["COPILOT_PROGRESS_DB"] = f"sqlite:///{_folder}/progress.db"


def pytest_unconfigure(config):
    shutil.rmtree(_folder, ignore_errors=True)
