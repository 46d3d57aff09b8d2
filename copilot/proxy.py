"""The MAVLink proxy: pilot-side links and one vehicle link around ``ProxyCore``, and the assist seam.

Every frame is forwarded unchanged except a pilot's ``SET_ATTITUDE_TARGET`` or
``MANUAL_CONTROL`` or ``RC_CHANNELS_OVERRIDE`` (read with the vehicle's stick semantics, ``stick_codec``) to the vehicle, which
becomes a ``Tick`` for the ``Assist``: it gets the pilot's command u_h, the state
estimate x and the time, and returns the command to send (or ``None``: the pilot's, untouched).
A fixed-rate tick (50 Hz) asks the same assist whether to send a command of its own from the
latest pilot command (zero-order hold) while that command is fresh, because pilots stream at
their own rates (MAVSDK at 20 Hz) while the co-pilot thinks in 50 Hz ticks.

An assist runs in one worker thread under a per-tick time budget (or, if it declares itself
``inline``, cheap and non-blocking, directly on the event loop). If it raises, returns rubbish,
is still busy with the previous tick, or misses the budget, the pilot's frame goes out
unchanged within the budget and the fallback is recorded in ``core.fallbacks``. An assist
may answer with a bare command or with an ``Answer`` that says why not: its ``fallback``
reason (a failed MPC solve, say) is recorded like the runner's own. This module ships
``PassThroughAssist``; the co-pilot (``copilot.skills.assist``, composed with the API in
``copilot.service``) plugs into the same seam. What the proxy adds (commands from the timer,
announcements) comes from the co-pilot's own component (``copilot.mavlink.component``), which,
when an assist is plugged in, heartbeats to the pilot links once a second; a bare proxy adds
nothing at all.

Floods: each link reads its socket in batches, and the loop serves the links' batches and the
tick in turn, so a busy link cannot starve another. Each pilot-side peer (a UDP address, a TCP
connection) has a budget (``peer_rate``, ``peer_burst``; ``copilot.peers``): over it, its
datagrams are dropped before parsing and counted (a connection is read no further until the
budget refills), and what held no valid frame spends the budget faster; a ``udpin`` sender is
answered only once it has sent a valid frame. The vehicle's link has none: its telemetry is
trusted and may be fast.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from copilot import vehicle_defaults
from copilot.options import DEFAULT_VEHICLE
from copilot.links import MAX_TCP_CONNECTIONS, PX4_SITL_PEERS, UDP_RECEIVE_BUFFER, Link, open_link
from copilot.peers import Budget, peer_stats
from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.mavlink.stick_codec import stick_codecs
from copilot.mavlink.tlog import TlogWriter
from copilot.signing_state import StreamFile

__all__ = ["Assist", "PassThroughAssist", "AssistRunner", "ProxyConfig", "Proxy", "Tick", "DEFAULT_PILOTS", "DEFAULT_VEHICLE"]

log = logging.getLogger(__name__)

# PX4 SITL's layout: the vehicle sends to QGroundControl on 14550 and to MAVSDK apps on
# 14540, which listen there. The vehicle side listens, so the vehicle's telemetry starts
# flowing before any pilot speaks: `copilot sim --link udpout:127.0.0.1:14580` sends here.
DEFAULT_PILOTS = PX4_SITL_PEERS
DEFAULT_MAX_THRUST = vehicle_defaults.MAX_THRUST  # N, the built-in simulator's default vehicle


class Assist(Protocol):
    inline: bool
    """True: ``command`` is cheap and never blocks, so it runs on the event loop (no thread
    hop); False: it runs in the worker thread, under the time budget."""

    def command(self, tick: Tick) -> np.ndarray | Answer | None:
        """The command u (4,) to send for ``tick``, or ``None`` to leave the pilot's (send nothing on a timer tick)."""


class Answer(Protocol):
    """An assist's answer that says why: the command (None: the pilot's) and any fallback reason."""

    u: np.ndarray | None
    fallback: str | None


class PassThroughAssist:
    """No co-pilot: the pilot's commands go through as they are, the timer sends nothing."""

    inline = True

    def command(self, tick: Tick) -> None:
        return None


Done = Callable[[Tick, "np.ndarray | None", "str | None"], None]


