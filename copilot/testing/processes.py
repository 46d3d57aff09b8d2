"""Child processes and threads a test started: stopping them, and finding the ones left running.

A process or thread a test leaves behind takes CPU from every later test (a flight beside it
misses its ticks) and hides the leak, so the plugin's fixtures and the project's own suite
fail a test that leaves one. Python's own per-interpreter helper processes are not leaks:
multiprocessing's resource tracker and forkserver sleep until the interpreter exits, by design
(``INTERPRETER_HELPERS``).
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

__all__ = ["GRACE_S", "INTERPRETER_HELPERS", "alive", "left_running", "running", "stop", "terminate"]

GRACE_S = 5.0
"""How long something noticed still running gets to end (an executor finishing its shutdown)."""
INTERPRETER_HELPERS = ("from multiprocessing.resource_tracker import main", "from multiprocessing.forkserver import main")


def stop(process: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 10.0) -> tuple:
    """Send ``sig`` and wait ``timeout`` s for the exit; returns ``communicate()``'s (stdout, stderr).

    A process still running then is killed, and the caller fails saying so.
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


def running() -> dict:
    """What of ours runs now: ``("process", pid)`` or ``("thread", Thread)`` -> a line saying what it is.

    Every child process (but the interpreter's helpers), every non-daemon thread, and the
    service's own ``copilot-*`` threads, daemon or not.
    """
    import psutil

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


def alive(key) -> bool:
    import psutil

    kind, what = key
    if kind == "thread":
        return what.is_alive()
    try:
        return psutil.Process(what).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def left_running(keys, grace_s: float = GRACE_S) -> list:
    """The ``running()`` keys still alive after at most ``grace_s``."""
    deadline = time.monotonic() + grace_s
    while any(alive(key) for key in keys) and time.monotonic() < deadline:
        time.sleep(0.1)
    return [key for key in keys if alive(key)]


def terminate(key) -> None:
    """SIGTERM a leftover process (a thread cannot be stopped from outside)."""
    import psutil

    kind, pid = key
    if kind == "process":
        try:
            psutil.Process(pid).terminate()
        except psutil.Error:
            pass
