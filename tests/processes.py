"""Stopping a test's child process so that none outlives its test, whatever the test's outcome."""

import signal
import subprocess


def stop(process: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 10.0) -> tuple:
    """Send ``sig`` and wait ``timeout`` s for the exit; returns ``communicate()``'s (stdout, stderr).

    A process still running then is killed, and the test fails saying so (a process left behind
    would take CPU from every later test: ``tests/conftest.py`` fails the suite for one).
    """
    if process.poll() is None:
        process.send_signal(sig)
    try:
        return process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
        raise AssertionError(f"{' '.join(map(str, process.args[:4]))} ... did not stop within {timeout:g} s of "
                             f"signal {sig}: killed\n{(err or '')[-2000:]}") from None