class AssistRunner:
    """Asks the assist about each tick and answers ``done(tick, u, fallback)`` within ``budget_s``.

    A threaded assist runs in one worker thread; a timer on the loop answers "late" when the
    budget runs out, and a tick that finds the worker still busy is answered "busy" at once.
    Whatever the assist raises becomes the fallback "raised: ..."; an ``Answer`` is unpacked
    into its command and fallback. ``done`` runs on the loop.
    """

    def __init__(self, assist: Assist, budget_s: float):
        self.assist = assist
        self.budget_s = budget_s
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="assist")
        self._busy = False  # the worker is still inside assist.command (maybe a late one)

    def _call(self, tick: Tick) -> tuple[np.ndarray | None, str | None]:
        try:
            result = self.assist.command(tick)
        except Exception as exc:  # the assist's own failure, recorded as data
            return None, f"raised: {type(exc).__name__}: {exc}"
        if hasattr(result, "fallback"):
            return result.u, result.fallback
        return result, None

    def submit(self, tick: Tick, done: Done) -> None:
        if getattr(self.assist, "inline", False):
            start = time.perf_counter()
            u, fallback = self._call(tick)
            if fallback is None and time.perf_counter() - start > self.budget_s:
                u, fallback = None, "late"
            done(tick, u, fallback)
            return
        if self._busy:
            done(tick, None, "busy")
            return
        loop = asyncio.get_running_loop()
        answered = False

        def answer(u, fallback) -> None:
            nonlocal answered
            if not answered:
                answered = True
                deadline.cancel()
                done(tick, u, fallback)

        def work() -> None:
            try:
                result = self._call(tick)
            finally:
                self._busy = False
            loop.call_soon_threadsafe(answer, *result)

        deadline = loop.call_later(self.budget_s, answer, None, "late")
        self._busy = True
        self._executor.submit(work)

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


@dataclass
class ProxyConfig:
    vehicle: str = DEFAULT_VEHICLE
    """Connection string of the vehicle (autopilot) side."""
    pilots: list[str] = field(default_factory=lambda: list(DEFAULT_PILOTS))
    """Connection strings of the pilot side (ground stations, MAVSDK apps, scripts)."""
    tlog: Path | None = None
    """Write every frame of the session, both directions, to this .tlog."""
    max_thrust: float = DEFAULT_MAX_THRUST
    """N; the vehicle's thrust at normalised thrust 1.0, where it publishes no hover thrust (to read u_h in newtons)."""
    assume_defaults: bool = False
    """Use the documented defaults for what the vehicle does not publish (its mass, say); without, the
    co-pilot passes the pilot's commands through until it knows them (``copilot.mavlink.vehicle_model``)."""
    vehicle_sysid: int = 1
    """MAVLink system id of the vehicle whose telemetry feeds the state estimate."""
    tick_hz: float = 50.0
    """Rate of the fixed tick at which the assist may send commands of its own."""
    budget_s: float = 0.010
    """Time the assist has per tick before the pilot's command goes out unchanged."""
    stale_after_s: float = 0.5
    """A pilot command older than this is not held by the fixed tick (the vehicle's failsafe sees the silence)."""
    stats_every_s: float = 10.0
    """Log the per-endpoint counters this often (0: never)."""
    pilot_key: bytes | None = None
    """MAVLink 2 signing secret (32 bytes) of the pilot links: badly signed or replayed pilot frames are dropped."""
    vehicle_key: bytes | None = None
    """Secret the proxy signs with towards the vehicle (None: the pilot key): what it changes or adds."""
    require_signing: bool = False
    """Drop unsigned pilot frames too (needs ``pilot_key``)."""
    signing_state: Path | None = None
    """Keep the pilot key's stream table (each stream's last timestamp) in this file across restarts
    (``copilot.signing_state``; the CLI's default: beside the key); None: in memory only."""
    receive_buffer: int = UDP_RECEIVE_BUFFER
    """Bytes of receive buffer each UDP socket asks the kernel for (net.core.rmem_max caps it)."""
    peer_rate: float = 1_000_000.0
    """Bytes/s each pilot-side UDP peer may sustain (a datagram costs its length + 64); over it,
    its datagrams are dropped unread and counted (0: no limit). ~100x a busy ground station."""
    peer_burst: float = 2_000_000.0
    """Bytes such a peer may send at once above ``peer_rate``: a burst of ~15,000 small frames."""
    max_tcp_connections: int = MAX_TCP_CONNECTIONS
    """Clients each pilot-side ``tcpin`` link serves at once; more are refused (closed, counted)."""


