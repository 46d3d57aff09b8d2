"""The co-pilot's REST API: live skills, the session, the mode, health and metrics.

``CopilotState`` is what the API reads and changes, a plain object over the decision core and
the proxy's core, tested without sockets. The API does not share the co-pilot's time:
``ApiServer`` runs uvicorn in a thread of its own with its own event loop, so a request is parsed,
validated and answered there, never between two of the proxy's callbacks. The co-pilot calls
``CopilotState.tick()`` on its own loop once a tick; that applies the changes the API queued
(``change``: PUT /mode, POST, PUT and DELETE /session) and publishes a fresh ``snapshot()``, the one
place that builds what the API reads (``read``). A handler reads the latest snapshot, a whole
object swapped in at once, so it needs no lock; a change waits for the tick that applies it and
answers its result. The tick only copies what /metrics shows (the health it builds anyway, and a
few counters); the Prometheus text is rendered from that copy when it is read, on the API's
thread, so no tick pays for text nobody asked for and no read sees a half-updated counter. The
per-peer rows (up to ``copilot.peers.MAX_PEERS`` a link under a flood of spoofed sources) are
copied at most every ``PEER_ROWS_S``; everything else in a snapshot is of its tick.

Bad requests get a 4xx with a reason and never touch the flight: a body is a pydantic model
(unknown fields, wrong types and values outside the schema: 422), over ``MAX_BODY`` bytes it is
refused unread (413), and what the core still refuses is a 400.

    GET  /skills            sub-skill, confidence, scores, alpha, assistance, session, vehicle, t
    GET  /session           the session (or null); POST|PUT {"task", "trainee", "start"} arms one; DELETE ends it
    POST /session/start     the instructor's "go": the armed session's task starts now (409 if none waits)
    GET  /mode              the mode; PUT {"mode": "sd-sc"} changes it
    GET  /health            the vehicle (autopilot, limits, what it did not publish, why it passes through),
                            links (receive buffers, per-peer counters), telemetry age and refused (non-finite)
                            telemetry, fallbacks, guard drops/repairs and signing drops by reason, bundle id
                            and metrics, loop stalls, the vehicle parameters the co-pilot still lacks to read
                            sticks, the task-path upload
    GET  /metrics           Prometheus text: ticks, fallbacks, guard, signing drops, decision latency, loop
                            stalls, frames per link, per-peer traffic, peer evictions and refused TCP clients
    WS   /stream            /skills at 20 Hz
    GET  /tasks/{task}/path the path a session of the task follows, one point per tick (the /fly page draws it)
    GET  /trainees          trainees with stored sessions (``--progress-db``)
    GET  /trainees/{id}/progress   a trainee's sessions: per-sub-skill score, time, assistance, tracking error
    GET  /progress          the trainees' progress page (``copilot.dashboard``)
    GET  /docs              the OpenAPI schema in Swagger UI, served from the package (``copilot.api_docs``)
    GET  /                  the instructor dashboard (``copilot.dashboard``)
    GET  /fly               the trainee's chase view (``copilot.dashboard``)

A listener on a non-loopback address needs a Bearer token (``--api-token``, at least 16
characters); with one, every route asks for it, ``/health``, ``/docs`` and ``/stream`` included
(``copilot.api_security``), but the dashboard's pages, which carry no data (``copilot.dashboard.is_public``).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import ipaddress
import json
import math
import queue
import threading
import time
from bisect import bisect_left
from concurrent.futures import Future
from functools import partial
from typing import Literal

import numpy as np
from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from copilot.api_docs import add_docs
from copilot.api_models import (MAX_BODY, MAX_MESSAGE, NO_TASK, NO_TRAINEE, NOTHING_TO_START, REFUSALS, ModeReply,
                                ModeRequest, ProgressReply, SessionReply, SessionRequest, SkillsReply, TaskPathReply,
                                TraineesReply)
from copilot.api_security import BearerAuth, BodyLimit, check_api_token, cut_stalled_writers, document_bearer
from copilot.conventions import DT, SUBSKILLS, TASKS
from copilot.dashboard import add_pages, is_public
from copilot.loop_monitor import loop_metrics
from copilot.mavlink.guard import REPAIRS
from copilot.peers import link_limits, peer_stats
from copilot.skills.decision import ALL_MODES, DecisionCore

__all__ = ["ApiError", "ApiServer", "CopilotState", "LatencyHistogram", "make_app", "parse_api_address"]

STREAM_HZ = 20.0
CHANGE_TIMEOUT_S = 2.0  # a change not applied by then: the co-pilot's loop is not ticking
MAX_ID = 2**31 - 1  # the store's ids are SQL INTEGERs: a larger one names nobody
PEER_ROWS_S = 0.2  # s: how old the snapshot's per-peer rows may be (a copy of each peer, every 10th tick)


class ApiError(Exception):
    """A request the co-pilot refuses; ``status`` is the HTTP status to answer with."""

    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


class LatencyHistogram:
    """Cumulative Prometheus histogram of durations, s."""

    BUCKETS = (0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.02, 0.05)

    def __init__(self):
        self.counts = [0] * (len(self.BUCKETS) + 1)
        self.total = 0.0

    def observe(self, seconds: float) -> None:
        self.counts[bisect_left(self.BUCKETS, seconds)] += 1
        self.total += seconds

    def copy(self) -> LatencyHistogram:
        kept = LatencyHistogram()
        kept.counts, kept.total = list(self.counts), self.total
        return kept

    def prometheus(self, name: str) -> list[str]:
        lines, running = [f"# TYPE {name} histogram"], 0
        for bound, count in zip((*self.BUCKETS, math.inf), self.counts):
            running += count
            le = "+Inf" if bound == math.inf else f"{bound:g}"
            lines.append(f'{name}_bucket{{le="{le}"}} {running}')
        return [*lines, f"{name}_sum {self.total:.6f}", f"{name}_count {running}"]


NOTES = {  # what /skills says of the assistance, by session state
    None: "no session: scoring only, no assistance (POST /session arms one)",
    "armed": "session armed: no assistance until the vehicle flies in OFFBOARD",
    "guiding": "session guiding: the co-pilot holds the task's start; the countdown begins once held there",
    "countdown": "session counting down: the task starts at 0 s (hold at the task's start)",
    "active": None,
    "ended": "session ended: scoring only, no assistance",
}


def bundle_id(manifest: dict | None) -> str | None:
    """A short content id of a bundle: the first 12 hex digits of its manifest's sha256."""
    if manifest is None:
        return None
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()[:12]


