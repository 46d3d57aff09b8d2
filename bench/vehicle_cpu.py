"""CPU share of the simulated vehicle at 50 Hz real time (target: < 5% of a core).

Four figures, cheapest first, measured in the same run:

1. the floor: a bare Python process whose asyncio loop wakes at 50 Hz and does nothing;
2. the dynamics step alone, times 50 Hz;
3. one sans-IO ``Vehicle`` tick (dynamics, autopilot, telemetry encoding), times 50 Hz;
4. the real thing: a ``copilot sim`` process on UDP flying in OFFBOARD, with this script
   streaming SET_ATTITUDE_TARGET at 50 Hz and reading all its telemetry; its process CPU
   time (from /proc) over wall time.

    .venv/bin/python bench/vehicle_cpu.py [--seconds 5]
"""

import argparse
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from sim.dynamics import DT, MultirotorParams, hover_state, step
from copilot.rotations import quaternion_from_euler
from sim.vehicle import Vehicle

from figures import Figures  # bench/figures.py: the printed figures, kept for the docs

REPO = Path(__file__).resolve().parents[1]


def per_call_seconds(call, seconds: float = 1.0) -> float:
    """CPU seconds per call (thread CPU time, so other load on the machine does not count)."""
    count, start = 0, time.thread_time()
    while (elapsed := time.thread_time() - start) < seconds:
        for _ in range(50):
            call()
        count += 50
    return elapsed / count


def dynamics_step_cost() -> float:
    x, u = hover_state(1, altitude=10.0), [[0.0, 0.0, 0.0, MultirotorParams().hover_thrust]]
    return per_call_seconds(lambda: step(x, u, DT))


def vehicle_tick_cost() -> float:
    vehicle = Vehicle()
    vehicle.armed = True

    def tick():
        vehicle.advance(vehicle.time + DT)
        vehicle.frames_to_send()

    return per_call_seconds(tick)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


IDLE_LOOP = """
import asyncio
async def main():
    while True:
        await asyncio.sleep(0.02)
asyncio.run(main())
"""


def idle_loop_share(seconds: float) -> float:
    """CPU share of a process that only wakes its asyncio loop at 50 Hz."""
    process = subprocess.Popen([sys.executable, "-c", IDLE_LOOP])
    try:
        time.sleep(0.5)
        cpu0, wall0 = cpu_seconds(process.pid), time.monotonic()
        time.sleep(seconds)
        return (cpu_seconds(process.pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        process.terminate()
        process.wait(timeout=10)


def endpoint_share(seconds: float) -> tuple[float, float]:
    """CPU share of a ``copilot sim`` process in a 50 Hz offboard flight, and its frames/s."""
    sim = subprocess.Popen([sys.executable, "-m", "copilot.cli", "sim", "--link", "udpin:127.0.0.1:0"],
                           cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        while not (match := re.search(r"listening on udpin:[\d.]+:(\d+)", sim.stderr.readline())):
            pass
        pilot = mavutil.mavlink_connection(f"udpout:127.0.0.1:{match.group(1)}", source_system=255)
        pilot.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        pilot.wait_heartbeat(timeout=10)
        q = quaternion_from_euler(math.radians(5.0), 0.0, 0.0)

        def stream(duration: float) -> int:
            frames, next_send, end = 0, time.monotonic(), time.monotonic() + duration
            while time.monotonic() < end:
                pilot.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, 0.52)
                next_send += DT
                while (msg := pilot.recv_match(blocking=True, timeout=max(next_send - time.monotonic(), 0))):
                    frames += msg.get_type() != "BAD_DATA"
            return frames

        stream(0.5)
        pilot.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        pilot.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        stream(1.0)  # climbing and drifting sideways, telemetry streaming
        cpu0, wall0 = cpu_seconds(sim.pid), time.monotonic()
        frames = stream(seconds)
        cpu, wall = cpu_seconds(sim.pid) - cpu0, time.monotonic() - wall0
        pilot.close()
        return cpu / wall, frames / wall
    finally:
        sim.terminate()
        sim.wait(timeout=10)
        sim.stderr.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring window of the endpoint (default: 5)")
    args = parser.parse_args()
    floor = idle_loop_share(args.seconds)
    step_share = dynamics_step_cost() / DT
    tick_share = vehicle_tick_cost() / DT
    share, frames = endpoint_share(args.seconds)
    print(f"bare asyncio loop at 50 Hz      {100 * floor:6.2f}% of a core  (the floor)")
    print(f"dynamics step at 50 Hz          {100 * step_share:6.2f}% of a core")
    print(f"Vehicle tick (sans-IO) at 50 Hz {100 * tick_share:6.2f}% of a core  "
          f"({tick_share / step_share:.1f}x the step)")
    print(f"copilot sim process, UDP, OFFBOARD at 50 Hz: {100 * share:6.2f}% of a core  (target < 5%), "
          f"{frames:.0f} frames/s out, {share / step_share:.1f}x the step")


if __name__ == "__main__":
    with Figures("vehicle_cpu"):
        main()
