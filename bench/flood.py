"""What floods and junk cost the proxy: valid frames delivered under a burst, latency under junk.

The proxy runs as in ``bench/proxy.py``: its own process pinned to one CPU, the pass-through
assist, one udpin pilot link and one udpin vehicle link; this process plays pilot and vehicle.

* Burst: one pilot peer sends 10,000 valid frames (one a datagram, SET_ATTITUDE_TARGET,
  HEARTBEAT, COMMAND_LONG and PARAM_REQUEST_READ in turn) as fast as it can (~34 ms); the
  share that reaches the vehicle is the delivery. Twice: with the receive buffer that
  Linux's default ``net.core.rmem_max`` (212992) grants (the proxy asks for exactly that
  much, which is what the cap leaves of its usual request), and with the buffer the proxy
  asks for by default (4 MiB) granted in full: where ``net.core.rmem_max`` is below that,
  the bench raises it with ``sysctl -w`` (root) for that run and restores it.
* Junk: a valid SET_ATTITUDE_TARGET at 50 Hz from the pilot, timed to the vehicle, while a
  second process floods the same proxy socket from another port with random bytes, empty
  datagrams or malformed frames (valid ones bit-flipped or cut short). Added latency = the
  frame's one-way time minus the quiet baseline's median, both measured in this run.

Targets: burst delivery >= 95% where the kernel grants the buffer asked for;
p99 added latency <= 2 ms under each kind of junk.

    .venv/bin/python bench/flood.py [--seconds 5] [--junk-rate 100000] [--policy fifo]
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink2

from copilot.links import UDP_RECEIVE_BUFFER

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from proxy import connect, free_port, socket_drops  # noqa: E402  (bench/proxy.py: the same rig)

DEFAULT_CAP = 212_992  # bytes: Linux's default net.core.rmem_max
ASKED = UDP_RECEIVE_BUFFER  # bytes: what the proxy asks for (ProxyConfig.receive_buffer)
BURST = 10_000
JUNK_KINDS = tuple(os.environ.get("JUNK", "random bytes,empty datagrams,malformed frames").split(","))


def fifo(priority: int) -> bool:
    """SCHED_FIFO for this process where permitted (root): a core of its own on a shared machine."""
    with contextlib.suppress(PermissionError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    return os.sched_getscheduler(0) == os.SCHED_FIFO


def serve_proxy(pilot_port: int, vehicle_port: int, receive_buffer: int, policy: str, budget: bool) -> None:
    import asyncio

    if policy == "fifo":
        fifo(10)

    from copilot.links import until_signalled
    from copilot.proxy import Proxy, ProxyConfig

    config = ProxyConfig(vehicle=f"udpin:127.0.0.1:{vehicle_port}", pilots=[f"udpin:127.0.0.1:{pilot_port}"],
                         stats_every_s=0, receive_buffer=receive_buffer, **({} if budget else {"peer_rate": 0}))
    asyncio.run(until_signalled(Proxy(config).run()))


def big_socket(timeout: float = 1.0) -> socket.socket:
    """A bench socket whose own buffer never drops (SO_RCVBUFFORCE as root, else what rmem_max allows)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUFFORCE, 1 << 25)
    except (OSError, AttributeError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 25)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout)
    return sock