def metrics_text(health: dict, figures: dict) -> str:
    """The Prometheus text of a ``CopilotState.health()`` and its ``_metric_figures()``."""
    lines = ["# TYPE copilot_decisions_total counter",
             f"copilot_decisions_total {health['decision_counts'].get('ticks', 0)}"]
    lines.append("# TYPE copilot_decision_events_total counter")
    lines += [f'copilot_decision_events_total{{event="{k}"}} {v}' for k, v in sorted(health["decision_counts"].items())
              if k != "ticks"]
    lines += figures["latency"].prometheus("copilot_decision_latency_seconds")
    lines += ["# TYPE copilot_alpha gauge", f"copilot_alpha {figures['alpha']}"]
    if figures["ticks"] is not None:  # with a proxy
        lines.append("# TYPE copilot_ticks_total counter")
        lines += [f'copilot_ticks_total{{trigger="{k}"}} {v}' for k, v in sorted(figures["ticks"].items())]
        lines.append("# TYPE copilot_fallbacks_total counter")
        lines += [f'copilot_fallbacks_total{{reason="{k}"}} {v}' for k, v in sorted(health["fallbacks"].items())]
        lines.append("# TYPE copilot_guard_total counter")  # commands the guard dropped or repaired
        lines += [f'copilot_guard_total{{source="{source}",action="{"repaired" if k in REPAIRS else "dropped"}",reason="{k}"}} {v}'
                  for source, counts in health["guard"].items() for k, v in sorted(counts.items())]
        lines.append("# TYPE copilot_signing_drops_total counter")
        lines += [f'copilot_signing_drops_total{{reason="{k}"}} {v}' for k, v in sorted(health["signing"]["drops"].items())]
        lines.append("# TYPE copilot_frames_total counter")
        for name, c in health["links"].items():
            lines.append(f'copilot_frames_total{{link="{name}",direction="in"}} {c["frames_in"]}')
            lines.append(f'copilot_frames_total{{link="{name}",direction="out"}} {c["frames_out"]}')
        lines += _peer_metrics({name: health["links"][name] for name in figures["links"]})
    if health["progress"] is not None:
        lines.append("# TYPE copilot_progress_writes_total counter")
        lines += [f'copilot_progress_writes_total{{result="{k}"}} {health["progress"][k]}' for k in ("stored", "failed")]
    if health["loop"] is not None:
        lines += loop_metrics(health["loop"])
    return "\n".join(lines) + "\n"


