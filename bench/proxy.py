"""What the MAVLink proxy costs: added latency at 50 Hz, and lossless frames/s on one core.

The proxy runs as ``copilot proxy`` in its own process pinned to one CPU, with the
pass-through assist; this process plays pilot and vehicle on raw UDP sockets.

* Latency, pilot -> vehicle at 50 Hz: each tick sends one frame straight from the pilot
  socket to the vehicle socket (the direct-UDP baseline), one SET_ATTITUDE_TARGET through
  the proxy (the assist seam: decode, worker thread, budget) and one COMMAND_LONG through
  it (routed by header only). Added latency = proxy path - direct path, p50 and p99.
* Throughput, vehicle -> pilot: ATTITUDE frames, one a datagram, at stepped rates for a
  second each; the highest rate at which every frame arrived is the sustained figure.

Latency is measured twice: under normal scheduling, and with the proxy at SCHED_FIFO (where
permitted), which stands for a core of its own on a machine whose CPUs other jobs share.

Targets: p99 added latency < 1 ms; >= 20,000 frames/s without loss.

    .venv/bin/python bench/proxy.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
import timeit

import numpy as np
from pymavlink.dialects.v20 import all as mavlink2

RATES = (5_000, 10_000, 20_000, 30_000, 40_000, 50_000, 60_000, 80_000)


def udp_socket(timeout: float = 1.0) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout)
    return sock


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ThreadedPassThrough:
    """The pass-through answer, but asked in the worker thread, as the co-pilot's MPC will be."""

    inline = False

    def command(self, tick):
        return None


def serve_proxy(pilot_port: int, vehicle_port: int, threaded: bool, policy: str) -> None:
    """The proxy process: pass-through (inline), or the threaded seam."""
    import asyncio

    if policy == "fifo":  # as on a core of its own: other jobs on a shared CPU cannot delay it
        with contextlib.suppress(PermissionError):  # needs root; the bench reports what it got
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))

    from copilot.links import until_signalled
    from copilot.proxy import Proxy, ProxyConfig

    config = ProxyConfig(vehicle=f"udpin:127.0.0.1:{vehicle_port}", pilots=[f"udpin:127.0.0.1:{pilot_port}"],
                         stats_every_s=0)
    asyncio.run(until_signalled(Proxy(config, ThreadedPassThrough() if threaded else None).run()))


def start_proxy(pilot_port: int, vehicle_port: int, cpu: int, threaded: bool, policy: str) -> subprocess.Popen:
    code = (
        f"import os, sys; os.sched_setaffinity(0, {{{cpu}}}); sys.path.insert(0, 'bench'); import proxy; "
        f"proxy.serve_proxy({pilot_port}, {vehicle_port}, {threaded}, {policy!r})"
    )
    return subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.DEVNULL)


def connect(pilot: socket.socket, vehicle: socket.socket, to_pilot, to_vehicle) -> None:
    """Send heartbeats both ways until each side hears the other (the proxy learnt both peers)."""
    pm, vm = mavlink2.MAVLink(None, 255, 190), mavlink2.MAVLink(None, 1, 1)
    deadline = time.monotonic() + 15
    heard = {"pilot": False, "vehicle": False}
    while not all(heard.values()):
        if time.monotonic() > deadline:
            raise SystemExit("the proxy did not come up")
        vehicle.sendto(vm.heartbeat_encode(2, 12, 0, 0, 0).pack(vm), to_vehicle)
        pilot.sendto(pm.heartbeat_encode(6, 8, 0, 0, 0).pack(pm), to_pilot)
        for name, sock in (("pilot", pilot), ("vehicle", vehicle)):
            try:
                sock.settimeout(0.1)
                while sock.recv(2048):
                    heard[name] = True
            except TimeoutError:
                pass
    pilot.settimeout(1.0)
    vehicle.settimeout(1.0)


def one_way_us(send_sock: socket.socket, frame: bytes, to, recv_sock: socket.socket) -> float:
    start = time.perf_counter_ns()
    send_sock.sendto(frame, to)
    recv_sock.recv(2048)
    return (time.perf_counter_ns() - start) / 1e3


