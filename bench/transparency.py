"""Byte for byte through the co-pilot's announcements: `copilot proxy` as a black box.

`copilot proxy --mode md-sc` (the shipped bundle, no session) runs in its own process; this
process plays the vehicle (ATTITUDE and LOCAL_POSITION_NED at 50 Hz, a HEARTBEAT a second) and a
pilot (a level-hover SET_ATTITUDE_TARGET at 50 Hz, a HEARTBEAT a second) on UDP 127.0.0.1.
Once its window holds a second of commands the co-pilot names a sub-skill and announces it
(STATUSTEXT). The bench counts, per direction, the frames that arrived byte-identical to what
was sent, before and after the first announcement, and the frames the co-pilot added.

    .venv/bin/python bench/transparency.py [--seconds 12]
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime, timezone

from pymavlink.dialects.v20 import common

from copilot.mavlink.framing import Frame, FrameParser

STATUSTEXT = 253


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    return sock


def free_port() -> int:
    with udp_socket() as sock:
        return sock.getsockname()[1]


def collect(sock: socket.socket, into: list[Frame], stop: threading.Event) -> None:
    parser = FrameParser(datagram=True)
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        into += [f for f in parser.feed(data) if isinstance(f, Frame)]


def identical(frames: list[Frame], sent: set[bytes]) -> str:
    return f"{sum(f.raw in sent for f in frames)} / {len(frames)}" if frames else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=12.0, help="seconds of streaming after start-up")
    args = parser.parse_args()
    pilot_port, vehicle_port = free_port(), free_port()
    proxy = subprocess.Popen([sys.executable, "-m", "copilot.cli", "proxy", "--mode", "md-sc", "--api", "127.0.0.1:0",
                              "--vehicle", f"udpin:127.0.0.1:{vehicle_port}", "--pilot", f"udpin:127.0.0.1:{pilot_port}",
                              "--stats-every", "0", "--progress-db", "off"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    vehicle, pilot = udp_socket(), udp_socket()
    to_pilot, to_vehicle = ("127.0.0.1", pilot_port), ("127.0.0.1", vehicle_port)
    autopilot, gcs = common.MAVLink(None, 1, 1), common.MAVLink(None, 255, 190)
    sent = {"vehicle": [], "pilot": []}

    def send(sock, to, mav, msg, side) -> None:
        raw = msg.pack(mav)
        sent[side].append(raw)
        sock.sendto(raw, to)

    try:
        pilot.settimeout(0.2)
        deadline = time.monotonic() + 60
        while True:  # until the proxy is up and knows both peers
            send(vehicle, to_vehicle, autopilot, common.MAVLink_heartbeat_message(2, 12, 128, 6 << 16, 4, 3), "vehicle")
            send(pilot, to_pilot, gcs, common.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), "pilot")
            try:
                if pilot.recv(65536):
                    break
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise SystemExit("copilot proxy did not come up") from None
        got = {"vehicle": [], "pilot": []}
        stop = threading.Event()
        readers = [threading.Thread(target=collect, args=(sock, got[side], stop))
                   for sock, side in ((vehicle, "vehicle"), (pilot, "pilot"))]
        for reader in readers:
            reader.start()
        start = time.monotonic()
        for k in range(int(args.seconds * 50)):
            ms = int((time.monotonic() - start) * 1000)
            send(vehicle, to_vehicle, autopilot, common.MAVLink_attitude_message(ms, 0, 0, 0.3, 0, 0, 0), "vehicle")
            send(vehicle, to_vehicle, autopilot,
                 common.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -3.0, 0, 0, 0), "vehicle")
            send(pilot, to_pilot, gcs, common.MAVLink_set_attitude_target_message(
                ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5), "pilot")
            if k % 50 == 0:
                send(vehicle, to_vehicle, autopilot,
                     common.MAVLink_heartbeat_message(2, 12, 128, 6 << 16, 4, 3), "vehicle")
                send(pilot, to_pilot, gcs, common.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), "pilot")
            time.sleep(max(0.0, start + (k + 1) * 0.02 - time.monotonic()))
        time.sleep(0.5)
        stop.set()
        for reader in readers:
            reader.join()
    finally:
        proxy.terminate()
        proxy.wait(10)
        vehicle.close()
        pilot.close()

    at_pilot, at_vehicle = got["pilot"], got["vehicle"]
    said = [i for i, f in enumerate(at_pilot) if f.msgid == STATUSTEXT and f.raw not in set(sent["vehicle"])]
    first = said[0] if said else len(at_pilot)
    telemetry = [(i, f) for i, f in enumerate(at_pilot) if (f.sysid, f.compid) == (1, 1)]
    before = [f for i, f in telemetry if i < first]
    after = [f for i, f in telemetry if i > first]
    added = [f for f in at_pilot + at_vehicle if (f.sysid, f.compid) not in ((1, 1), (255, 190))]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {commit}, {platform.node()} ({os.cpu_count()} CPUs), "
          f"{len(sent['vehicle'])} vehicle and {len(sent['pilot'])} pilot frames over {args.seconds:g} s")
    print(f"announcements (STATUSTEXT) the pilot got: {len(said)}")
    print(f"vehicle -> pilot, byte-identical before the first: {identical(before, set(sent['vehicle']))}")
    print(f"vehicle -> pilot, byte-identical after it:         {identical(after, set(sent['vehicle']))}")
    from_pilot = [f for f in at_vehicle if (f.sysid, f.compid) == (255, 190)]
    print(f"pilot -> vehicle, byte-identical:                  {identical(from_pilot, set(sent['pilot']))}")
    ids = sorted({(f.sysid, f.compid) for f in added})
    print(f"frames the co-pilot added: {len(added)} from {ids or '-'} "
          f"({', '.join(sorted({common.mavlink_map[f.msgid].msgname for f in added})) or '-'})")


if __name__ == "__main__":
    main()
