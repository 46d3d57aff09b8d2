"""CPU cost of flying from sticks: the stick arithmetic, and a vehicle tick per mode against OFFBOARD.

Figures, measured in the same run (thread CPU time, so other load on the machine does not count):

1. ``decode_stabilized`` + ``encode_stabilized`` and the ALTCTL pair, per call (what the co-pilot
   pays per MANUAL_CONTROL frame);
2. one sans-IO ``Vehicle`` tick hovering in OFFBOARD (the baseline: a SET_ATTITUDE_TARGET per
   tick), then in STABILIZED, ALTCTL and POSCTL (a MANUAL_CONTROL every other tick, QGroundControl's
   25 Hz), each with its ratio to the baseline.

    .venv/bin/python bench/manual_modes.py [--seconds 1]
"""

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.sticks import (
    StickParams,
    Sticks,
    decode_altitude,
    decode_stabilized,
    encode_altitude,
    encode_stabilized,
)
from copilot.rotations import quaternion_from_euler
from sim.dynamics import DT
from sim.vehicle import FlightMode, Vehicle

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from vehicle_cpu import per_call_seconds  # bench/vehicle_cpu.py

REPO = Path(__file__).resolve().parents[1]


def flying_vehicle(mode: FlightMode):
    """A vehicle flown up to 5 m in ``mode`` over MAVLink, and the per-tick call that keeps it hovering."""
    vehicle, mav = Vehicle(), mavlink.MAVLink(None, 255, 190)
    manual = mode is not FlightMode.OFFBOARD
    clock = {"now": 0.0, "tick": 0}

    def command(*args) -> None:
        vehicle.receive(mav.command_long_encode(1, 1, *args, *[0.0] * (8 - len(args) + 1)).pack(mav), clock["now"])

    def pilot(throttle: float) -> bytes:
        if manual:
            return mav.manual_control_encode(1, 0, 0, round(throttle * 1000), 0, 0).pack(mav)
        q = quaternion_from_euler(0.0, 0.0, 0.0)
        return mav.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, throttle).pack(mav)

    def tick(frame: bytes) -> None:
        if not manual or clock["tick"] % 2 == 0:  # sticks at 25 Hz, setpoints at 50 Hz
            vehicle.receive(frame, clock["now"])
        clock["now"] = round(clock["now"] + DT, 9)
        clock["tick"] += 1
        vehicle.advance(clock["now"])
        vehicle.frames_to_send()
        vehicle.events_to_handle()

    for _ in range(10):
        tick(pilot(0.0))
    command(mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *mode.value)
    command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1)
    while -vehicle.x[2] < 5.0:
        tick(pilot(0.8 if manual else 0.6))
    hover = pilot(0.5)
    for _ in range(100):
        tick(hover)
    assert vehicle.mode is mode and vehicle.armed and not vehicle.landed, (vehicle.mode, vehicle.armed)
    return lambda: tick(hover)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="CPU seconds per figure")
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                            check=False).stdout
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  commit {commit.strip()}  "
          f"{platform.processor() or platform.machine()}  python {platform.python_version()}")

    params, sticks = StickParams(), Sticks(roll=0.3, pitch=-0.5, yaw=0.2, throttle=0.1)
    pairs = {
        "stabilized decode+encode": lambda: encode_stabilized(decode_stabilized(sticks, params), params),
        "altitude decode+encode": lambda: encode_altitude(decode_altitude(sticks, params), params),
    }
    for name, call in pairs.items():
        print(f"{name:28s} {per_call_seconds(call, args.seconds) * 1e6:7.1f} us per call")

    baseline = None
    for mode in (FlightMode.OFFBOARD, FlightMode.STABILIZED, FlightMode.ALTCTL, FlightMode.POSCTL):
        cost = per_call_seconds(flying_vehicle(mode), args.seconds)
        baseline = baseline or cost
        print(f"vehicle tick in {mode.name:10s}  {cost * 1e6:7.1f} us  x{cost / baseline:4.2f} of OFFBOARD  "
              f"({cost / DT * 100:.2f}% of a core at 50 Hz)")


if __name__ == "__main__":
    main()