def latency(pilot, vehicle, to_pilot, seconds: float) -> dict[str, np.ndarray]:
    pm = mavlink2.MAVLink(None, 255, 190)
    direct_to = vehicle.getsockname()
    samples: dict[str, list[float]] = {"direct UDP": [], "proxy SET_ATTITUDE_TARGET": [], "proxy COMMAND_LONG": []}
    period, next_tick = 0.02, time.perf_counter()
    for k in range(int(seconds * 50)):
        sat = pm.set_attitude_target_encode(k, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(pm)
        cmd = pm.command_long_encode(1, 1, 511, 0, 30, 20000, 0, 0, 0, 0, 0).pack(pm)
        samples["direct UDP"].append(one_way_us(pilot, sat, direct_to, vehicle))
        samples["proxy SET_ATTITUDE_TARGET"].append(one_way_us(pilot, sat, to_pilot, vehicle))
        samples["proxy COMMAND_LONG"].append(one_way_us(pilot, cmd, to_pilot, vehicle))
        next_tick += period
        time.sleep(max(0.0, next_tick - time.perf_counter()))
    return {name: np.array(v[5:]) for name, v in samples.items()}  # drop the warm-up


def socket_drops(ports: dict[str, int]) -> dict[str, int]:
    """Datagrams the kernel dropped for a full receive buffer, per named local UDP port."""
    drops = {}
    for line in open("/proc/net/udp").read().splitlines()[1:]:
        fields = line.split()
        port = int(fields[1].split(":")[1], 16)
        for name, p in ports.items():
            if p == port:
                drops[name] = int(fields[-1])
    return drops


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def blast(vehicle, pilot, to_vehicle, rate: int, pid: int, seconds: float = 1.0) -> tuple[int, int, float]:
    """Send ``rate`` ATTITUDE frames/s for ``seconds``; returns (sent, received, proxy CPU s)."""
    vm = mavlink2.MAVLink(None, 1, 1)
    frames = [vm.attitude_encode(k, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(vm) for k in range(256)]
    received = 0
    done = threading.Event()

    def receive():
        nonlocal received
        pilot.settimeout(0.3)
        try:
            while True:
                pilot.recv(2048)
                received += 1
        except TimeoutError:
            done.set()

    receiver = threading.Thread(target=receive)
    receiver.start()
    cpu0 = cpu_seconds(pid)
    total = int(rate * seconds)
    per_ms = max(1, rate // 1000)
    start, sent = time.perf_counter(), 0
    while sent < total:
        for _ in range(min(per_ms, total - sent)):
            vehicle.sendto(frames[sent & 0xFF], to_vehicle)
            sent += 1
        delay = start + sent / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    receiver.join()
    pilot.settimeout(1.0)
    return sent, received, cpu_seconds(pid) - cpu0


@contextlib.contextmanager
def running_proxy(cpu: int, threaded: bool, policy: str):
    """(pilot socket, vehicle socket, pilot address, vehicle address, proxy process), connected."""
    pilot_port, vehicle_port = free_port(), free_port()
    to_pilot, to_vehicle = ("127.0.0.1", pilot_port), ("127.0.0.1", vehicle_port)
    proxy = start_proxy(pilot_port, vehicle_port, cpu, threaded, policy)
    pilot, vehicle = udp_socket(), udp_socket()
    try:
        connect(pilot, vehicle, to_pilot, to_vehicle)
        yield pilot, vehicle, to_pilot, to_vehicle, proxy
    finally:
        proxy.terminate()
        proxy.wait(10)
        pilot.close()
        vehicle.close()


def print_latency(results: dict[str, np.ndarray]) -> None:
    direct = results["direct UDP"]
    print(f"{'path':38s} {'p50':>6s} {'p99':>6s}   {'added p50':>9s} {'added p99':>9s}")
    for name, values in results.items():
        p50, p99 = np.percentile(values, [50, 99])
        line = f"{name:38s} {p50:6.0f} {p99:6.0f}"
        if name != "direct UDP":
            added50, added99 = p50 - np.percentile(direct, 50), p99 - np.percentile(direct, 99)
            line += f"   {added50:9.0f} {added99:9.0f}   {'ok' if added99 < 1000 else 'MISSED'} (target p99 < 1000)"
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each latency run (default: 6 s at 50 Hz)")
    parser.add_argument("--proxy-cpu", type=int, default=0, help="CPU the proxy process is pinned to (default: 0)")
    args = parser.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    others = [c for c in cpus if c != args.proxy_cpu] or cpus
    os.sched_setaffinity(0, set(others))
    calibration = min(timeit.repeat("sum(range(1000))", number=1000, repeat=5)) * 1e3
    print(f"proxy on CPU {args.proxy_cpu}, pilot/vehicle sockets on CPU(s) {others}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; sum(range(1000)) takes {calibration:.0f} us here "
          "(~10 us on a current desktop core)")

    for policy in ("normal", "fifo"):
        with running_proxy(args.proxy_cpu, False, policy) as (pilot, vehicle, to_pilot, to_vehicle, proxy):
            got = "SCHED_FIFO" if os.sched_getscheduler(proxy.pid) == os.SCHED_FIFO else "normal scheduling"
            results = latency(pilot, vehicle, to_pilot, args.seconds)
            print(f"\nlatency pilot -> vehicle at 50 Hz, pass-through assist (inline), proxy under {got}, "
                  f"{len(results['direct UDP'])} samples each, microseconds")
            print_latency(results)
    print("(under normal scheduling, on a CPU other jobs share, a wake-up can wait out another job's "
          "time slice of a few ms; SCHED_FIFO stands for a core of its own)")

    with running_proxy(args.proxy_cpu, False, "fifo") as (pilot, vehicle, _, to_vehicle, proxy):
        print("\nthroughput vehicle -> pilot, ATTITUDE one per datagram, 1 s per rate")
        best = 0
        ports = {"proxy's vehicle socket": to_vehicle[1], "pilot socket": pilot.getsockname()[1]}
        for rate in RATES:
            before = socket_drops(ports)
            sent, received, cpu = blast(vehicle, pilot, to_vehicle, rate, proxy.pid)
            lost = sent - received
            after = socket_drops(ports)
            where = ", ".join(f"{after[k] - before[k]} at the {k}" for k in ports if after[k] > before[k])
            print(f"{rate:8,d} frames/s offered: {received:8,d}/{sent:,d} through, lost {lost:6,d}"
                  f"{f' ({where})' if where else ''}, proxy CPU {100 * cpu:5.1f}% "
                  f"({1e6 * cpu / max(received, 1):5.1f} us/frame)")
            if lost:
                break
            best = rate
        verdict = "ok" if best >= 20_000 else "MISSED"
        print(f"sustained without loss: {best:,d} frames/s on one core  {verdict} (target >= 20,000)")

    with running_proxy(args.proxy_cpu, True, "fifo") as (pilot, vehicle, to_pilot, _, _):
        results = latency(pilot, vehicle, to_pilot, args.seconds)
        del results["proxy COMMAND_LONG"]
        results["proxy SET_ATTITUDE_TARGET, threaded seam"] = results.pop("proxy SET_ATTITUDE_TARGET")
        print("\nlatency with the assist in the worker thread (how the co-pilot's MPC will run), microseconds")
        print_latency(results)


if __name__ == "__main__":
    main()
