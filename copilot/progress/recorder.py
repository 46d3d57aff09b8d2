"""The progress store in the service: the tracker on every decision, the database on a worker thread.

``on_decision`` runs on the proxy's loop once a tick and costs what the tracker costs (a few
additions); a finished session's summary goes to one worker thread, which writes it, so a slow
or unreachable database never holds a tick. A failed write is logged and counted (``counts``,
``GET /health``, ``/metrics``), and the flight goes on. The API's reads run on the same thread
(``call``), so they see every earlier write and never block the loop either.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor

from sqlalchemy.exc import SQLAlchemyError

from copilot.progress.store import ProgressStore, ProgressStoreError
from copilot.progress.summary import SessionSummary
from copilot.progress.tracker import SessionTracker

__all__ = ["ProgressRecorder"]

log = logging.getLogger(__name__)


class ProgressRecorder:
    def __init__(self, store: ProgressStore, tracker: SessionTracker):
        self.store, self.tracker = store, tracker
        self.counts: Counter[str] = Counter()  # "stored", "failed"
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="progress-store")

    def on_decision(self, decision, session) -> None:
        """Every decision, with the session current after it (``core.sessions.current``)."""
        summary = self.tracker.observe(decision, session)
        if summary is not None:
            self._write(summary)

    def on_session_end(self, session) -> None:
        """A session that ended between ticks (the pilot went silent)."""
        summary = self.tracker.ended(session)
        if summary is not None:
            self._write(summary)

    async def call(self, method, *args):
        """``method(*args)`` of the store on its worker thread; its database errors as ProgressStoreError."""
        try:
            return await asyncio.get_running_loop().run_in_executor(self._worker, method, *args)
        except SQLAlchemyError as error:
            reason = getattr(error, "orig", None) or error
            raise ProgressStoreError(f"progress store {self.store.shown} failed: {reason}") from None

    def health(self) -> dict:
        return {"store": self.store.shown, "revision": self.store.revision, "stored": self.counts["stored"],
                "failed": self.counts["failed"]}

    def close(self) -> None:
        """Store the session still running, wait for the writes, close the database."""
        summary = self.tracker.close()
        if summary is not None:
            self._write(summary)
        self._worker.shutdown(wait=True)
        self.store.close()

    def _write(self, summary: SessionSummary) -> None:
        self._worker.submit(self.store.add, summary).add_done_callback(
            lambda future: self._written(future, summary))

    def _written(self, future: Future, summary: SessionSummary) -> None:
        error = future.exception()
        if error is not None:
            self.counts["failed"] += 1
            log.error("could not store the session of %r on task %s in %s: %s", summary.trainee, summary.task,
                      self.store.shown, error)
        else:
            self.counts["stored"] += 1
            log.info("stored session %d: %r on task %s, %.1f s (%s)", future.result(), summary.trainee, summary.task,
                     summary.duration_s, summary.end_reason)
