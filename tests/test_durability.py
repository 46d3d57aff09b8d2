"""`kill -9` mid-flight: the tlog and the decision record lose at most a second and both read back.

A real `copilot demo --tlog --record` process with `copilot pilot` flying it over UDP; once the
pilot's commands have been recorded for a while the demo is killed with SIGKILL, and the files
it leaves are read with `mavlogdump.py` and pyarrow, then recovered by the next recorder.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pyarrow.parquet as pq
import pytest
from copilot.testing.ports import free_udp_port

from copilot.mavlink.tlog import TlogWriter, read_tlog
from copilot.skills.record import _stream_batches, recover

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def rows(stream: Path) -> int:
    return _stream_batches(stream).num_rows if stream.exists() else 0


def test_the_tlog_reaches_the_os_every_half_second_of_frames(tmp_path):
    frame = bytes(20)  # the writer does not look inside
    writer, path = TlogWriter(tmp_path / "t.tlog", flush_every=0.5), tmp_path / "t.tlog"
    on_disk = []
    for t in (100.0, 100.2, 100.4, 100.5, 100.7):
        writer.write(frame, t)
        on_disk.append(path.stat().st_size // (8 + len(frame)))
    assert on_disk == [1, 1, 1, 4, 4]  # the first write, then the one half a second later
    writer.close()
    assert path.stat().st_size // (8 + len(frame)) == 5


def test_kill_9_mid_flight_loses_at_most_a_second_of_tlog_and_records(tmp_path):
    """What was lost is measured against what the demo's API said it had just done, so a machine
    too busy to run the demo for a while (no ticks, no frames) does not count as lost."""
    port, tlog, records = free_udp_port(), tmp_path / "flight.tlog", tmp_path / "records"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("COPILOT_API_TOKEN", None)
    demo = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{port}", "--tlog", str(tlog),
         "--record", str(records), "--api", "127.0.0.1:0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    pilot = None
    try:
        said = []
        for line in demo.stdout:  # the banner names the API's port
            said.append(line)
            if "Live skills: curl " in line:
                api = line.split("curl ")[1].split("/skills")[0]
                break
        else:
            raise AssertionError("".join(said))
        pilot = subprocess.Popen(
            [sys.executable, "-m", "copilot.cli", "pilot", "--task", "C", "--connect", f"udpout:127.0.0.1:{port}",
             "--timeout", "120"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        with httpx.Client(base_url=api, timeout=10) as client:
            deadline = time.monotonic() + 120  # a generous guard: a busy machine starts slowly
            while client.get("/health").json()["decision_counts"].get("ticks", 0) < 150:  # 3 s of ticks
                assert pilot.poll() is None and time.monotonic() < deadline, "the pilot stopped before the kill"
                time.sleep(0.2)
            time.sleep(0.7)  # then kill it at some point between two flushes
            last_t = client.get("/skills").json()["t"]  # the proxy clock of its latest decision
            telemetry_age = client.get("/health").json()["telemetry_age_s"]
            last_telemetry = time.time() - telemetry_age  # the Unix time of its latest vehicle frame
        demo.send_signal(signal.SIGKILL)
        demo.wait(10)
    finally:
        for process in (demo, pilot):
            if process is not None:
                process.kill()
                process.wait(10)
        demo.stdout.close()

    (stream,) = records.glob("decisions-*.arrow")  # no Parquet: the process never closed
    table = _stream_batches(stream)
    t = table.column("t").to_pylist()
    assert len(t) >= 100 and last_t - t[-1] <= 1.0, (len(t), last_t - t[-1])
    assert any(v is not None for v in table.column("h_thrust").to_pylist())  # the pilot's commands

    stamps = [stamp for stamp, _ in read_tlog(tlog)]
    assert stamps and last_telemetry - stamps[-1] <= 1.0, stamps[-1:] and last_telemetry - stamps[-1]
    dump = subprocess.run([sys.executable, str(MAVLOGDUMP), "--format", "json", str(tlog)],
                          capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    messages = [json.loads(line) for line in dump.stdout.splitlines() if line.startswith("{")]
    assert {"SET_ATTITUDE_TARGET", "ATTITUDE", "HEARTBEAT"} <= {m["meta"]["type"] for m in messages}
    assert messages[-1]["meta"]["timestamp"] == pytest.approx(stamps[-1], abs=1e-5)  # mavlogdump reads it all

    (parquet,) = recover(records)  # what the next `copilot demo --record` does at start
    assert pq.read_table(parquet).column("t").to_pylist() == t and not stream.exists()