def _peer_metrics(links: dict) -> list[str]:
    """Receive buffers per UDP link, evictions and refused connections per link; traffic, drops and rate per peer."""
    lines = ["# TYPE copilot_receive_buffer_bytes gauge"]
    lines += [f'copilot_receive_buffer_bytes{{link="{name}"}} {link["receive_buffer"]}'
              for name, link in links.items() if link["receive_buffer"] is not None]
    series = {"datagrams": ("copilot_peer_datagrams_total", "counter"),
              "bytes": ("copilot_peer_bytes_total", "counter"),
              "dropped": ("copilot_peer_dropped_datagrams_total", "counter"),  # over the flood budget
              "throttled": ("copilot_peer_throttled_reads_total", "counter"),  # a TCP peer over it
              "empty": ("copilot_peer_empty_datagrams_total", "counter"),
              "rate": ("copilot_peer_datagrams_per_second", "gauge")}
    for key, name in (("peers_evicted", "copilot_peer_evictions_total"),
                      ("refused_connections", "copilot_refused_connections_total")):
        lines.append(f"# TYPE {name} counter")
        lines += [f'{name}{{link="{link_name}"}} {link[key]}' for link_name, link in links.items()]
    for key, (name, kind) in series.items():
        lines.append(f"# TYPE {name} {kind}")
        lines += [f'{name}{{link="{link_name}",peer="{peer}"}} {stats[key]}'
                  for link_name, link in links.items() for peer, stats in link["peers"].items()]
    return lines


