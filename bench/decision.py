"""What the co-pilot costs: decision latency, added proxy latency, CPU per trainee, trainees per machine.

1. Decision latency on one core (this process pinned to one CPU, torch on one thread): a
   novice flies task C through the decision core in closed loop with the simulator
   (``sim.rollout``), in md-sc and at fixed alpha 0.5 (the MPC on every tick), once quiet and
   once with two CPU-bound processes (busy loops) running beside it; each flight once with the
   streaming classifier the co-pilot uses and once with the window classifier it replaced
   (150 ticks every 5th tick). Each part is timed where the core calls it (classifier,
   discriminators, MPC, the whole step), wall and thread CPU. Targets: step p99 <= 1.5 ms
   quiet, <= 5 ms with the hogs. The quiet flights' mean step CPU x 50 is the decision's share
   of a core per trainee.
2. Added proxy latency with the co-pilot on: ``copilot proxy`` in its own process pinned to one
   CPU; this process plays the vehicle (telemetry at 50 Hz, armed, OFFBOARD, at the task's
   start and then 1.5 m above it, so a session runs) and a 50 Hz pilot, and times each SET_ATTITUDE_TARGET pilot -> vehicle,
   against direct UDP, with ``--mode fixed:0.5`` (every frame blended) and ``--mode nsc``
   (pass-through). Target p99 <= 6 ms added. The proxy's CPU share over the run is the CPU per
   trainee (target <= 3% of a core).
3. ``--trainees 1,2,4,8,16``: that many ``copilot demo`` (sim + proxy + co-pilot) each flown by a
   ``copilot pilot`` (expert-1, whose session starts by itself) on task C; over ``--fly`` seconds
   of flight a trainee missed ticks when its co-pilot stepped fewer than 50 times a second, and
   late ones when a step overran its budget (both from its ``/health``). Target: 8 with <= 0.5%.

    .venv/bin/python bench/decision.py [--seconds 10] [--trainees 1,2,4,8,16 --fly 30] [--bundle PATH]

The figures are kept in docs/figures/decision.md (``bench/figures.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import subprocess
import sys
import threading
import time
from collections import defaultdict

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import Figures  # noqa: E402  (bench/figures.py)
from proxy import cpu_seconds, free_port, one_way_us, udp_socket  # noqa: E402  (bench/proxy.py)

OFFBOARD = 6 << 16


def percentiles(ms) -> str:
    p50, p99 = np.percentile(ms, [50, 99])
    return f"p50 {p50:6.3f}  p99 {p99:6.3f}"


def timed(wall: list, cpu: list, fn):
    """``fn`` recording each call's wall and thread-CPU milliseconds."""
    def wrapper(*args):
        w, c = time.perf_counter(), time.thread_time()
        try:
            return fn(*args)
        finally:
            wall.append(1e3 * (time.perf_counter() - w))
            cpu.append(1e3 * (time.thread_time() - c))
    return wrapper


@contextlib.contextmanager
def hogs(count: int):
    """``count`` CPU-bound processes (busy loops) on this machine's CPUs while the block runs."""
    processes = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        time.sleep(0.5)  # let them start spinning
        yield
    finally:
        for process in processes:
            process.kill()
            process.wait()


def fly(bundle, mode: str, classifier: str, ticks: int) -> tuple[dict, dict]:
    """One task-C flight of novice-2 through a decision core; per part, (wall ms, CPU ms) per call."""
    from copilot.conventions import DT
    from copilot.skills.decision import DecisionConfig, DecisionCore
    from copilot.skills.window import WindowClassifier
    from sim.pilots import Pilots
    from sim.profile_files import get_profile
    from sim.rollout import rollout, start_state
    from sim.tasks import get_task

    task, config = get_task("C"), DecisionConfig(mode=mode)
    core = DecisionCore(bundle, config, classifier=WindowClassifier(bundle, config.min_window)
                        if classifier == "window" else None)
    core.warm_up()
    wall, cpu = defaultdict(list), defaultdict(list)
    core.classifier.push = timed(wall["classifier"], cpu["classifier"], core.classifier.push)
    bundle.score_rows = timed(wall["discriminators"], cpu["discriminators"], bundle.score_rows)
    for mpc in core.mpcs.values():
        mpc.solve = timed(wall["MPC"], cpu["MPC"], mpc.solve)
    core.start_session("C", immediate=True)
    pilots = Pilots([get_profile("novice-2")], task, np.random.default_rng(0))
    step = timed(wall["whole step"], cpu["whole step"], core.step)

    def copilot(k, x):
        u_h = pilots.command(x, k)
        d = step(k * DT, x[0], u_h[0])
        return u_h if d.u is None else d.u[None]

    try:
        rollout(start_state(task), copilot, min(ticks, len(task)))
    finally:
        del bundle.score_rows
    return wall, cpu


