"""The pilot links' signing stream table on disk, so a restart does not reopen the replay window.

``SignatureCheck`` keeps, per stream (link id, system, component), the last timestamp it
accepted. In memory only, a restart forgets it, and a frame captured within the minute before
would pass once as a new stream's first. ``StreamFile`` keeps the table in a small JSON file:
read at start-up (``load``), written when it changed, at most once a second and once more at
a clean stop (``save``), atomically (a temporary file beside it, flushed to disk, renamed over
it) and readable by its owner only. After a crash the file lacks at most the last second of
the table, so the window a restart reopens shrinks from a minute to a second; after a clean
stop it stays shut. By default the file lives beside the pilot key: ``KEY.streams``.

A file that cannot be read back stops the start with the reason, rather than silently reopening
the window; a save that fails is logged and retried a second later, and the flight goes on.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from pathlib import Path

from copilot.mavlink.errors import SigningStateError
from copilot.mavlink.signing import SignatureCheck

__all__ = ["SAVE_EVERY", "StreamFile", "default_path"]

log = logging.getLogger(__name__)

SAVE_EVERY = 1.0  # s, the most often the file is written
_VERSION = 1
_LIMITS = (255, 255, 255, 2**48 - 1)  # link id, system, component, timestamp (48 bits)


def default_path(key_file: str | Path) -> Path:
    """Where the table of streams signed with ``key_file``'s key is kept: beside it."""
    return Path(f"{key_file}.streams")


class StreamFile:
    """``check``'s stream table in the file ``path``; ``load()`` once, then ``save(now)`` as often as liked."""

    def __init__(self, path: str | Path, check: SignatureCheck, every: float = SAVE_EVERY):
        self.path, self.check, self.every = Path(path), check, every
        self._saved_at = -math.inf

    def load(self) -> None:
        """Restore the saved table, if there is one; raises ``SigningStateError`` if it cannot be read back."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return
        except (OSError, UnicodeDecodeError) as error:
            raise SigningStateError(f"cannot read signing state file {str(self.path)!r}: {error}") from None
        try:
            data = json.loads(text)
            streams = [tuple(row) for row in data["streams"]]
            ok = data["version"] == _VERSION and type(data["timestamp"]) is int and all(
                len(row) == 4 and all(type(v) is int and 0 <= v <= top for v, top in zip(row, _LIMITS))
                for row in streams)
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            raise SigningStateError(
                f"signing state file {str(self.path)!r} is not a stream table this version wrote; move it away to "
                "start afresh (a signed frame captured in the minute before would then be accepted once)")
        self.check.restore(data["timestamp"], streams)

    def save(self, now: float, force: bool = False) -> bool:
        """Write the table if it changed and ``every`` s have passed since the last write (or ``force``)."""
        if not self.check.changed or (not force and now - self._saved_at < self.every):
            return False
        self._saved_at = now
        text = json.dumps({"version": _VERSION, **self.check.table()})
        try:
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")  # mode 0600
            try:
                with os.fdopen(fd, "w") as out:
                    out.write(text)
                    out.flush()
                    os.fsync(out.fileno())
                os.replace(tmp, self.path)
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError as error:
            self.check.changed = True  # still to be saved
            log.warning("cannot save the signing stream table to %s (%s): a restart would reopen the replay "
                        "window", self.path, error)
            return False
        return True
