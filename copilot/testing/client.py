"""A small client of the co-pilot's REST API, on the standard library (a CI test needs no HTTP package)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

__all__ = ["ApiClient", "ApiError"]


class ApiError(AssertionError):
    """The API refused a request: its status and what it said (an AssertionError: a test fails on it)."""

    def __init__(self, method: str, path: str, status: int, body: str):
        super().__init__(f"{method} {path}: HTTP {status}: {body[:500]}")
        self.status, self.body = status, body


class ApiClient:
    """``GET /health``, ``GET /skills``, ``GET|POST /session``, ``PUT /mode`` of one co-pilot, as dicts."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 5.0):
        self.base_url, self.token, self.timeout = base_url.rstrip("/"), token, timeout

    def health(self) -> dict:
        """The links, fallbacks and counters."""
        return self._call("GET", "/health")

    def skills(self) -> dict:
        """The live sub-skill, scores, alpha and session."""
        return self._call("GET", "/skills")

    def session(self) -> dict:
        return self._call("GET", "/session")

    def start_session(self, task: str, trainee: str = "", start: str = "now") -> dict:
        """Arm a session on ``task``; ``start="now"`` starts its clock on the next tick, ``"at_start"`` when the
        pilot holds at the task's start (the guided start)."""
        return self._call("POST", "/session", {"task": task, "trainee": trainee, "start": start})

    def set_mode(self, mode: str) -> dict:
        """Switch the co-pilot's mode: nsc, sd-sc, md-sc, md-sc-ref, md-sc-plan or fixed:ALPHA."""
        return self._call("PUT", "/mode", {"mode": mode})

    def _call(self, method: str, path: str, body: dict | None = None) -> dict:
        headers = {"content-type": "application/json"}
        if self.token:
            headers["authorization"] = f"Bearer {self.token}"
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.base_url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as answer:
                return json.loads(answer.read() or b"null")
        except urllib.error.HTTPError as error:
            raise ApiError(method, path, error.code, error.read().decode(errors="replace")) from None