class CopilotState:
    """The API's view of one co-pilot: ``core`` (decision core), ``proxy`` (its ``Proxy``, optional)."""

    def __init__(self, core: DecisionCore, proxy=None, latency: LatencyHistogram | None = None,
                 clock=time.monotonic):
        self.core, self.proxy, self.clock = core, proxy, clock
        self.latency = latency or LatencyHistogram()
        self.progress = None  # the service's ProgressRecorder, where sessions are stored
        self.loop_monitor = None  # the service's LoopMonitor, the co-pilot loop's stalls
        self.latest: dict | None = None  # the snapshot the API reads; replaced whole, never changed
        self._changes: queue.SimpleQueue = queue.SimpleQueue()
        self.mission = None  # the service's TaskMission: the task's path on the vehicle
        manifest = None if core.bundle is None else core.bundle.manifest
        self.bundle = {"id": bundle_id(manifest), "metrics": None if manifest is None else manifest.get("metrics")}
        self._paths = {task: path_json(task, reference) for task, reference in core.references.items()}
        self._peers, self._peers_at = {}, -math.inf  # the snapshots' per-peer rows, and when they were copied

    # -- the co-pilot's side: once a tick, on its loop -----------------------------------------
    def snapshot(self) -> dict:
        """What the API reads, by name: the one place it is built (a new read adds a key here).
        ``metrics`` is a call that renders the text from figures copied now (``read`` calls it)."""
        now = self.clock()
        if now - self._peers_at >= PEER_ROWS_S:
            self._peers, self._peers_at = peer_stats(getattr(self.proxy, "links", {}), now), now
        health = self.health(self._peers)
        return {"skills": self.skills(), "session": self.session(), "mode": self.mode(), "health": health,
                "metrics": partial(metrics_text, health, self._metric_figures())}

    def tick(self) -> None:
        """Apply the queued changes, publish a fresh snapshot, then answer the changes (so a read
        after a change's reply sees it)."""
        answered = []
        while True:
            try:
                change, future = self._changes.get_nowait()
            except queue.Empty:
                break
            if future.set_running_or_notify_cancel():
                try:
                    answered.append((future, change(), None))
                except Exception as error:  # an ApiError, or a bug: the request's answer, not the tick's
                    answered.append((future, None, error))
        self.latest = self.snapshot()
        for future, result, error in answered:
            if error is None:
                future.set_result(result)
            else:
                future.set_exception(error)

    # -- the API's side: any thread ---------------------------------------------------------
    def read(self, name: str):
        """``name`` of the latest snapshot; 503 before the co-pilot's first tick."""
        latest = self.latest
        if latest is None:
            raise ApiError(503, "the co-pilot has not ticked yet")
        value = latest[name]
        return value() if callable(value) else value

    async def change(self, method, *args):
        """``method(*args)`` applied on the co-pilot's loop at its next tick; its result (or its ApiError)."""
        future: Future = Future()
        self._changes.put((partial(method, *args), future))
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), CHANGE_TIMEOUT_S)
        except TimeoutError:
            raise ApiError(503, f"the co-pilot did not apply the change within {CHANGE_TIMEOUT_S:g} s "
                                "(its loop is not ticking)") from None

    # -- reads, built on the co-pilot's loop ----------------------------------------------------
    def skills(self) -> dict:
        d, session = self.core.last, self.core.sessions.current
        scores = (None,) * len(SUBSKILLS) if d is None else d.scores
        note = NOTES[None if session is None else session.state]
        off = None if self.proxy is None else self.proxy.core.model.passthrough
        if off is not None:  # the co-pilot cannot read this vehicle: it passes everything through
            note = f"no assistance: {off}"
        elif self.core.mode == "nsc":
            note = "mode nsc: no assistance"
        elif session is not None and session.state == "ended":
            note += f" ({session.end_reason})"
        return {
            "t": None if d is None else d.t,
            "subskill": None if d is None else d.subskill,
            "confidence": None if d is None else d.confidence,
            "mode": self.core.mode,
            "alpha": 1.0 if d is None else d.alpha,
            "assistance": 0.0 if d is None else d.assistance,
            "score": None if d is None else d.score,
            "scores": dict(zip(SUBSKILLS, scores)),
            "session": None if session is None else session.as_dict(),
            "fallback": None if d is None else d.fallback,
            "mpc_status": None if d is None else d.mpc_status,
            "input": None if d is None else d.input,
            "vehicle_mode": None if d is None else d.vehicle_mode,
            "note": note,
            "vehicle": self.vehicle(),
        }

    def vehicle(self) -> dict | None:
        """The latest telemetry, from where the vehicle last armed; None without a proxy or before it is known.

        Read from the proxy's state estimate, not the last decision: the core steps only while a
        pilot command is fresh, and the trainee's page shows the vehicle before anyone flies it.
        """
        x = None if self.proxy is None else self.proxy.core.state.x
        if x is None:
            return None
        x = self.core.sessions.relative(x)
        return {"position": _rounded(x[0:3], 3), "velocity": _rounded(x[3:6], 3), "attitude": _rounded(x[6:9], 4)}

    def task_path(self, task: str) -> bytes:
        """The JSON of ``TaskPathReply`` for ``task``; 404 for a task the bundle lacks."""
        if task not in self._paths:
            raise ApiError(404, f"no task {task!r} in this co-pilot's bundle"
                                f" (it has {', '.join(sorted(self._paths)) or 'none'})")
        return self._paths[task]

    def session(self) -> dict | None:
        session = self.core.sessions.current
        return None if session is None else session.as_dict()

    def mode(self) -> dict:
        return {"mode": self.core.mode, "modes": list(ALL_MODES)}

    def health(self, peers: dict | None = None) -> dict:
        """The /health of now; ``peers``: per-peer rows copied earlier (None: copied now)."""
        now = self.clock()
        links, fallbacks, guard, age, signing, telemetry, sticks, vehicle = {}, {}, {}, None, None, None, None, None
        if self.proxy is not None:
            core = self.proxy.core
            links_by_name = getattr(self.proxy, "links", {})  # UDP links keep per-peer counters
            peers = peer_stats(links_by_name, now) if peers is None else peers
            for name, c in core.counters.items():
                links[name] = {"url": self.proxy.urls.get(name), "frames_in": c.frames_in, "frames_out": c.frames_out,
                               "parse_errors": c.parse_errors, "drops": c.drops,
                               "receive_buffer": getattr(links_by_name.get(name), "receive_buffer", None),
                               "peers": peers.get(name, {}), **link_limits(links_by_name.get(name))}
            fallbacks = dict(core.fallback_counts)
            if core.sticks is not None:  # what the co-pilot still lacks to read sticks, and why it passes them
                sticks = {"missing_params": core.missing_stick_params(), "passthrough": core.model.stick_passthrough}
            guard = {source: dict(counts) for source, counts in core.guard_counts.items()}
            vehicle = core.model.health()  # the autopilot, what it published, what passes through and why
            age = core.state.age(now)
            telemetry = {"refused": dict(core.state.refused), "refusing": core.state.refusing}
            check = core.signature_check
            signing = {"pilot_key": check is not None, "required": check is not None and check.require,
                       "drops": dict(core.signing_drops)}
        stale = age is None or age > self.core.config.stale_after_s
        return {
            "status": "non_finite_telemetry" if telemetry and telemetry["refusing"] else "no_telemetry" if stale else "ok",
            "links": links,
            "telemetry_age_s": None if age is None or math.isinf(age) else age,
            "telemetry": telemetry,
            "fallbacks": fallbacks,
            "guard": guard,
            "signing": signing,
            "sticks": sticks,
            "vehicle": vehicle,
            "decision_counts": dict(self.core.counts),
            "bundle": self.bundle,
            "mode": self.core.mode,
            "progress": None if self.progress is None else self.progress.health(),
            "loop": None if self.loop_monitor is None else self.loop_monitor.health(),
            "mission": None if self.mission is None else self.mission.health(),
        }

    def metrics(self) -> str:
        """The Prometheus text of now (the API reads the tick's, ``snapshot``)."""
        return metrics_text(self.health(), self._metric_figures())

    def _metric_figures(self) -> dict:
        """What /metrics shows beyond ``health``, copied: the text is rendered from it later, on any thread."""
        d = self.core.last
        figures = {"latency": self.latency.copy(), "alpha": 1.0 if d is None else d.alpha, "ticks": None,
                   "links": ()}
        if self.proxy is not None:
            figures["ticks"] = dict(self.proxy.core.ticks)
            figures["links"] = tuple(getattr(self.proxy, "links", {}))  # the open links, in their order
        return figures

    async def trainees(self) -> dict:
        """Trainees with stored sessions; none where this co-pilot stores no sessions."""
        return {"trainees": [] if self.progress is None else await self._read("trainees")}

    async def trainee_progress(self, trainee_id: str) -> dict:
        """A trainee's sessions; 404 for an id that is not a positive integer or names no trainee."""
        if not trainee_id.isascii() or not trainee_id.isdigit() or int(trainee_id) < 1:
            raise ApiError(404, f"no trainee {trainee_id!r}: a trainee id is a positive integer (GET /trainees)")
        number = int(trainee_id)
        found = None
        if self.progress is not None and number <= MAX_ID:
            found = await self._read("progress", number)
        if found is None:
            why = "this co-pilot stores no sessions: --progress-db" if self.progress is None else "GET /trainees"
            raise ApiError(404, f"no trainee with id {number} ({why})")
        return found

    async def _read(self, method: str, *args):
        """A read of the progress store on its worker thread; 503 if the database fails."""
        from copilot.progress.store import ProgressStoreError

        try:
            return await self.progress.call(getattr(self.progress.store, method), *args)
        except ProgressStoreError as error:  # a database down answers 503, the flight goes on
            raise ApiError(503, str(error)) from None

    # -- changes, applied on the co-pilot's loop (``change``) -----------------------------------
    def start_session(self, task: str, trainee: str = "", start: str = "at_start") -> dict:
        """Arm a session; ``start="now"`` starts its clock on the next tick (an instructor's "go")."""
        try:
            return self.core.start_session(task, trainee, immediate=start == "now").as_dict()
        except (ValueError, KeyError) as error:
            raise ApiError(400, str(error)) from None

    def go(self) -> dict:
        """Start the armed session's task now (the dashboard's go button)."""
        try:
            return self.core.go().as_dict()
        except ValueError as error:
            raise ApiError(409, str(error)) from None

    def stop_session(self) -> dict | None:
        ended = self.session()
        self.core.stop_session()
        return ended

    def set_mode(self, mode: str) -> dict:
        try:
            self.core.set_mode(mode)
        except ValueError as error:
            raise ApiError(400, str(error)) from None
        return self.mode()


