"""The co-pilot in the proxy's assist seam: ``Tick`` in, ``Decision`` out.

The decision core steps on the proxy's fixed 50 Hz timer tick, exactly once a tick, with the
latest pilot command (zero-order hold for a slower pilot): so the window has no holes and no
doubles whatever rate the pilot streams at or whether an answer came late. On that tick it
sends a command of its own only where the pilot left a gap and the co-pilot assists: a tick
period with no pilot frame from a pilot slower than the tick (its frames' mean interval over
``SLOW`` ticks: a 25 Hz gamepad, a 20 Hz MAVSDK app), whatever the phase of its frames against
the tick, or a held command older than ``GAP`` (a lost frame). A 50 Hz pilot's frames, which
jitter across tick boundaries, are never duplicated.

A pilot frame is transformed with the last step's alpha and u_a (``blend_latest``): no solver
on the pilot's path, so the frame waits microseconds, not an MPC solve. It runs inline on the
event loop; the step (classifier, discriminators, MPC: a few ms) too, bounded by the MPC's
time limit, below the proxy's 10 ms budget. A step over ``budget_s`` still counts as observed,
but its command is dropped (the runner records "late") and the pilot frames after it go out
unchanged until a step makes the budget again: a late answer is never used.

Sticks in ALTCTL (``tick.stick_mode == "altitude"``), and ArduCopter's attitude targets in its
default climb-rate semantics (``tick.vertical == "climb_rate"``): u_h's last channel is a climb
rate. The core sees it as the thrust the vehicle's altitude loop would ask for, and the answer's
last channel is the blended climb rate (``climb.py``).

The vehicle's limits come with every tick (``tick.limits``, from its parameters): when they
change, the core's blend and MPCs take them (``DecisionCore.set_vehicle``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from copilot.conventions import DT
from copilot.mavlink.core import Tick
from copilot.skills.climb import as_thrust, blended_climb
from copilot.skills.decision import Decision, DecisionCore

__all__ = ["CopilotAnswer", "CopilotAssist"]

GAP = 1.25 * DT  # s; a held pilot command older than this is filled in on the timer tick
SLOW = 1.5  # ticks: a pilot whose frames come further apart than this on average is filled in every empty tick
RATE_SMOOTHING = 0.2  # weight of each new interval in the pilot's mean interval


@dataclass(frozen=True, slots=True)
class CopilotAnswer:
    """The seam's ``Answer``: the command (None: the pilot's, or nothing on a timer tick) and why not."""

    u: np.ndarray | None
    fallback: str | None


class CopilotAssist:
    """``on_step(decision, seconds)`` sees every step and its wall time (the API's histogram, the record)."""

    inline = True

    def __init__(self, core: DecisionCore, on_step: Callable[[Decision, float], None] | None = None,
                 budget_s: float = 0.010):
        self.core, self.on_step, self.budget_s = core, on_step, budget_s
        self._in_time = True  # the last step made the budget
        self._interval = DT  # s, the pilot's mean frame interval (a tick-rate pilot until seen otherwise)
        self._frame_at: float | None = None  # when the latest pilot frame arrived
        self._timer_at = -math.inf  # the previous timer tick
        self._limits = None  # the vehicle's limits the core was last given

    def command(self, tick: Tick) -> CopilotAnswer:
        if tick.limits is not None and tick.limits != self._limits:
            self._follow(tick.limits)
        climb = tick.stick_mode == "altitude" or tick.vertical == "climb_rate"
        u_h = as_thrust(tick.u_h, tick.x, self.core.vehicle) if climb else tick.u_h
        if tick.trigger == "pilot":
            if self._frame_at is not None:
                self._interval += RATE_SMOOTHING * (tick.now - self._frame_at - self._interval)
            self._frame_at = tick.now
            if not self._in_time:
                return CopilotAnswer(None, "late")
            u, fallback = self.core.blend_latest(u_h, tick.x_age)
            return CopilotAnswer(self._as_climb(u, tick) if climb else u, fallback)
        start = time.perf_counter()
        decision = self.core.step(tick.now, tick.x, u_h, tick.x_age, tick.armed, tick.custom_mode, tick.input)
        elapsed = time.perf_counter() - start
        self._in_time = elapsed <= self.budget_s or decision.u is None
        if self.on_step is not None:
            self.on_step(decision, elapsed)
        # A fresh pilot frame of this tick went out (blended) already: send nothing more.
        u = decision.u if self._gap(tick) else None
        return CopilotAnswer(self._as_climb(u, tick) if climb else u, decision.fallback)

    def _follow(self, limits) -> None:
        """The vehicle's limits changed (its parameters arrived): the core plans and blends with them."""
        self._limits = limits
        spec = self.core.vehicle
        try:
            self.core.set_vehicle(replace(spec, mass=limits.mass, gravity=limits.gravity, max_thrust=limits.max_thrust,
                                          max_tilt=limits.max_tilt, max_yaw_rate=limits.max_yaw_rate))
        except ValueError:  # limits the MPC cannot plan with (too little thrust to tilt): keep the last ones
            self.core.counts["unplannable_vehicle"] += 1

    def _gap(self, tick: Tick) -> bool:
        """Whether the pilot left this timer tick's period without a frame of its own (module docstring)."""
        previous, self._timer_at = self._timer_at, tick.now
        if tick.pilot_age >= GAP:
            return True
        return self._interval > SLOW * DT and tick.now - tick.pilot_age <= previous

    def _as_climb(self, u: np.ndarray | None, tick: Tick) -> np.ndarray | None:
        """A blended command with its last channel the blended climb rate (ALTCTL)."""
        last = self.core.last
        if u is None or last is None or last.u_a is None:
            return u
        return np.array([u[0], u[1], u[2], blended_climb(last.alpha, tick.u_h[3], last.u_a, tick.x, self.core.vehicle)])
