"""The co-pilot's start-up options and endpoint defaults, light enough for `copilot --help` to import.

The service (copilot.service) and the proxy (copilot.proxy) pull numpy and pymavlink; the CLI
reads its defaults and help from here instead, so they are written once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["DEFAULT_API", "DEFAULT_VEHICLE", "CopilotOptions"]

DEFAULT_API = "127.0.0.1:8000"
DEFAULT_VEHICLE = "udpin:127.0.0.1:14580"
"""The proxy's vehicle link; `copilot sim --link udpout:` to the same address sends to it."""



@dataclass
class CopilotOptions:
    mode: str = "md-sc"
    """nsc, sd-sc, md-sc, md-sc-ref, md-sc-plan or fixed:ALPHA."""
    bundle: Path | None = None
    """Model bundle folder (None: the default bundle shipped in the package)."""
    authority: str = "paper"
    """Authority mapping: paper or smooth."""
    confidence: str = "gate"
    """Confidence rule of the scores: gate, weight or argmax."""
    task: str | None = None
    """Arm a session on this task at start-up (None: wait for POST /session)."""
    trainee: str = ""
    """Trainee name of that session."""
    api: str = DEFAULT_API
    """HOST:PORT of the REST API."""
    api_token: str | None = None
    """Bearer token the API requires (needed for a non-loopback address)."""
    record: Path | None = None
    """Folder for the per-tick decision record (Parquet)."""
    progress_db: str | None = None
    """Where finished sessions' summaries go: a SQLAlchemy URL or a SQLite file path (None: not stored)."""