def make_app(state: CopilotState, token: str | None = None):
    """The FastAPI app over ``state``; with ``token`` every route needs ``Authorization: Bearer <token>``."""
    check_api_token(token)
    responses = {} if token is None else {401: {"description": BearerAuth.REASON}}
    app = FastAPI(title="skill-copilot", summary="Live sub-skill scores and authority of the MAVLink co-pilot",
                  responses=responses, docs_url=None, redoc_url=None)
    app.add_middleware(BodyLimit, limit=MAX_BODY)
    if token is not None:  # outermost: no body is read before the token is checked
        app.add_middleware(BearerAuth, token=token, public=is_public)
        document_bearer(app)

    @app.exception_handler(ApiError)
    async def refused(request, error: ApiError):
        return JSONResponse({"detail": error.reason}, status_code=error.status)

    @app.get("/skills", response_model=SkillsReply)
    async def skills() -> dict:
        return state.read("skills")

    @app.get("/session", response_model=SessionReply)
    async def get_session() -> dict:
        return {"session": state.read("session")}

    @app.post("/session", status_code=201, response_model=SessionReply, responses=REFUSALS)
    @app.put("/session", status_code=201, response_model=SessionReply, responses=REFUSALS)
    async def start_session(body: SessionRequest) -> dict:
        return {"session": await state.change(state.start_session, body.task, body.trainee, body.start)}

    @app.post("/session/start", response_model=SessionReply, responses=NOTHING_TO_START)
    async def go() -> dict:
        return {"session": await state.change(state.go)}

    @app.delete("/session", response_model=SessionReply)
    async def stop_session() -> dict:
        return {"session": await state.change(state.stop_session)}

    @app.get("/mode", response_model=ModeReply)
    async def get_mode() -> dict:
        return state.read("mode")

    @app.put("/mode", response_model=ModeReply, responses=REFUSALS)
    async def put_mode(body: ModeRequest) -> dict:
        return await state.change(state.set_mode, body.mode)

    @app.get("/health")
    async def health() -> dict:
        return state.read("health")

    @app.get("/metrics", response_class=PlainTextResponse)
    async def metrics() -> str:
        return state.read("metrics")

    @app.get("/trainees", response_model=TraineesReply)
    async def trainees() -> dict:
        return await state.trainees()

    @app.get("/trainees/{trainee_id}/progress", response_model=ProgressReply, responses=NO_TRAINEE)
    async def trainee_progress(trainee_id: str) -> dict:
        return await state.trainee_progress(trainee_id)

    @app.get("/tasks/{task}/path", response_model=TaskPathReply, responses=NO_TASK)
    async def task_path(task: Literal[TASKS]) -> Response:
        return Response(state.task_path(task), media_type="application/json")  # built once, not re-validated

    @app.websocket("/stream")
    async def stream(websocket: WebSocket) -> None:
        """/skills at ``STREAM_HZ``; the stream takes no messages: one from the client closes it (1003).
        A send waits while the client's buffers are full (``cut_stalled_writers`` ends that wait)."""
        await websocket.accept()
        heard = asyncio.ensure_future(websocket.receive())
        try:
            with contextlib.suppress(WebSocketDisconnect):
                while not heard.done():
                    await websocket.send_json(state.read("skills"))
                    await asyncio.wait([heard], timeout=1.0 / STREAM_HZ)
                if heard.result()["type"] == "websocket.receive":
                    await websocket.close(1003, "this stream takes no messages")
        finally:
            heard.cancel()

    add_docs(app)
    add_pages(app)
    return app