def decision_latency(ticks: int, bundle_path) -> None:
    import torch

    from copilot.skills.bundle import load_bundle

    torch.set_num_threads(1)
    bundle = load_bundle(bundle_path)
    print(f"\ndecision step, novice-2 on task C ({ticks} ticks), this process on one CPU, torch on one thread; "
          f"ms per call (wall; cpu: thread CPU); streaming classifier (the co-pilot's) and the window "
          f"classifier (150 ticks every 5th, as before) in the same run")
    share = {}
    for load, count in (("quiet", 0), ("two CPU hogs beside it", 2)):
        with hogs(count):
            for mode in ("md-sc", "fixed:0.5"):
                print(f"  {load}, mode {mode} ({'MPC on assisted ticks' if mode == 'md-sc' else 'MPC every tick'})")
                for classifier in ("streaming", "window"):
                    wall, cpu = fly(bundle, mode, classifier, ticks)
                    for part in ("classifier", "discriminators", "MPC", "whole step"):
                        if wall[part]:
                            print(f"    {classifier:9s} {part:14s} wall {percentiles(wall[part])}   "
                                  f"cpu {percentiles(cpu[part])}  (n={len(wall[part])})")
                    p99, target = np.percentile(wall["whole step"], 99), 1.5 if count == 0 else 5.0
                    print(f"    {classifier:9s} step p99 {p99:.2f} ms  {'ok' if p99 <= target else 'MISSED'} "
                          f"(target <= {target} ms)")
                    if count == 0:
                        share[mode, classifier] = 50 * np.mean(cpu["whole step"]) / 1e3
    print("  decision CPU per trainee at 50 Hz (mean step CPU x 50, quiet): " + "; ".join(
        f"{mode} {classifier} {100 * v:.1f}%" for (mode, classifier), v in share.items())
          + " of a core (target <= 3% for the whole co-pilot: see the proxy's share below)")


def bundle_args(bundle_path) -> list[str]:
    return [] if bundle_path is None else ["--bundle", str(bundle_path)]


