"""An asyncio loop in a thread of its own, for a part that must keep its own time.

``LoopThread(open, run, name)``: ``start()`` starts the thread, awaits ``open()`` on the thread's
new loop and returns its result (or, once the thread has ended, raises what it raised); then
``run()`` goes on there until ``stop()`` cancels it and waits for the thread. What ended ``run()``
other than ``stop()`` is logged and kept in ``error``. The built-in simulator runs this way
(``sim.endpoint.VehicleThread``), and so do the tests' in-process proxies and co-pilots.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Awaitable, Callable

__all__ = ["LoopThread"]

log = logging.getLogger(__name__)


class LoopThread:
    def __init__(self, open: Callable[[], Awaitable], run: Callable[[], Awaitable], name: str | None = None):
        self._open, self._run = open, run
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._opened = threading.Event()
        self.loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task | None = None
        self._opening_error: BaseException | None = None
        self._result = None
        self.error: BaseException | None = None  # what ended it, other than stop()

    def start(self, timeout: float | None = None):
        """Start the thread and wait for ``open()``: its result, or its error."""
        self._thread.start()
        if not self._opened.wait(timeout):
            raise TimeoutError(f"{self._thread.name} did not open within {timeout:g} s")
        if self._opening_error is not None:
            self._thread.join()
            raise self._opening_error
        return self._result

    def is_alive(self) -> bool:
        """Whether the thread still runs (after ``stop(timeout)``: whether it outlived the timeout)."""
        return self._thread.is_alive()

    def stop(self, timeout: float | None = None) -> None:
        """Cancel ``run()`` and wait for the thread to end; safe to call again."""
        if self.loop is not None and self._thread.is_alive():
            with contextlib.suppress(RuntimeError):  # its loop closed meanwhile: it has stopped already
                self.loop.call_soon_threadsafe(self._task.cancel)
        if self._thread.ident is not None:
            self._thread.join(timeout)

    def _main(self) -> None:
        async def main() -> None:
            self.loop, self._task = asyncio.get_running_loop(), asyncio.current_task()
            try:
                self._result = await self._open()
            except BaseException as error:
                self._opening_error = error
                raise
            finally:
                self._opened.set()
            await self._run()

        try:
            asyncio.run(main())
        except asyncio.CancelledError:
            pass
        except BaseException as error:  # raised by start(), or kept and logged if it failed while running
            if self._opening_error is None:
                self.error = error
                log.exception("%s stopped: %s", self._thread.name, error)
