"""How long ``copilot demo`` takes to start, and how much memory it holds.

In fresh processes: ``import torch`` and ``import numpy, scipy`` alone (what a process pays
before it runs anything); then ``copilot demo`` (sim + proxy + co-pilot, md-sc, task C) with a
``copilot pilot`` (novice-2, starting the session clock through the API as the task begins)
launched once its banner shows. Timed from the demo's launch: its banner (bundle loaded, API
up), its first decision step (``/health``) and its first assisted tick (``/skills``: alpha < 1;
this includes the pilot's take-off and its flight to the task's start, about 15 s of flying).
The demo's resident memory (VmRSS, and its peak VmHWM) is read once it assists.

    .venv/bin/python bench/startup.py [--bundle PATH] [--timeout 240]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time

import httpx

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from proxy import free_port  # noqa: E402  (bench/proxy.py)


def import_seconds(statement: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", statement], check=True)
    return time.perf_counter() - start


def memory_mb(pid: int) -> dict[str, float]:
    with open(f"/proc/{pid}/status") as status:
        fields = dict(line.split(":", 1) for line in status)
    return {key: int(fields[key].split()[0]) / 1024 for key in ("VmRSS", "VmHWM")}


def demo_startup(bundle_path, timeout: float) -> None:
    port = free_port()
    extra = [] if bundle_path is None else ["--bundle", str(bundle_path)]
    start = time.perf_counter()
    demo = subprocess.Popen([sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{port}",
                             "--api", "127.0.0.1:0", "--stats-every", "0", "--progress-db", "off", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    marks: dict[str, float] = {}
    pilot = None
    try:
        while not (match := re.search(r"curl (http://\S+)/skills", line := demo.stdout.readline())):
            if not line:
                raise SystemExit("copilot demo exited before it printed its banner")
        marks["banner (bundle loaded, API up)"] = time.perf_counter() - start
        url, memory = match.group(1), None
        pilot = subprocess.Popen([sys.executable, "-m", "copilot.cli", "pilot", "--profile", "novice-2", "--task",
                                  "C", "--connect", f"udpout:127.0.0.1:{port}", "--copilot-api", url],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with httpx.Client(timeout=5) as client:
            while time.perf_counter() - start < timeout and memory is None:
                if "first decision step" not in marks and client.get(url + "/health").json()[
                        "decision_counts"].get("ticks", 0) > 0:
                    marks["first decision step"] = time.perf_counter() - start
                if client.get(url + "/skills").json()["alpha"] < 1.0:
                    marks["first assisted tick (after take-off and the flight to the start)"] = (
                        time.perf_counter() - start)
                    memory = memory_mb(demo.pid)
                time.sleep(0.02)
    finally:
        for process in (p for p in (pilot, demo) if p is not None):
            process.terminate()
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    print("copilot demo, from launch (novice-2 flying task C):")
    for name, seconds in marks.items():
        print(f"  {name:68s} {seconds:6.2f} s")
    if memory is None:
        print(f"  no assisted tick within {timeout:.0f} s")
    else:
        print(f"  resident memory once assisting: VmRSS {memory['VmRSS']:.0f} MB, peak VmHWM {memory['VmHWM']:.0f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bundle", default=None, help="model bundle folder (default: the shipped one)")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds to wait for assistance (default: 240)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (other jobs share them)")
    for statement in ("import torch", "import numpy, scipy"):
        print(f"  python -c '{statement}': {import_seconds(statement):.2f} s")
    demo_startup(args.bundle, args.timeout)


if __name__ == "__main__":
    main()
