"""Headless Chromium for the page tests, launched as a user's desktop browser runs.

Chromium raises the priority of its browser and GPU threads (nice -8) where it may, and as root
it may: run so, its software WebGL outranked the co-pilot's event loop and the pilot on a busy
2-core machine, and starved them past the vehicle's 0.5 s offboard failsafe. A user's browser
cannot do that (an unprivileged process cannot lower its nice value), so the tests launch it
without ``CAP_SYS_NICE`` (``setpriv``), at the same priority as everything else.
"""

import os
import shutil

import pytest

CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium on PATH: install Debian's (`apt-get install chromium`; make test does, as root)")


def launch(playwright, tmp_dir):
    """Playwright's Chromium at ``CHROMIUM``, unable to raise its own priority; ``tmp_dir`` holds its launcher."""
    executable = CHROMIUM
    setpriv = shutil.which("setpriv")
    if os.geteuid() == 0 and setpriv is not None:
        executable = tmp_dir / "chromium"
        executable.write_text(
            f'#!/bin/sh\nexec {setpriv} --inh-caps=-sys_nice --bounding-set=-sys_nice -- {CHROMIUM} "$@"\n')
        executable.chmod(0o755)
    return playwright.chromium.launch(executable_path=str(executable), args=["--no-sandbox"])