class Proxy:
    """Runs the core over real links until cancelled. ``await start()``, then ``await run()``."""

    def __init__(self, config: ProxyConfig, assist: Assist | None = None):
        self.config = config
        self.runner = AssistRunner(assist or PassThroughAssist(), config.budget_s)
        self.tlog = TlogWriter(config.tlog) if config.tlog else None
        self.links: dict[str, Link] = {}
        pilot_names = [f"pilot{i}" for i in range(len(config.pilots))]
        self.core = ProxyCore(
            pilot_names,
            "vehicle",
            max_thrust=config.max_thrust,
            vehicle_sysid=config.vehicle_sysid,
            stale_after=config.stale_after_s,
            pilot_key=config.pilot_key,
            vehicle_key=config.vehicle_key,
            require_signing=config.require_signing,
            unix_offset=time.time() - time.monotonic(),
            heartbeat=assist is not None,
            record=self._record if self.tlog else None,
            sticks=stick_codecs(),
            assume_defaults=config.assume_defaults if assist is not None else None,  # a bare proxy asks nothing
        )
        self.urls = dict(zip(pilot_names, config.pilots)) | {"vehicle": config.vehicle}
        check = self.core.signature_check
        self.streams = None if check is None or config.signing_state is None else StreamFile(config.signing_state, check)
        self.on_tick: Callable[[], None] | None = None
        """Called on the loop once a tick, after the assist's (the API's changes and snapshot)."""

    def _record(self, raw: bytes) -> None:
        self.tlog.write(raw, time.time())

    async def start(self) -> None:
        """Read the saved signing streams, then open the links."""
        config = self.config
        if self.streams is not None:
            self.streams.load()
        budget = Budget(config.peer_rate, config.peer_burst) if config.peer_rate else None
        for name, url in self.urls.items():  # the vehicle is trusted: it has no budget
            link = await open_link(url, self._on_receive, name, receive_buffer=config.receive_buffer,
                                   peer_budget=None if name == "vehicle" else budget,
                                   max_connections=config.max_tcp_connections)
            link.on_peer_gone = self._on_peer_gone
            self.links[name] = link
            log.info("%s: %s", name, url)

    def _on_receive(self, link: Link, data: bytes, peer) -> bool:
        """Whether ``data`` held a valid frame (a sender of nothing else is not answered)."""
        counters = self.core.counters[link.name]
        frames = counters.frames_in
        self._dispatch(self.core.receive(link.name, data, time.monotonic(), peer, link.stream))
        if counters.frames_in != frames:
            return True
        if not link.stream:  # a datagram of junk spends the budget faster (a stream's chunk may end mid-frame)
            link.peer_table.penalise(peer, len(data))
        return False

    def _on_peer_gone(self, link: Link, peer) -> None:
        self.core.forget(link.name, peer)

    def _dispatch(self, out: list) -> None:
        for item in out:
            if type(item) is Transmit:
                if not self.links[item.endpoint].send(item.data):
                    self.core.send_failed(item.endpoint)
            else:
                self.runner.submit(item, self._answered)

    def announce(self, text: str) -> None:
        """Tell every pilot link ``text`` (a STATUSTEXT, see ``ProxyCore.announce``)."""
        self._dispatch(self.core.announce(text, time.monotonic()))

    def _answered(self, tick: Tick, u, fallback: str | None) -> None:
        if fallback is not None:
            log.debug("assist fell back on %s tick: %s", tick.trigger, fallback)
        self._dispatch(self.core.finish(tick, u, time.monotonic(), fallback))

    async def run(self) -> None:
        """Tick at ``tick_hz``, expire UDP peers, log counters; returns only when cancelled."""
        if not self.links:
            await self.start()
        loop = asyncio.get_running_loop()
        period = 1.0 / self.config.tick_hz
        next_tick = next_stats = loop.time()
        try:
            while True:
                next_tick += period
                await asyncio.sleep(max(0.0, next_tick - loop.time()))
                now = time.monotonic()
                self._dispatch(self.core.timer(now))
                if self.streams is not None:
                    self.streams.save(now)
                if self.on_tick is not None:
                    self.on_tick()
                if loop.time() >= next_stats:
                    next_stats = loop.time() + (self.config.stats_every_s or 1.0)
                    self._housekeeping(now)
        finally:
            self.close()

    def _housekeeping(self, now: float) -> None:
        for name, link in self.links.items():
            for peer in link.expire(now):
                self.core.forget(name, peer)
        if self.tlog:
            self.tlog.flush()
        if self.config.stats_every_s:
            self.log_counters()

    def log_counters(self) -> None:
        for name, c in self.core.counters.items():
            log.info(
                "%-7s in %d frames/%d B, out %d frames/%d B, parse errors %d, garbage %d B, drops %d",
                name, c.frames_in, c.bytes_in, c.frames_out, c.bytes_out, c.parse_errors, c.garbage_bytes, c.drops,
            )
        for name, peers in peer_stats(self.links, time.monotonic()).items():
            for peer, stats in peers.items():
                if stats["dropped"] or stats["empty"]:
                    log.info("%-7s peer %s: %d datagrams over budget dropped, %d empty, %.0f datagrams/s",
                             name, peer, stats["dropped"], stats["empty"], stats["rate"])
        if self.core.fallback_counts:
            log.info("assist fallbacks: %s", dict(self.core.fallback_counts))
        if self.core.signing_drops:
            log.info("pilot frames refused by the signature check: %s", dict(self.core.signing_drops))

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        if self.streams is not None:
            self.streams.save(time.monotonic(), force=True)
        self.runner.close()
        if self.tlog:
            self.tlog.close()
