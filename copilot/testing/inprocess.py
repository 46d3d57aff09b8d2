"""The co-pilot service (``copilot.service.Copilot``, optionally with the built-in simulator) in a
thread of its own with its own event loop, as ``copilot demo`` runs it, but inside the test's process."""

from __future__ import annotations

from copilot.loop_thread import LoopThread

__all__ = ["CopilotThread"]

START_S = 30.0  # s for the bundle, the MPCs and the links: a loaded CI machine's start-up
STOP_S = 10.0


class CopilotThread:
    """``with CopilotThread(config, options, builtin_vehicle, speed) as service:`` runs it; leaving the
    block cancels its loop and waits until it closed (the record written, the sockets shut).

    ``decisions`` collects every decision as the core makes it; ``port(name)`` is a link's bound
    port ("vehicle", "pilot0", ...); ``api`` the API's base URL; ``loop`` the service's event loop.
    """

    def __init__(self, config, options, builtin_vehicle: bool = False, speed: float = 1.0):
        self.args = (config, options, builtin_vehicle, speed)
        self.decisions: list = []
        self.thread = LoopThread(self._open, self._run, name="copilot-service")

    async def _open(self) -> None:
        from copilot.service import Copilot

        self.copilot = Copilot(*self.args)
        on_step = self.copilot._on_step
        self.copilot.proxy.runner.assist.on_step = lambda d, s: (self.decisions.append(d), on_step(d, s))
        await self.copilot.start()

    async def _run(self) -> None:
        await self.copilot.run()

    def __enter__(self) -> CopilotThread:
        try:
            self.thread.start(START_S)
        except TimeoutError:
            self.__exit__()
            raise
        return self

    @property
    def loop(self):
        return self.thread.loop

    @property
    def error(self) -> BaseException | None:
        """What ended the service while it ran, if anything did."""
        return self.thread.error

    def port(self, name: str) -> int:
        return self.copilot.proxy.links[name].address[1]

    @property
    def api(self) -> str:
        return self.copilot.api_url

    def __exit__(self, *exc) -> None:
        """Stop (again: a no-op)."""
        self.thread.stop(STOP_S)
