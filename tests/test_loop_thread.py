"""``LoopThread``: an asyncio loop in a thread of its own, opened, run, stopped, and what it says when either fails."""

import asyncio
import logging
import threading

import pytest

from copilot.loop_thread import LoopThread


def test_start_returns_what_open_returned_on_the_thread_and_stop_cancels_run_and_waits():
    seen, cancelled = {}, threading.Event()

    async def opened():
        seen["open"] = threading.current_thread()
        return "links"

    async def run():
        seen["run"] = threading.current_thread()
        try:
            await asyncio.Event().wait()
        finally:
            cancelled.set()

    thread = LoopThread(opened, run, name="copilot-test")
    assert thread.start(5) == "links"
    assert seen["open"].name == "copilot-test" and seen["open"] is not threading.current_thread()
    thread.stop(5)
    thread.stop(5)  # again: nothing to do
    assert cancelled.is_set() and not seen["run"].is_alive() and thread.error is None


def test_an_error_in_open_is_raised_by_start_and_one_in_run_is_kept_and_logged(caplog):
    async def refuse():
        raise OSError("address in use")

    async def forever():
        await asyncio.Event().wait()

    with pytest.raises(OSError, match="address in use"):
        LoopThread(refuse, forever).start(5)

    async def crash():
        raise RuntimeError("the link broke")

    async def nothing():
        return None

    thread = LoopThread(nothing, crash, name="copilot-test")
    with caplog.at_level(logging.ERROR, logger="copilot.loop_thread"):
        thread.start(5)
        thread.stop(5)
    assert isinstance(thread.error, RuntimeError) and "copilot-test stopped: the link broke" in caplog.text
