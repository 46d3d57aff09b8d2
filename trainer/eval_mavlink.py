"""The shipped system is the evaluated one: one run flown over MAVLink, compared with the offline rollout.

``copilot eval --over-mavlink`` starts ``copilot demo`` (the simulator, the proxy, the co-pilot
under md-sc and its API, recording every decision) and flies ``copilot pilot`` through it over
UDP on 127.0.0.1, in real time: the proxy steps the decision core on its 50 Hz clock, so a
lockstep simulator would run ahead of it. The pilot starts the session's clock over the API
the moment it begins the task (``copilot pilot --copilot-api``), so the co-pilot's tick k is
the pilot's. The decision record gives, per designed sub-skill of the ticks k, the position RMSE
and the mean alpha; the offline :func:`trainer.eval_campaign.fly_job` of the same profile and
task gives them for ``runs`` seeds, each started from the state the MAVLink flight had at its
tick 0 (a pilot weak at hover drifts metres during its takeoff). The pilot's noise over MAVLink
is another draw (its session has its own generator and flies a takeoff first), and online
the window already holds the takeoff when the clock starts while offline it starts empty
(alpha 1 for its first second, the scores still warming), so the comparison is loose:
each MAVLink figure must lie within ``TOLERANCE`` of the offline mean, a share of that mean
plus an absolute floor. Measured (uneven-3, task A, 4 offline seeds, at 2x; docs/evaluation.md):
hover RMSE 0.18 m over MAVLink against 0.31 +- 0.06 m offline, mean alpha 0.35 against
0.40 +- 0.07; strafe 0.11 against 0.10 +- 0.01 m, alpha 0.63 against 0.80 +- 0.02.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from copilot.skills.record import STATE
from sim.profile_files import get_profile
from sim.tasks import get_task
from trainer.eval_campaign import Job, fly_job
from trainer.eval_report import by_subskill

__all__ = ["TOLERANCE", "Comparison", "compare_over_mavlink", "fly_through_demo"]

TOLERANCE = {"rmse": (0.5, 0.25), "alpha": (0.5, 0.25)}
"""(share of the offline mean, absolute floor) a MAVLink figure may stray from the offline mean."""


@dataclass(frozen=True)
class Comparison:
    """Per sub-skill: the MAVLink run's figure, the offline mean and std, and whether it is within tolerance."""

    rows: dict[str, dict[str, tuple[float, float, float, bool]]]  # sub-skill -> "rmse"/"alpha" -> (...)

    @property
    def ok(self) -> bool:
        return all(cell[3] for row in self.rows.values() for cell in row.values())

    def table(self) -> str:
        lines = ["| sub-skill | RMSE over MAVLink, m | offline, m | alpha over MAVLink | offline | within |",
                 "|---|---|---|---|---|---|"]
        for s, row in self.rows.items():
            r, a = row["rmse"], row["alpha"]
            lines.append(f"| {s} | {r[0]:.2f} | {r[1]:.2f} +- {r[2]:.2f} | {a[0]:.2f} | {a[1]:.2f} +- {a[2]:.2f} "
                         f"| {'yes' if r[3] and a[3] else 'NO'} |")
        return "\n".join(lines)


def _free_port(kind: int) -> int:
    import socket

    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_until_up(demo: subprocess.Popen, api: str, seconds: float = 120.0) -> None:
    """Until the demo's API answers, which it does once its links and its simulator are up: a pilot
    started before gives up after 10 s without a vehicle, and a busy machine starts the demo slower."""
    deadline = time.monotonic() + seconds
    while True:
        try:
            urllib.request.urlopen(f"{api}/health", timeout=1.0).close()
            return
        except OSError:
            if demo.poll() is not None:
                raise RuntimeError("copilot demo stopped:\n" + demo.stderr.read()[-2000:]) from None
            if time.monotonic() > deadline:
                raise RuntimeError(f"copilot demo did not answer within {seconds:g} s") from None
            time.sleep(0.2)


def fly_through_demo(profile: str, task: str, folder: Path, timeout: float, pilot_options: tuple[str, ...] = (),
                     demo_options: tuple[str, ...] = ()) -> tuple[Path, str]:
    """Fly the run over MAVLink: the decision record's Parquet file and the pilot's output."""
    import socket

    udp, api = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    copilot = [sys.executable, "-m", "copilot.cli"]
    demo = subprocess.Popen(copilot + ["demo", "--mode", "md-sc", "--task", task, "--pilot", f"udpout:127.0.0.1:{udp}",
                                       "--api", f"127.0.0.1:{api}", "--record", str(folder), "--stats-every", "0",
                                       *demo_options],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_until_up(demo, f"http://127.0.0.1:{api}")
        pilot = subprocess.Popen(copilot + ["pilot", "--profile", profile, "--task", task, "--connect",
                                            f"udpin:127.0.0.1:{udp}", "--timeout", str(timeout),
                                            "--copilot-api", f"http://127.0.0.1:{api}", *pilot_options],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        log = list(pilot.stdout)
        pilot.stdout.close()
        if pilot.wait(timeout=30) != 0:
            raise RuntimeError("copilot pilot failed:\n" + "".join(log[-20:]))
    finally:
        demo.send_signal(signal.SIGINT)
        try:
            demo_log = demo.communicate(timeout=30)[1]
        except subprocess.TimeoutExpired:  # never left running
            demo.kill()
            demo_log = demo.communicate()[1]
    records = sorted(folder.glob("decisions-*.parquet"))
    if not records:
        raise RuntimeError("copilot demo wrote no decision record:\n" + demo_log[-2000:])
    return records[-1], "".join(log)


def compare_over_mavlink(profile: str = "uneven-3", task_name: str = "A", runs: int = 5, bundle=None,
                         timeout: float = 240.0, speed: float = 1.0) -> Comparison:
    """Fly ``profile`` on ``task_name`` over MAVLink (``copilot demo --speed speed``) and offline ``runs``
    times; compare per sub-skill."""
    from copilot.skills.bundle import load_bundle

    task = get_task(task_name)
    with tempfile.TemporaryDirectory() as folder:
        demo = ("--speed", str(speed)) + (("--bundle", str(bundle)) if bundle is not None else ())
        record = fly_through_demo(profile, task_name, Path(folder), timeout, demo_options=demo)[0]
        table = pq.read_table(record).to_pydict()
    k = np.array([v if v is not None else -1 for v in table["k"]])
    flying = k >= 0
    state = np.column_stack([np.array(table[c], dtype=float)[flying] for c in STATE])
    position, ks = state[:, :3], k[flying]
    online = by_subskill(task.subskill[ks], np.linalg.norm(position - task.position[ks], axis=1),
                         np.array(table["alpha"], dtype=float)[flying])
    bundle = load_bundle(bundle)
    offline = [fly_job(Job("uneven", get_profile(profile), task_name, run, ("md-sc",)), bundle, state[0])[0]
               for run in range(runs)]
    per_run = [by_subskill(task.subskill, r.error, r.alpha) for r in offline]
    rows = {}
    for s, (rmse, alpha) in online.items():
        row = {}
        for name, value, column in (("rmse", rmse, 0), ("alpha", alpha, 1)):
            values = np.array([p[s][column] for p in per_run])
            share, floor = TOLERANCE[name]
            row[name] = (value, float(values.mean()), float(values.std()),
                         bool(abs(value - values.mean()) <= share * values.mean() + floor))
        rows[s] = row
    return Comparison(rows)
