"""Per-peer accounting and flood budgets of the UDP links, sans-IO (time is passed in).

A UDP socket hands datagrams over in arrival order, so one peer's flood queues ahead of every
other peer's frames on the same socket. The link cannot reorder the kernel's queue, but it can
make a flood cheap: ``PeerTable.admit`` runs before any parsing, and a peer over its budget
has its datagrams dropped there, counted, for the cost of a dict lookup. The other peers'
frames, read in the same batches, then wait behind junk that costs ~1 us a datagram instead
of a parse each, and the reader keeps up, so the kernel has no reason to drop them.

The budget is a token bucket in bytes: a datagram costs its length plus ``DATAGRAM_COST``
(so empty ones count too), ``rate`` bytes/s refill it up to ``burst``. An empty datagram carries
nothing MAVLink can use: it is dropped and counted whatever the budget says. A datagram that
held no valid frame costs ``JUNK_FACTOR`` times more (``penalise``, told after parsing): junk
spends a peer's burst in a few thousand datagrams, frames only in tens of thousands.

A TCP connection is one peer with the same budget (``throttle``): the stream cannot drop bytes
without cutting frames, so a connection over its budget is read no further until the bucket
has refilled, and the kernel's flow control holds the sender back at no cost to the proxy.

The table holds at most ``max_peers`` peers (``MAX_PEERS``): a new peer beyond that evicts
the one heard from longest ago, counted in ``evicted``, so spoofed source addresses cost
bounded memory however many there are.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

__all__ = ["DATAGRAM_COST", "JUNK_FACTOR", "MAX_PEERS", "Budget", "PeerStats", "PeerTable", "link_limits", "peer_stats"]

DATAGRAM_COST = 64  # bytes charged per datagram on top of its length: the per-datagram work
JUNK_FACTOR = 8  # a datagram without a valid frame costs this many times more
MAX_PEERS = 1024  # per link: ~100x the ground stations and apps one vehicle has


@dataclass(frozen=True)
class Budget:
    rate: float  # bytes/s a peer may sustain (its datagrams' lengths plus DATAGRAM_COST each)
    burst: float  # bytes it may send at once above the rate (the bucket's size)


@dataclass(slots=True)
class PeerStats:
    """One peer's counters: datagrams and bytes received, what was dropped and why, its rate."""

    datagrams: int = 0  # received, dropped ones included
    bytes: int = 0
    dropped: int = 0  # over the budget (UDP)
    throttled: int = 0  # reads held back until the budget refilled (TCP)
    empty: int = 0  # empty datagrams (dropped too)
    rate: float = 0.0  # datagrams/s over the last full second
    seen: float = 0.0  # s, its last datagram (dropped ones too: a flood over budget is not "silent")
    tokens: float = 0.0  # bytes of budget left
    refilled_at: float = 0.0  # s, when tokens were last topped up
    window_start: float = 0.0  # s, start of the second being counted for ``rate``
    window_count: int = 0

    def as_dict(self, now: float) -> dict:
        rate = self.rate if now - self.window_start < 2.0 else 0.0  # silent for a second: 0
        return {"datagrams": self.datagrams, "bytes": self.bytes, "dropped": self.dropped,
                "throttled": self.throttled, "empty": self.empty, "rate": round(rate, 1)}


class PeerTable:
    """Counters (and, with a ``budget``, a token bucket) per peer of one link, at most ``max_peers``."""

    def __init__(self, budget: Budget | None = None, max_peers: int = MAX_PEERS):
        self.budget = budget
        self.max_peers = max_peers
        self.peers: OrderedDict[object, PeerStats] = OrderedDict()  # least recently heard first
        self.evicted = 0  # peers pushed out by newer ones

    def _stats(self, peer, nbytes: int, now: float) -> PeerStats:
        """``peer``'s counters with one more datagram (or chunk) of ``nbytes`` counted."""
        stats = self.peers.get(peer)
        if stats is None:
            if len(self.peers) >= self.max_peers:
                self.peers.popitem(last=False)
                self.evicted += 1
            burst = 0.0 if self.budget is None else self.budget.burst
            stats = self.peers[peer] = PeerStats(tokens=burst, refilled_at=now, window_start=now)
        else:
            self.peers.move_to_end(peer)
        stats.datagrams += 1
        stats.bytes += nbytes
        stats.seen = now
        if now - stats.window_start >= 1.0:
            stats.rate = stats.window_count / (now - stats.window_start)
            stats.window_start, stats.window_count = now, 0
        stats.window_count += 1
        return stats

    def admit(self, peer, nbytes: int, now: float) -> bool:
        """Count a datagram of ``nbytes`` from ``peer``; False: drop it unread (empty, or over budget)."""
        stats = self._stats(peer, nbytes, now)
        if not nbytes:
            stats.empty += 1
            return False
        budget = self.budget
        if budget is None:
            return True
        tokens = min(budget.burst, stats.tokens + (now - stats.refilled_at) * budget.rate)
        stats.refilled_at = now
        cost = nbytes + DATAGRAM_COST
        if tokens < cost:
            stats.tokens = tokens
            stats.dropped += 1
            return False
        stats.tokens = tokens - cost
        return True

    def throttle(self, peer, nbytes: int, now: float) -> float:
        """Count a chunk of ``peer``'s stream; the seconds to wait before reading on (0: within budget)."""
        stats, budget = self._stats(peer, nbytes, now), self.budget
        if budget is None:
            return 0.0
        stats.tokens = min(budget.burst, stats.tokens + (now - stats.refilled_at) * budget.rate) - nbytes
        stats.refilled_at = now
        if stats.tokens >= 0:
            return 0.0
        stats.throttled += 1
        return -stats.tokens / budget.rate

    def forget(self, peer) -> None:
        self.peers.pop(peer, None)

    def penalise(self, peer, nbytes: int) -> None:
        """``peer``'s datagram of ``nbytes`` held no valid frame: charge it ``JUNK_FACTOR`` times (debt allowed)."""
        stats = self.peers.get(peer)
        if stats is not None and self.budget is not None:
            stats.tokens -= (JUNK_FACTOR - 1) * (nbytes + DATAGRAM_COST)

    def expire(self, now: float, timeout: float) -> None:
        """Forget peers silent for more than ``timeout`` s (their counters and buckets)."""
        while self.peers and now - next(iter(self.peers.values())).seen > timeout:
            self.peers.popitem(last=False)


def peer_stats(links: dict, now: float) -> dict[str, dict[str, dict]]:
    """Per link name, per peer ("host:port"), its counters, for the links that keep a ``peer_table``."""
    return {name: {":".join(map(str, peer[:2])): stats.as_dict(now) for peer, stats in table.peers.items()}
            for name, link in links.items() if (table := getattr(link, "peer_table", None)) is not None}


def link_limits(link) -> dict:
    """What a link's limits refused: peers evicted from its tables, TCP clients turned away."""
    table = getattr(link, "peer_table", None)
    return {"peers_evicted": (0 if table is None else table.evicted) + getattr(link, "evicted", 0),
            "refused_connections": getattr(link, "refused_connections", 0)}
