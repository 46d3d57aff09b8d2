"""The co-pilot service (``copilot.service.Copilot``, optionally with the built-in simulator) in a
thread of its own with its own event loop, as ``copilot demo`` runs it, but inside the test's process."""

from __future__ import annotations

import asyncio
import threading

__all__ = ["CopilotThread"]

START_S = 30.0  # s for the bundle, the MPCs and the links: a loaded CI machine's start-up


class CopilotThread:
    """``with CopilotThread(config, options, builtin_vehicle, speed) as service:`` runs it; leaving the
    block cancels its loop and waits until it closed (the record written, the sockets shut).

    ``decisions`` collects every decision as the core makes it; ``port(name)`` is a link's bound
    port ("vehicle", "pilot0", ...); ``api`` the API's base URL.
    """

    def __init__(self, config, options, builtin_vehicle: bool = False, speed: float = 1.0):
        self.args = (config, options, builtin_vehicle, speed)
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._main, name="copilot-service", daemon=True)
        self.decisions: list = []
        self.error: BaseException | None = None

    def __enter__(self) -> "CopilotThread":
        self.thread.start()
        if not self.ready.wait(START_S):
            self.__exit__()
            raise RuntimeError(f"the co-pilot service did not start within {START_S:g} s")
        if self.error:
            raise self.error
        return self

    def _main(self) -> None:
        from copilot.service import Copilot

        async def run():
            self.loop = asyncio.get_running_loop()
            self.copilot = Copilot(*self.args)
            on_step = self.copilot._on_step
            self.copilot.proxy.runner.assist.on_step = lambda d, s: (self.decisions.append(d), on_step(d, s))
            await self.copilot.start()
            self.task = asyncio.current_task()
            self.ready.set()
            await self.copilot.run()

        try:
            asyncio.run(run())
        except asyncio.CancelledError:
            pass
        except BaseException as exc:  # surfaced by __enter__ (start-up) or __exit__ (in flight)
            self.error = exc
            self.ready.set()

    def port(self, name: str) -> int:
        return self.copilot.proxy.links[name].address[1]

    @property
    def api(self) -> str:
        return self.copilot.api_url

    def __exit__(self, *exc) -> None:
        """Stop (again: a no-op)."""
        if self.thread.is_alive() and getattr(self, "task", None) is not None:
            self.loop.call_soon_threadsafe(self.task.cancel)
        if self.thread.ident is not None:
            self.thread.join(10)
