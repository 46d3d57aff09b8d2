"""The three training tasks (paper III.A, Fig. 2) as 50 Hz references built from designed segments.

Each task is a chain of segments, each one of the five sub-skills of paper Table 1, and each
sub-skill has its own physical signature so an unsupervised segmentation of ``[x, u]`` can
tell them apart:

============== =================================================================
hover          position and heading held still
turn           heading changes at a constant rate, position held
strafe         constant-velocity motion along a body axis (forward, back, left,
               right) at constant heading and altitude, with short smooth ramps
ascend_descend constant vertical speed, horizontal position and heading held
slow_stop      a long, gentle deceleration from forward motion to hover
============== =================================================================

Speeds follow smooth trapezoids: minimum-jerk ramps (``10s^3 - 15s^4 + 6s^5``) into and out
of a constant-rate plateau, so position, velocity and acceleration are continuous and a real
vehicle can follow. A slow stop decelerates steadily (its deceleration eased in and out) from
the cruise speed to zero, so a strafe that ends in a slow stop leaves at its cruise speed.

Every task starts at rest at the takeoff point: ``TAKEOFF_ALTITUDE`` metres above the origin
(NED ``(0, 0, -10)``), heading north. Nothing in a task goes lower, so novices erring by metres
(the paper's scale) keep clear of the ground; climbing there from the ground is the flying client's job (``copilot pilot``
does it before the task starts). Headings stay within +-135 degrees, so the state's yaw, wrapped
to [-pi, pi), never jumps during a task.

The segment labels are ground truth for evaluation only: the learning pipeline must not see
them (a synthetic pilot may, since it knows the plan it is flying).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from copilot.conventions import SUBSKILLS
from sim.dynamics import DT

__all__ = [
    "SUBSKILLS",
    "TAKEOFF_ALTITUDE",
    "TASK_NAMES",
    "Segment",
    "Task",
    "get_task",
    "all_tasks",
    "takeoff",
]

HOVER, TURN, STRAFE, ASCEND_DESCEND, SLOW_STOP = range(len(SUBSKILLS))

TASK_NAMES = ("A", "B", "C")
TAKEOFF_ALTITUDE = 10.0  # m above the origin where every task starts, at rest, heading north
RAMP = 1.2  # s, minimum-jerk ramp into and out of a constant-rate plateau
STOP_RAMP = 0.6  # s, ramp into and out of a slow stop's constant deceleration


@dataclass(frozen=True)
class Segment:
    """One designed stretch of a task: ticks ``[start, stop)`` of one sub-skill."""

    subskill: str
    start: int
    stop: int

    @property
    def duration(self) -> float:
        """Length of the segment, s."""
        return (self.stop - self.start) * DT


@dataclass(frozen=True)
class Task:
    """A reference at 50 Hz: tick ``k`` is the desired state at time ``k * DT``.

    Arrays have one row per tick (``len(task)`` of them); the last row is the final rest pose.
    """

    name: str
    title: str
    position: np.ndarray  # (T, 3) m, NED
    velocity: np.ndarray  # (T, 3) m/s, NED
    acceleration: np.ndarray  # (T, 3) m/s^2, NED (feed-forward for trackers)
    yaw: np.ndarray  # (T,) rad, heading, unwrapped (continuous)
    yaw_rate: np.ndarray  # (T,) rad/s
    subskill: np.ndarray  # (T,) int index into SUBSKILLS, ground truth only
    segments: tuple[Segment, ...]

    def __len__(self) -> int:
        return self.position.shape[0]

    @property
    def time(self) -> np.ndarray:
        """Time of each tick, s."""
        return np.arange(len(self)) * DT

    @property
    def duration(self) -> float:
        """Length of the task, s."""
        return (len(self) - 1) * DT

    def at(self, k) -> np.ndarray:
        """Clamp tick(s) ``k`` into the task, so past its end the final rest pose holds."""
        return np.clip(k, 0, len(self) - 1)


def _smoothstep(s: np.ndarray):
    """Minimum-jerk blend 0 -> 1 on s in [0, 1]: value and first derivative in s."""
    return s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2


def _plateau(t: np.ndarray, duration: float, ramp_in: bool, ramp_out: bool, ramp: float = RAMP):
    """Unit-rate trapezoid on local time ``t``: path length, rate and its derivative.

    The rate rises from 0 to 1 over ``ramp`` seconds (if ``ramp_in``), holds, and falls back
    to 0 over the last ``ramp`` seconds (if ``ramp_out``). Scale by the cruise rate.
    """
    rate, drate, length = np.ones_like(t), np.zeros_like(t), t.copy()
    if ramp_in:
        s = np.clip(t / ramp, 0.0, 1.0)
        b, db = _smoothstep(s)
        inside = t < ramp
        rate[inside], drate[inside] = b[inside], db[inside] / ramp
        # Length of a ramp in: integral of the smoothstep, s^4 (2.5 - 3 s + s^2) per ramp.
        length = np.where(inside, ramp * s**4 * (2.5 - 3 * s + s**2), t - ramp / 2)
    if ramp_out:
        tail = duration - t
        s = np.clip(tail / ramp, 0.0, 1.0)
        b, db = _smoothstep(s)
        inside = tail < ramp
        rate[inside], drate[inside] = b[inside], -db[inside] / ramp
        full = duration - (ramp / 2 if ramp_in else 0.0) - ramp / 2
        length = np.where(inside, full - ramp * s**4 * (2.5 - 3 * s + s**2), length)
    return length, rate, drate


def _plateau_length(duration: float, ramp_in: bool, ramp_out: bool, ramp: float = RAMP) -> float:
    """Path length of a unit-rate trapezoid, s (cruise rate = distance / this)."""
    if duration < ramp * (ramp_in + ramp_out):
        raise ValueError(f"a {duration} s segment is too short for its {ramp} s ramps")
    return duration - ramp / 2 * (ramp_in + ramp_out)


class _Builder:
    """Chains segments from the pose and velocity where the last one ended."""

    def __init__(self, name: str, title: str, altitude: float = TAKEOFF_ALTITUDE):
        self.name, self.title = name, title
        self.pos = np.array([0.0, 0.0, -altitude])
        self.vel = np.zeros(3)
        self.yaw = 0.0
        self.rows: list[tuple[np.ndarray, ...]] = []
        self.segments: list[Segment] = []
        self.ticks = 0

    def _local_time(self, duration: float) -> np.ndarray:
        n = int(round(duration / DT))
        if n < 1:
            raise ValueError(f"segment of {duration} s is shorter than one tick")
        return np.arange(n) * DT

    def _add(self, subskill: int, pos, vel, acc, yaw, yaw_rate, end_pos, end_vel, end_yaw) -> None:
        n = pos.shape[0]
        self.rows.append((pos, vel, acc, yaw, yaw_rate, np.full(n, subskill)))
        self.segments.append(Segment(SUBSKILLS[subskill], self.ticks, self.ticks + n))
        self.ticks += n
        self.pos, self.vel, self.yaw = np.asarray(end_pos, float), np.asarray(end_vel, float), float(end_yaw)

    def _require_rest(self, what: str) -> None:
        if np.linalg.norm(self.vel) > 1e-9:
            raise ValueError(f"{what} must start at rest; end the motion with a slow stop first")

    def _translate(self, subskill: int, direction: np.ndarray, distance: float, duration: float, ramp_out: bool):
        t = self._local_time(duration)
        cruise = distance / _plateau_length(duration, True, ramp_out)
        length, rate, drate = _plateau(t, duration, True, ramp_out)
        n = t.size
        self._add(
            subskill,
            self.pos + np.outer(cruise * length, direction),
            np.outer(cruise * rate, direction),
            np.outer(cruise * drate, direction),
            np.full(n, self.yaw),
            np.zeros(n),
            self.pos + distance * direction,
            np.zeros(3) if ramp_out else cruise * direction,
            self.yaw,
        )
        return self

    def hover(self, duration: float) -> _Builder:
        self._require_rest("hover")
        n = self._local_time(duration).size
        zeros = np.zeros((n, 3))
        self._add(HOVER, np.tile(self.pos, (n, 1)), zeros, zeros, np.full(n, self.yaw), np.zeros(n),
                  self.pos, self.vel, self.yaw)
        return self

    def turn(self, degrees: float, duration: float) -> _Builder:
        """Change heading by ``degrees`` (positive: clockwise seen from above) at a fixed position."""
        self._require_rest("turn")
        t = self._local_time(duration)
        angle = np.radians(degrees)
        rate_cruise = angle / _plateau_length(duration, True, True)
        length, rate, _ = _plateau(t, duration, True, True)
        zeros = np.zeros((t.size, 3))
        self._add(TURN, np.tile(self.pos, (t.size, 1)), zeros, zeros, self.yaw + rate_cruise * length,
                  rate_cruise * rate, self.pos, self.vel, self.yaw + angle)
        return self

    def strafe(self, forward: float, right: float, duration: float, stop: bool = True) -> _Builder:
        """Move ``forward``/``right`` metres in the body frame; ``stop=False`` leaves at cruise
        speed, for a slow stop to follow."""
        self._require_rest("strafe")
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        step = np.array([cy * forward - sy * right, sy * forward + cy * right, 0.0])
        distance = float(np.linalg.norm(step))
        return self._translate(STRAFE, step / distance, distance, duration, ramp_out=stop)

    def climb(self, metres: float, duration: float) -> _Builder:
        """Ascend (positive) or descend (negative) ``metres`` at a fixed horizontal position."""
        self._require_rest("ascend/descend")
        return self._translate(ASCEND_DESCEND, np.array([0.0, 0.0, -np.sign(metres)]), abs(metres), duration, True)

    def arc(self, centre_north: float, centre_east: float, degrees: float, duration: float) -> _Builder:
        """Strafe along a circular arc about a centre offset from here, heading and altitude fixed.

        Sweeping the arc at constant heading moves the vehicle forward, sideways and back in
        its body frame in turn: the multi-axis coordination of the helical task.
        """
        self._require_rest("arc")
        t = self._local_time(duration)
        centre = self.pos + np.array([centre_north, centre_east, 0.0])
        radius = float(np.hypot(centre_north, centre_east))
        theta0 = np.arctan2(-centre_east, -centre_north)
        sweep = np.radians(degrees)
        omega = sweep / _plateau_length(duration, True, True)  # rad/s at cruise
        length, rate, drate = _plateau(t, duration, True, True)
        theta, dtheta, ddtheta = theta0 + omega * length, omega * rate, omega * drate
        c, s = np.cos(theta), np.sin(theta)
        zeros = np.zeros(t.size)
        pos = centre + radius * np.column_stack([c, s, zeros])
        vel = radius * dtheta[:, None] * np.column_stack([-s, c, zeros])
        acc = radius * np.column_stack([
            -s * ddtheta - c * dtheta**2, c * ddtheta - s * dtheta**2, zeros,
        ])
        end = centre + radius * np.array([np.cos(theta0 + sweep), np.sin(theta0 + sweep), 0.0])
        self._add(STRAFE, pos, vel, acc, np.full(t.size, self.yaw), zeros, end, np.zeros(3), self.yaw)
        return self

    def slow_stop(self, duration: float) -> _Builder:
        """Decelerate gently and steadily from the current velocity to hover along a straight line."""
        speed = float(np.linalg.norm(self.vel))
        if speed < 1e-9:
            raise ValueError("slow stop needs forward motion to stop from; use strafe(..., stop=False)")
        n = self._local_time(duration).size
        t = np.arange(n + 1) * DT  # one more tick: the end pose
        direction = self.vel / speed
        # The deceleration is itself a smooth trapezoid: eased in and out, constant in between.
        length, rate, drate = _plateau(t, duration, True, True, STOP_RAMP)
        decel = speed / _plateau_length(duration, True, True, STOP_RAMP)
        velocity = speed - decel * length
        travelled = np.concatenate([[0.0], np.cumsum((velocity[1:] + velocity[:-1]) * (DT / 2))])
        self._add(
            SLOW_STOP,
            self.pos + np.outer(travelled[:n], direction),
            np.outer(velocity[:n], direction),
            np.outer(-decel * rate[:n], direction),
            np.full(n, self.yaw),
            np.zeros(n),
            self.pos + travelled[n] * direction,
            np.zeros(3),
            self.yaw,
        )
        return self

    def build(self) -> Task:
        self._require_rest("the end of a task")
        pos, vel, acc, yaw, yaw_rate, subskill = (np.concatenate(parts) for parts in zip(*self.rows))
        last = self.segments[-1]
        # Close with the final rest pose as one more tick of the last segment.
        self.segments[-1] = Segment(last.subskill, last.start, last.stop + 1)
        arrays = dict(
            position=np.vstack([pos, self.pos]),
            velocity=np.vstack([vel, np.zeros(3)]),
            acceleration=np.vstack([acc, np.zeros(3)]),
            yaw=np.append(yaw, self.yaw),
            yaw_rate=np.append(yaw_rate, 0.0),
            subskill=np.append(subskill, subskill[-1]),
        )
        for array in arrays.values():
            array.setflags(write=False)
        return Task(self.name, self.title, segments=tuple(self.segments), **arrays)


def _task_a() -> Task:
    """Obstacle avoidance: hover and strafe only, weaving round obstacles at one heading (~51 s)."""
    return (
        _Builder("A", "Obstacle avoidance")
        .hover(4.0).strafe(8.0, 0.0, 5.0).hover(3.0)
        .strafe(0.0, 5.0, 4.0).hover(3.0)
        .strafe(8.0, 0.0, 5.0).hover(3.0)
        .strafe(0.0, -5.0, 4.0).hover(3.0)
        .strafe(6.0, 0.0, 4.5).hover(3.0)
        .strafe(-4.0, 0.0, 4.0).hover(4.0)
        .build()
    )


def _task_b() -> Task:
    """Helical flight: a stepped helix of constant-heading arcs and climbs, then a turn (~73 s)."""
    builder = _Builder("B", "Helical flight").hover(3.0)
    # Four half-turns on a 4 m circle round (4, 0), climbing 1.5 m between them.
    for half in range(4):
        north = 4.0 if half % 2 == 0 else -4.0
        builder.arc(north, 0.0, 180.0, 8.0).hover(1.5).climb(1.5, 3.0).hover(1.5)
    return builder.turn(120.0, 4.5).hover(2.0).climb(-4.0, 5.0).hover(3.0).build()


def _task_c() -> Task:
    """Aerial imaging: all five sub-skills, with precise stops to hold for each picture (~88 s)."""
    return (
        _Builder("C", "Aerial imaging")
        .hover(3.0).climb(4.0, 4.5).hover(3.0)
        .strafe(8.0, 0.0, 4.5, stop=False).slow_stop(4.0).hover(4.0)  # first picture
        .turn(90.0, 4.0).hover(2.0)
        .strafe(8.0, 0.0, 4.5, stop=False).slow_stop(4.0).hover(4.0)  # second picture
        .climb(-3.0, 4.0).hover(3.0)
        .strafe(0.0, 6.0, 4.5).hover(3.0)
        .turn(-135.0, 5.0).hover(2.0)
        .strafe(6.0, 0.0, 4.0, stop=False).slow_stop(4.0).hover(4.0)  # third picture
        .climb(-1.0, 3.0).hover(3.0)
        .build()
    )


_FACTORIES = {"A": _task_a, "B": _task_b, "C": _task_c}


@cache
def takeoff() -> Task:
    """From the ground at the origin up to the tasks' start, for a client that begins landed (12 s)."""
    return _Builder("takeoff", "Takeoff", altitude=0.0).hover(1.0).climb(TAKEOFF_ALTITUDE, 8.0).hover(3.0).build()


@cache
def get_task(name: str) -> Task:
    """The task called ``name`` (``A``, ``B`` or ``C``), built once."""
    try:
        return _FACTORIES[name.upper()]()
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASK_NAMES)}") from None


def all_tasks() -> tuple[Task, ...]:
    """Tasks A, B and C in order of increasing complexity."""
    return tuple(get_task(name) for name in TASK_NAMES)