def start_copilot(pilot_port: int, vehicle_port: int, cpu: int, mode: str, bundle_path) -> subprocess.Popen:
    command = [sys.executable, "-m", "copilot.cli", "proxy", "--vehicle", f"udpin:127.0.0.1:{vehicle_port}",
               "--pilot", f"udpin:127.0.0.1:{pilot_port}", "--mode", mode, "--task", "C", "--api", "127.0.0.1:0",
               "--stats-every", "0", *bundle_args(bundle_path)]
    return subprocess.Popen(["taskset", "-c", str(cpu), *command], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def proxy_latency(seconds: float, cpu: int, bundle_path) -> None:
    from pymavlink.dialects.v20 import all as mavlink2

    from copilot.skills.bundle import load_bundle

    start = load_bundle(bundle_path).expert["C"].mean[0]
    print(f"\nadded latency pilot -> vehicle at 50 Hz, co-pilot process on CPU {cpu}, microseconds")
    for mode in ("nsc", "fixed:0.5"):
        pilot_port, vehicle_port = free_port(), free_port()
        process = start_copilot(pilot_port, vehicle_port, cpu, mode, bundle_path)
        pilot, vehicle = udp_socket(), udp_socket()
        stop = threading.Event()

        def telemetry(stop=stop, vehicle=vehicle, vehicle_port=vehicle_port):
            car = mavlink2.MAVLink(None, 1, 1)
            k = 0
            while not stop.is_set():
                p = start if k < 60 else start - [0.0, 0.0, 1.5]  # at rest at the start, then away
                vehicle.sendto(car.local_position_ned_encode(k * 20, *p, 0, 0, 0).pack(car)
                               + car.attitude_encode(k * 20, 0, 0, 0, 0, 0, 0).pack(car)
                               + car.heartbeat_encode(2, 12, 129, OFFBOARD, 4).pack(car), ("127.0.0.1", vehicle_port))
                k += 1
                time.sleep(0.02)

        sender = threading.Thread(target=telemetry, daemon=True)
        sender.start()
        pm = mavlink2.MAVLink(None, 255, 190)
        time.sleep(8.0)  # the co-pilot loads its bundle and learns both peers
        cpu0, wall0 = cpu_seconds(process.pid), time.perf_counter()
        samples = {"direct": [], "co-pilot": []}
        next_tick = time.perf_counter()
        for k in range(int(seconds * 50)):
            frame = pm.set_attitude_target_encode(k, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(pm)
            samples["direct"].append(one_way_us(pilot, frame, vehicle.getsockname(), vehicle))
            try:
                samples["co-pilot"].append(one_way_us(pilot, frame, ("127.0.0.1", pilot_port), vehicle))
            except TimeoutError:
                pass
            next_tick += 0.02
            time.sleep(max(0.0, next_tick - time.perf_counter()))
        share = (cpu_seconds(process.pid) - cpu0) / (time.perf_counter() - wall0)
        stop.set()
        process.terminate()
        process.wait(10)
        pilot.close()
        vehicle.close()
        direct, through = (np.array(samples[k][10:]) for k in ("direct", "co-pilot"))
        added = np.percentile(through, [50, 99]) - np.percentile(direct, [50, 99])
        print(f"  --mode {mode:10s} through p50 {np.percentile(through, 50):6.0f} p99 {np.percentile(through, 99):6.0f}"
              f"  added p50 {added[0]:6.0f} p99 {added[1]:6.0f}  {'ok' if added[1] <= 6000 else 'MISSED'} "
              f"(target <= 6000); CPU {100 * share:4.1f}% of a core {'ok' if share <= 0.03 else 'MISSED'} "
              f"(target <= 3%); {len(through)}/{len(direct)} arrived")


def health(url: str) -> dict:
    import httpx

    return httpx.get(url + "/health", timeout=5).json()


def trainees(counts: list[int], fly: float, bundle_path) -> None:
    print(f"\ntrainees on this machine ({os.cpu_count()} CPUs), each a `copilot demo` (sim + proxy + co-pilot, "
          f"md-sc) flown by a `copilot pilot` (expert-1, task C: an expert's session starts by itself, so the "
          f"MPC runs); {fly:.0f} s measured in flight")
    for n in counts:
        ports = [free_port() for _ in range(n)]
        demos = [subprocess.Popen([sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{port}",
                                   "--api", "127.0.0.1:0", "--stats-every", "0", "--progress-db", "off",
                                   *bundle_args(bundle_path)],
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) for port in ports]
        urls = []
        for demo in demos:  # the banner says where each API listens
            while not (match := re.search(r"curl (http://\S+)/skills", line := demo.stdout.readline())):
                if not line:
                    raise SystemExit("a copilot demo exited before it printed its banner")
            urls.append(match.group(1))
        pilots = [subprocess.Popen([sys.executable, "-m", "copilot.cli", "pilot", "--profile", "expert-1", "--task",
                                    "C", "--connect", f"udpout:127.0.0.1:{port}"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for port in ports]
        time.sleep(16.0)  # take-off and the hold at the start
        before, t0 = [health(u) for u in urls], time.monotonic()
        time.sleep(fly)
        after, t1 = [health(u) for u in urls], time.monotonic()
        for process in (*pilots, *demos):
            process.terminate()
            process.wait(10)
        expected = 50 * (t1 - t0)
        missed, late = [], []
        for b, a in zip(before, after):
            ticks = a["decision_counts"].get("ticks", 0) - b["decision_counts"].get("ticks", 0)
            missed.append(max(0, round(expected - ticks)))
            late.append(a["fallbacks"].get("late", 0) - b["fallbacks"].get("late", 0))
        worst = max(m + x for m, x in zip(missed, late)) / expected
        ok = worst <= 0.005  # the target; a tick or two is the two processes' clocks, read 5 ms apart
        print(f"  {n:2d} trainee(s) of {expected:.0f} ticks each: missed {missed}  late {late}  "
              f"worst {100 * worst:.1f}%  {'ok' if ok else 'MISSED'} (target <= 0.5%)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each latency run (default: 10 s)")
    parser.add_argument("--ticks", type=int, default=2000, help="ticks of the decision-latency flight (default: 2000)")
    parser.add_argument("--cpu", type=int, default=0, help="CPU for the measured process (default: 0)")
    parser.add_argument("--trainees", default="", help="comma-separated trainee counts to try, e.g. 1,2,4,8")
    parser.add_argument("--fly", type=float, default=30.0, help="seconds each trainee flies (default: 30)")
    parser.add_argument("--bundle", default=None, help="model bundle folder (default: the shipped one)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (other jobs share them: p99s are upper bounds)")
    mine = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {args.cpu})
    decision_latency(args.ticks, args.bundle)
    os.sched_setaffinity(0, (mine - {args.cpu}) or mine)
    proxy_latency(args.seconds, args.cpu, args.bundle)
    if args.trainees:
        os.sched_setaffinity(0, mine)
        trainees([int(n) for n in args.trainees.split(",")], args.fly, args.bundle)


if __name__ == "__main__":
    with Figures("decision"):
        main()
