"""A bench's figures, printed and kept for the docs.

``with Figures(name):`` around a bench's main keeps what it prints and writes it to
``docs/figures/<name>.md`` under a line that says when, at which commit and on what machine they
were measured, and by which command. The documentation pages include those files instead of
retyping numbers, so a figure in the docs is always the last run of the bench that prints it
(``$COPILOT_FIGURES`` sends them elsewhere, e.g. for a trial run).
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIGURES = Path(os.environ.get("COPILOT_FIGURES", REPO / "docs" / "figures"))


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
    except OSError:
        return ""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance() -> str:
    """When, at which commit (``+dirty`` with uncommitted changes) and on what machine: one line."""
    commit = _git("rev-parse", "--short", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no"):
        commit += "+dirty"
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    load = f", load {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    return (f"{when}, commit {commit}, {platform.system()} {platform.machine()}, {os.cpu_count()} CPUs "
            f"({_cpu_model()}){load}, Python {platform.python_version()}")


class Figures:
    """``with Figures("sim_step"):`` around a bench's main: what it prints still goes to the
    terminal, and on a clean exit also to ``docs/figures/sim_step.md`` (an exception writes nothing)."""

    def __init__(self, name: str):
        self.name = name
        self.command = " ".join([f"python bench/{Path(sys.argv[0]).name}", *sys.argv[1:]])
        self._text: list[str] = []

    def write(self, text: str) -> int:
        self._terminal.write(text)
        self._text.append(text)
        return len(text)

    def flush(self) -> None:
        self._terminal.flush()

    def isatty(self) -> bool:  # asked by loggers that colour a terminal (uvicorn's)
        return self._terminal.isatty()

    def __enter__(self) -> Figures:
        self.header = provenance()
        self._terminal, sys.stdout = sys.stdout, self
        return self

    def __exit__(self, error_type, error, traceback) -> None:
        sys.stdout = self._terminal
        if error_type is None:
            print(f"(figures kept in {self.save()})")

    def save(self) -> Path:
        FIGURES.mkdir(parents=True, exist_ok=True)
        path = FIGURES / f"{self.name}.md"
        body = "".join(self._text).rstrip()
        path.write_text(f"*Measured {self.header}: `{self.command}`*\n\n```text\n{body}\n```\n")
        return path