def granted(asked: int) -> int:
    """The receive buffer the kernel grants a socket asking ``asked`` bytes (as the proxy reads it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, asked)
        return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2


def rmem_max() -> int:
    return int(Path("/proc/sys/net/core/rmem_max").read_text())


@contextlib.contextmanager
def rmem_at_least(size: int):
    """``net.core.rmem_max`` raised to ``size`` (sysctl -w, root) while inside; yields how it was got."""
    before = rmem_max()
    if before >= size:
        yield f"net.core.rmem_max already {before}"
        return
    done = subprocess.run(["sysctl", "-w", f"net.core.rmem_max={size}"], capture_output=True, text=True)
    try:
        yield (f"sysctl -w net.core.rmem_max={size} (was {before}, restored after)" if done.returncode == 0
               else f"could not raise net.core.rmem_max from {before}: {done.stderr.strip()}")
    finally:
        if done.returncode == 0:
            subprocess.run(["sysctl", "-w", f"net.core.rmem_max={before}"], capture_output=True)


@contextlib.contextmanager
def running_proxy(cpu: int, receive_buffer: int, policy: str, budget: bool = True):
    """(pilot socket, vehicle socket, proxy's pilot address, proxy's vehicle address), connected."""
    pilot_port, vehicle_port = free_port(), free_port()
    code = (f"import os, sys; os.sched_setaffinity(0, {{{cpu}}}); sys.path.insert(0, 'bench'); import flood; "
            f"flood.serve_proxy({pilot_port}, {vehicle_port}, {receive_buffer}, {policy!r}, {budget})")
    proxy = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.DEVNULL)
    pilot, vehicle = big_socket(), big_socket()
    to_pilot, to_vehicle = ("127.0.0.1", pilot_port), ("127.0.0.1", vehicle_port)
    try:
        connect(pilot, vehicle, to_pilot, to_vehicle)
        yield pilot, vehicle, to_pilot, to_vehicle
    finally:
        proxy.terminate()
        proxy.wait(10)
        pilot.close()
        vehicle.close()


def burst_frames(count: int) -> list[bytes]:
    pm = mavlink2.MAVLink(None, 255, 190)
    makers = (
        lambda k: pm.set_attitude_target_encode(k, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5),
        lambda k: pm.heartbeat_encode(6, 8, 0, 0, 0),
        lambda k: pm.command_long_encode(1, 1, 511, 0, 30, 20000, 0, 0, 0, 0, 0),
        lambda k: pm.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1),
    )
    return [makers[k % len(makers)](k).pack(pm) for k in range(count)]


def drain(sock: socket.socket, quiet_s: float = 0.5) -> int:
    sock.settimeout(quiet_s)
    count = 0
    with contextlib.suppress(TimeoutError):
        while True:
            sock.recv(2048)
            count += 1
    sock.settimeout(1.0)
    return count


def burst(cpu: int, receive_buffer: int, policy: str) -> tuple[int, float, int]:
    """(frames delivered, seconds the burst took to send, kernel drops at the proxy's pilot socket)."""
    frames = burst_frames(BURST)
    with running_proxy(cpu, receive_buffer, policy) as (pilot, vehicle, to_pilot, _):
        drain(vehicle, 0.2)
        before = socket_drops({"proxy": to_pilot[1]})["proxy"]
        sendto = pilot.sendto
        start = time.perf_counter()
        for frame in frames:
            sendto(frame, to_pilot)
        took = time.perf_counter() - start
        delivered = drain(vehicle)
        dropped = socket_drops({"proxy": to_pilot[1]})["proxy"] - before
    return delivered, took, dropped


def junk_pool(kind: str) -> list[bytes]:
    rng = random.Random(1)
    if kind == "random bytes":
        return [rng.randbytes(rng.randint(1, 512)) for _ in range(256)]
    if kind == "empty datagrams":
        return [b""] * 256
    pool = []
    for k, frame in enumerate(map(bytearray, burst_frames(256))):
        if k % 2:
            frame[rng.randrange(1, len(frame))] ^= 1 << rng.randrange(8)  # a bit flipped
        else:
            del frame[rng.randrange(1, len(frame)) :]  # cut short
        pool.append(bytes(frame))
    return pool


def junk_source(kind: str, to: tuple[str, int], rate: float, cpu: int, started, stop, sent) -> None:
    """Another process: ``kind`` of junk from its own socket, ``rate`` datagrams/s (0: as fast as it can)."""
    os.sched_setaffinity(0, {cpu})
    pool = junk_pool(kind)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sendto, count, start = sock.sendto, 0, time.perf_counter()
    started.set()
    while not stop.is_set():
        for datagram in pool:
            with contextlib.suppress(OSError):
                sendto(datagram, to)
        count += len(pool)
        if rate and (delay := count / rate - (time.perf_counter() - start)) > 0:
            time.sleep(delay)
    sent.value = count / (time.perf_counter() - start)


def timed_commands(pilot, vehicle, to_pilot, to_vehicle, seconds: float) -> np.ndarray:
    """One-way times (us) of SET_ATTITUDE_TARGETs at 50 Hz, each matched at the vehicle by its bytes."""
    pm, vm = mavlink2.MAVLink(None, 255, 190), mavlink2.MAVLink(None, 1, 1)
    samples, period, next_tick = [], 0.02, time.perf_counter()
    for k in range(int(seconds * 50)):
        if k % 50 == 0:  # the vehicle's heartbeat keeps it a peer of the proxy's udpin link
            vehicle.sendto(vm.heartbeat_encode(2, 12, 0, 0, 0).pack(vm), to_vehicle)
        frame = pm.set_attitude_target_encode(k, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(pm)
        start = time.perf_counter_ns()
        pilot.sendto(frame, to_pilot)
        with contextlib.suppress(TimeoutError):
            while vehicle.recv(2048) != frame:  # frames the junk made are skipped
                pass
            samples.append((time.perf_counter_ns() - start) / 1e3)
        next_tick += period
        time.sleep(max(0.0, next_tick - time.perf_counter()))
    return np.array(samples[5:])  # drop the warm-up


def latency_under_junk(cpu: int, junk_cpu: int, seconds: float, rate: float, policy: str, budget: bool) -> None:
    with running_proxy(cpu, ASKED, policy, budget) as (pilot, vehicle, to_pilot, to_vehicle):
        quiet = timed_commands(pilot, vehicle, to_pilot, to_vehicle, seconds)
        base = np.percentile(quiet, 50)
        print(f"\nadded latency of valid SET_ATTITUDE_TARGETs at 50 Hz, us over the quiet median ({base:.0f} us); "
              f"junk {'at ' + format(rate, ',.0f') if rate else 'as fast as one process sends'} datagrams/s from "
              f"another port to the same proxy socket; "
              + ("per-peer budget on (the default)" if budget else "no per-peer budget (peer_rate=0, every datagram parsed)"))
        print(f"{'phase':18s} {'n':>5s} {'p50':>7s} {'p99':>7s} {'max':>7s} {'junk/s':>9s}")

        def row(name: str, values: np.ndarray, junk: float = 0.0, verdict: str = "") -> None:
            p50, p99, top = np.percentile(values, [50, 99, 100]) - base if len(values) else (np.nan,) * 3
            print(f"{name:18s} {len(values):5d} {p50:7.0f} {p99:7.0f} {top:7.0f} {junk:9,.0f}{verdict}")

        row("quiet", quiet)
        ctx = multiprocessing.get_context("spawn")
        for kind in JUNK_KINDS:
            started, stop, sent = ctx.Event(), ctx.Event(), ctx.Value("d", 0.0)
            source = ctx.Process(target=junk_source, args=(kind, to_pilot, rate, junk_cpu, started, stop, sent))
            source.start()
            started.wait(30)  # timed from the flood's first datagram: its admitted burst included
            under = timed_commands(pilot, vehicle, to_pilot, to_vehicle, seconds)
            stop.set()
            source.join()
            lost = int(seconds * 50) - 5 - len(under)
            p99 = np.percentile(under, 99) - base if len(under) else np.inf
            verdict = f"  {'ok' if p99 <= 2000 and not lost else 'MISSED'} (target p99 <= 2000)"
            row(kind, under, sent.value, verdict + (f", {lost} lost" if lost else ""))
            time.sleep(1.0)  # the backlog drains
            drain(vehicle, 0.2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each latency phase (default: 5 s)")
    parser.add_argument("--junk-rate", type=float, default=100_000.0,
                        help="junk datagrams/s, 0: as fast as one process sends (default: 100,000, 5x the proxy's lossless rate)")
    parser.add_argument("--proxy-cpu", type=int, default=0, help="CPU the proxy process is pinned to (default: 0)")
    parser.add_argument("--policy", choices=("fifo", "normal"), default="fifo",
                        help="the proxy's and the timing loop's scheduling: SCHED_FIFO where permitted (default), "
                             "standing for cores of their own on a shared machine, or normal")
    args = parser.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    others = [c for c in cpus if c != args.proxy_cpu] or cpus
    os.sched_setaffinity(0, set(others))
    timer = "SCHED_FIFO" if args.policy == "fifo" and fifo(20) else "normal scheduling"  # above the junk source
    print(f"proxy on CPU {args.proxy_cpu}, pilot/vehicle/junk on CPU(s) {others}; proxy and timing loop under "
          f"{timer}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"net.core.rmem_max {rmem_max()}")

    print(f"\nburst: {BURST:,d} valid frames, one a datagram, from one pilot peer as fast as it sends")
    runs = [("default cap", DEFAULT_CAP, contextlib.nullcontext("the proxy asks for what the default cap grants")),
            ("raised", ASKED, rmem_at_least(ASKED))]
    for name, asked, how in runs:
        with how as got:
            buffer = granted(asked)
            delivered, took, dropped = burst(args.proxy_cpu, asked, args.policy)
        share = delivered / BURST
        verdict = f"  {'ok' if share >= 0.95 else 'MISSED'} (target >= 95%)" if buffer >= ASKED else ""
        print(f"{name:12s} buffer {buffer:>8,d} B: delivered {delivered:6,d}/{BURST:,d} ({100 * share:5.1f}%) of a "
              f"burst sent in {1e3 * took:4.0f} ms, {dropped:5,d} dropped by the kernel{verdict}  [{got}]")

    for budget in (True, False):  # without it: every datagram parsed, as before the budget
        latency_under_junk(args.proxy_cpu, others[0], args.seconds, args.junk_rate, args.policy, budget)
    print("(a shared machine's other jobs add their own wake-up delays: compare with the quiet row)")


if __name__ == "__main__":
    main()