def _rounded(values, digits: int) -> list[float]:
    return [round(float(v), digits) for v in values]


def path_json(task: str, reference: np.ndarray) -> bytes:
    """``TaskPathReply`` of a task's ``[p, v, yaw]`` reference as JSON. Built once, before the flight:
    ~100 kB take ~10 ms, which a request answered on the proxy's loop would take from its ticks."""
    return json.dumps({"task": task, "tick_s": DT, "position": np.round(reference[:, :3], 2).tolist(),
                       "yaw": np.round(reference[:, 6], 3).tolist()}, separators=(",", ":")).encode()


def parse_api_address(text: str, token: str | None) -> tuple[str, int]:
    """``HOST:PORT`` of the API listener; a non-loopback host without a token, or a weak token, is refused."""
    host, colon, port = text.rpartition(":")
    try:
        if not colon:
            raise ValueError
        number = int(port)
        if not 0 <= number <= 65535:
            raise ValueError
    except ValueError:
        raise ValueError(f"--api wants HOST:PORT, got {text!r}") from None
    host = host.strip("[]") or "127.0.0.1"
    loopback = host == "localhost"
    with contextlib.suppress(ValueError):
        loopback = loopback or ipaddress.ip_address(host).is_loopback
    if not loopback and token is None:
        raise ValueError(f"--api {text} listens beyond this machine: give --api-token (or set COPILOT_API_TOKEN) "
                         "to require a Bearer token")
    check_api_token(token)
    return host, number


class ApiServer:
    """uvicorn serving ``app`` in a thread of its own with its own loop: ``await start()``, ``port``, ``await stop()``."""

    def __init__(self, app, host: str, port: int):
        import uvicorn

        class Server(uvicorn.Server):
            @contextlib.contextmanager
            def capture_signals(self):  # the service's runner owns SIGINT and SIGTERM
                yield

        from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

        self.server = Server(uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="off",
                                            ws=cut_stalled_writers(WebSocketsSansIOProtocol), ws_max_size=MAX_MESSAGE))
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def _serve(self) -> None:
        try:
            asyncio.run(self.server.serve())
        except BaseException as error:  # uvicorn exits (SystemExit) when it cannot bind
            self._error = error

    async def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="copilot-api", daemon=True)
        self._thread.start()
        while not self.server.started:
            if not self._thread.is_alive():
                raise OSError(f"the API server could not start: {self._error!r}")
            await asyncio.sleep(0.01)

    @property
    def port(self) -> int:
        return self.server.servers[0].sockets[0].getsockname()[1]

    async def stop(self) -> None:
        if self._thread is not None:
            self.server.should_exit = True
            await asyncio.to_thread(self._thread.join)
            self._thread = None
