"""The whole co-pilot service for one test: simulator, proxy, co-pilot and API on free ports, in a folder of its own.

``CopilotService(folder, ServiceOptions(...))`` runs what ``copilot demo`` runs, either in the
test's process (a thread with its own loop, ``copilot.testing.inprocess``) or as the
``copilot demo`` command itself (``in_process=False``). Every port is picked by the kernel (in
process: bound as port 0; as a command: a port free just before), every file lies in
``folder``, and the progress store is off unless asked for, so tests run side by side (pytest-xdist)
and leave nothing behind. The tlog (``flight.tlog``) and the decision record (``record/``) are
always written: ``run_between`` reads a flight's slice of them back as a ``Run``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from copilot.testing.client import ApiClient
from copilot.testing.ports import free_tcp_port, free_udp_port
from copilot.testing.processes import stop

__all__ = ["CopilotService", "ServiceOptions"]

START_S = 60.0  # s for `copilot demo` to answer /health on a loaded CI machine
FLUSH_WAIT_S = 5.0  # s to wait for the recordings to reach past a flight's end (each flushes every 0.5 s)


@dataclass(frozen=True)
class ServiceOptions:
    """What ``copilot demo`` takes, for a test (the defaults: md-sc, the shipped bundle, no session armed)."""

    mode: str = "md-sc"
    task: str | None = None  # arm a session on this task at start-up (the guided start); None: fly_profile starts one
    bundle: str | Path | None = None  # model bundle folder; None: the one shipped in the package
    profiles: str | Path | None = None  # a TOML file of your own pilot profiles, for fly_profile
    speed: float = 1.0  # simulated seconds per wall second: the vehicle, the co-pilot's tick and the pilot
    in_process: bool = True  # False: run the `copilot demo` command as a subprocess
    progress_db: str | None = None  # store finished sessions here (a SQLAlchemy URL or SQLite path); None: not at all
    authority: str = "paper"
    trainee: str = ""


class CopilotService:
    """``start()`` it (or ``with``), fly at ``pymavlink_url`` / ``mavsdk_url``, read ``client``; ``stop()``."""

    def __init__(self, folder: str | Path, options: ServiceOptions = ServiceOptions()):
        self.folder, self.options = Path(folder), options
        self.tlog = self.folder / "flight.tlog"
        self.record_dir = self.folder / "record"
        self.log = self.folder / "service.log"  # the subprocess's output
        self._thread = None  # CopilotThread, in process
        self._process: subprocess.Popen | None = None
        self.pilot_port: int | None = None
        self.api_url: str | None = None

    # -- what a test connects to ----------------------------------------------------------
    @property
    def pymavlink_url(self) -> str:
        """``mavutil.mavlink_connection(service.pymavlink_url)``: pymavlink sends to the co-pilot's pilot port."""
        return f"udpout:127.0.0.1:{self.pilot_port}"

    @property
    def mavsdk_url(self) -> str:
        """``await System().connect(system_address=service.mavsdk_url)``: MAVSDK (v2 and later) sends there too."""
        return f"udpout://127.0.0.1:{self.pilot_port}"

    @property
    def client(self) -> ApiClient:
        return ApiClient(self.api_url)

    # -- life ------------------------------------------------------------------------------
    def start(self) -> "CopilotService":
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.options.in_process:
            self._start_thread()
        else:
            self._start_process()
        return self

    def _start_thread(self) -> None:
        from copilot.options import CopilotOptions
        from copilot.proxy import ProxyConfig
        from copilot.testing.inprocess import CopilotThread

        o = self.options
        config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0, tlog=self.tlog)
        options = CopilotOptions(mode=o.mode, bundle=Path(o.bundle) if o.bundle else None, authority=o.authority,
                                 task=o.task, trainee=o.trainee, api="127.0.0.1:0", record=self.record_dir,
                                 progress_db=o.progress_db)
        self._thread = CopilotThread(config, options, builtin_vehicle=True, speed=o.speed).__enter__()
        self.pilot_port, self.api_url = self._thread.port("pilot0"), self._thread.api

    def _start_process(self) -> None:
        o = self.options
        self.pilot_port, api_port = free_udp_port(), free_tcp_port()
        command = [sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{self.pilot_port}",
                   "--api", f"127.0.0.1:{api_port}", "--mode", o.mode, "--authority", o.authority,
                   "--task", o.task or "none", "--trainee", o.trainee, "--speed", f"{o.speed:g}",
                   "--tlog", str(self.tlog), "--record", str(self.record_dir), "--stats-every", "0",
                   "--progress-db", o.progress_db or "off"]
        if o.bundle:
            command += ["--bundle", str(o.bundle)]
        with open(self.log, "wb") as log:
            self._process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        self.api_url = f"http://127.0.0.1:{api_port}"
        deadline = time.monotonic() + START_S
        while True:
            if self._process.poll() is not None:
                raise RuntimeError(f"copilot demo exited with {self._process.returncode}:\n{self._log_tail()}")
            try:
                self.client.health()
                return
            except OSError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(f"copilot demo did not answer /health within {START_S:g} s:\n"
                                       f"{self._log_tail()}") from None
                time.sleep(0.2)

    def _log_tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:] if self.log.exists() else ""

    def stop(self) -> None:
        """Stop everything it started and wait for it (safe to call again); raises if the service failed."""
        if self._thread is not None:
            thread, self._thread = self._thread, None
            thread.__exit__()
            if thread.thread.is_alive():
                raise AssertionError("the co-pilot service's thread did not stop within 10 s")
            if thread.error is not None:
                raise thread.error
        if self._process is not None:
            process, self._process = self._process, None
            stop(process)
            if process.returncode != 0:
                raise AssertionError(f"copilot demo exited with {process.returncode}:\n{self._log_tail()}")

    def __enter__(self) -> "CopilotService":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- what it recorded ------------------------------------------------------------------
    def decisions(self):
        """Every decision so far, as a DataFrame (the record's stream while it runs, its Parquet after)."""
        from copilot.skills.record import read_decisions

        files = sorted(self.record_dir.glob("decisions-*.arrow")) or sorted(self.record_dir.glob("decisions-*.parquet"))
        if not files:
            raise AssertionError(f"no decision record in {self.record_dir}")
        return read_decisions(files[-1])

    def run_between(self, start: float, end: float, report=None):
        """The ``Run`` of what happened between ``start`` and ``end`` (``time.monotonic()``), once both
        recordings reach past ``end``."""
        from copilot.mavlink.tlog import read_tlog
        from copilot.testing.run import Run
        from copilot.testing.wire import commands

        offset = time.time() - time.monotonic()
        deadline = time.monotonic() + FLUSH_WAIT_S
        while True:
            decisions = self.decisions()
            records = list(read_tlog(self.tlog)) if self.tlog.exists() else []
            if (len(decisions) and decisions["t"].iloc[-1] > end and records and records[-1][0] > end + offset) \
                    or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        decisions = decisions[(decisions["t"] >= start) & (decisions["t"] <= end)].reset_index(drop=True)
        frames = [(t, f) for t, f in records if start + offset <= t <= end + offset]
        return Run(decisions, commands(frames), offset, report)
