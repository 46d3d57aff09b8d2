"""Synthetic pilots: an expert tracking controller, degraded per sub-skill in that sub-skill's own controls.

A pilot is (paper III.C: Gaussian noise on the control inputs and a time delay, in closed loop)

* a nominal tracker: PD on position and velocity towards the task reference plus the
  reference acceleration as feed-forward (read slightly ahead, since the pilot knows the
  plan and the attitude takes a moment to respond) gives a desired NED acceleration, which
  the thrust map's inverse U^-1 turns into roll, pitch and thrust; a P controller on
  heading plus the reference yaw rate gives the yaw-rate command;
* degraded, per sub-skill, by a :class:`Handling`:

  - ``noise``: additive Gaussian noise on each of the four control channels (multiples of
    ``NOISE_UNIT``), band-limited as an Ornstein-Uhlenbeck process with correlation time
    ``tau``: the slow wander of a hand on a stick (white noise at 50 Hz would be averaged
    away by the vehicle). A weak sub-skill is noisy in the channels Table 1 says it
    exercises (:data:`SUBSKILL_CHANNELS`), not everywhere;
  - ``delay``: the command sent at tick k is the one decided ``delay`` seconds earlier from
    what the pilot saw then (reaction time);
  - ``gain``: the share of the expert's position and velocity correction the pilot applies
    (``kp * gain``, ``kd * sqrt(gain)``, so the damping ratio stays). A novice corrects drift
    late and softly, which is what turns a few degrees of hand wander into metres of error
    (paper Table 2's scale). Below ``GROUND_MARGIN`` every pilot corrects fully, as a human
    does when the ground comes close, so no run touches down before its landing;
  - ``lag``: how late, in seconds, the pilot follows the plan's motion. The feed-forward
    (reference velocity, acceleration and yaw rate) is read ``lag`` late while the position
    and heading targets are not: a late stop of a turn overshoots the heading, late braking
    in a slow stop overshoots the stop point and comes back;
  - faults that are another sub-skill's motion done well (the pilot's own plan slides away
    from the task's during each of the sub-skill's segments, smoothly, and the pilot tracks
    it as steadily as an expert, so no single tick looks clumsy): ``yaw_drift``, an unwanted
    yaw rate (a hover that turns); ``side_drift``, an unwanted sideways speed (a hover that
    strafes); ``vertical_drift``, an unwanted climb or sink rate (a strafe that ascends);
    ``brake``, the share of the plan's change of speed the pilot follows (below 1 it carries
    on at part of the speed it came in with: a slow stop that does not stop, like a strafe).

Channel noise that a sub-skill does not exercise stays at the pilot's base level, so an
uneven pilot's weakness shows in its weak sub-skills' own channels and errors.

Profiles are data: TOML files (``sim/profiles/*.toml``, schema in :mod:`sim.profile_files`
and the README). ``expert-1..6`` and ``novice-1..6`` are for training; ``progressive-1..10``
(novice-like to expert-like), ``uneven-1..3`` (strong in some sub-skills, weak in others) and
``confusable-1..5`` (expert-like but for one or two drift faults) for evaluation only.
``Pilots`` flies a batch of profiles on one task at once, one call per tick, in closed loop
on whatever state it is given (assisted or not), so it can fly with the co-pilot blending
its commands. The pilot knows the plan it flies, so the sub-skill it is
"in" is the task's designed segment at that tick (the learner never sees that label).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from copilot.assist.thrust_map import attitude_from_accel
from copilot.conventions import SUBSKILLS
from copilot.rotations import wrap_angle
from sim.dynamics import CONTROL_DIM, DT, MultirotorParams
from sim.tasks import Task

__all__ = [
    "CHANNELS",
    "Course",
    "NOISE_UNIT",
    "SUBSKILL_CHANNELS",
    "Handling",
    "PilotProfile",
    "TrackingGains",
    "Pilots",
    "tracking_command",
]

CHANNELS = ("roll", "pitch", "yaw_rate", "thrust")
"""The control channels, in ``u`` order."""

# Noise standard deviation at multiplier 1 on [roll_cmd rad, pitch_cmd rad, yaw_rate_cmd rad/s,
# thrust N]: roughly a steady expert's hand.
NOISE_UNIT = np.array([0.02, 0.02, 0.06, 0.35])

SUBSKILL_CHANNELS = {
    "hover": ("roll", "pitch", "thrust"),
    "turn": ("yaw_rate",),
    "strafe": ("roll", "pitch"),
    "ascend_descend": ("thrust",),
    "slow_stop": ("roll", "pitch"),
}
"""The controls each sub-skill exercises (paper Table 1): where its weakness shows."""

# A sub-skill is "weak" (evaluation's ground truth) when its own channels are this much noisier
# than NOISE_UNIT, or its corrections this soft, or its timing this late, or its plan slides this
# fast (rad/s, m/s) or brakes this little.
WEAK_NOISE, WEAK_GAIN, WEAK_LAG = 1.5, 0.7, 0.15
WEAK_YAW_DRIFT, WEAK_DRIFT, WEAK_BRAKE = 0.05, 0.1, 0.7

GROUND_MARGIN = 5.0
"""m: below this height a pilot corrects with the expert's full gain (it sees the ground coming)."""


@dataclass(frozen=True)
class Handling:
    """How a pilot flies one sub-skill."""

    noise: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    """multiplier of NOISE_UNIT per channel (roll, pitch, yaw_rate, thrust)"""
    tau: float = 0.3
    """s, correlation time of the control noise"""
    delay: float = 0.14
    """s, reaction time"""
    gain: float = 1.0
    """share of the expert's position/velocity correction applied, (0, 1]"""
    lag: float = 0.0
    """s, how late the plan's motion (feed-forward) is followed"""
    yaw_drift: float = 0.0
    """rad/s, unwanted yaw rate the heading slides at (+ clockwise seen from above)"""
    side_drift: float = 0.0
    """m/s, unwanted sideways speed the position slides at (+ to the right)"""
    vertical_drift: float = 0.0
    """m/s, unwanted climb (+) or sink (-) rate the height slides at"""
    brake: float = 1.0
    """share of the plan's change of velocity followed, [0, 1]: 0 carries on at the speed it came in with"""

    def problems(self) -> list[str]:
        """What is wrong with these values, as ``key: reason`` lines (empty: valid)."""
        problems = []
        if len(self.noise) != len(CHANNELS):
            problems.append(f"noise: needs {len(CHANNELS)} channels, got {len(self.noise)}")
        for channel, value in zip(CHANNELS, self.noise):
            if not (np.isfinite(value) and value >= 0):
                problems.append(f"noise.{channel}: must be finite and >= 0, got {value}")
        for key, strict in (("tau", True), ("delay", False), ("gain", True), ("lag", False)):
            value = getattr(self, key)
            if not (np.isfinite(value) and (value > 0 if strict else value >= 0)):
                problems.append(f"{key}: must be finite and {'> 0' if strict else '>= 0'}, got {value}")
        if np.isfinite(self.gain) and self.gain > 1.0:
            problems.append(f"gain: must be at most 1 (the expert's correction), got {self.gain}")
        for key in ("yaw_drift", "side_drift", "vertical_drift"):
            if not np.isfinite(getattr(self, key)):
                problems.append(f"{key}: must be finite, got {getattr(self, key)}")
        if not (np.isfinite(self.brake) and 0.0 <= self.brake <= 1.0):
            problems.append(f"brake: must be between 0 and 1 (the plan's braking), got {self.brake}")
        return problems

    def is_weak(self, subskill: str) -> bool:
        own = [self.noise[CHANNELS.index(c)] for c in SUBSKILL_CHANNELS[subskill]]
        return (max(own) > WEAK_NOISE or self.gain < WEAK_GAIN or self.lag > WEAK_LAG
                or abs(self.yaw_drift) > WEAK_YAW_DRIFT or abs(self.side_drift) > WEAK_DRIFT
                or abs(self.vertical_drift) > WEAK_DRIFT or self.brake < WEAK_BRAKE)


@dataclass(frozen=True)
class PilotProfile:
    """Who flies: one :class:`Handling` per sub-skill, in SUBSKILLS order."""

    name: str  # e.g. "novice-2"
    group: str  # "expert", "novice", "progressive", "uneven", or a user's own
    handling: tuple[Handling, ...]
    level: int = 0  # proficiency 1 (novice-like) .. 10 (expert-like) for "progressive", else 0

    def __post_init__(self):
        if len(self.handling) != len(SUBSKILLS):
            raise ValueError(f"{self.name}: needs a handling for each of {len(SUBSKILLS)} sub-skills")
        problems = [f"{s}.{p}" for s, h in zip(SUBSKILLS, self.handling) for p in h.problems()]
        if problems:
            raise ValueError(f"{self.name}: " + "; ".join(problems))

    @property
    def weak_subskills(self) -> tuple[str, ...]:
        """The sub-skills this pilot flies clearly worse than an expert (evaluation's ground truth)."""
        return tuple(s for s, h in zip(SUBSKILLS, self.handling) if h.is_weak(s))

    def of(self, subskill: str) -> Handling:
        return self.handling[SUBSKILLS.index(subskill)]

    def as_dict(self) -> dict:
        """Plain data, for a dataset's metadata."""
        return {
            "name": self.name, "group": self.group, "level": self.level,
            "handling": {
                s: {f.name: dict(zip(CHANNELS, h.noise)) if f.name == "noise" else getattr(h, f.name)
                    for f in fields(Handling)}
                for s, h in zip(SUBSKILLS, self.handling)
            },
            "weak": list(self.weak_subskills),
        }


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the nominal expert tracker (shared by every pilot)."""

    kp: float = 2.0  # 1/s^2, position error -> acceleration
    kd: float = 2.6  # 1/s, velocity error -> acceleration
    k_yaw: float = 2.0  # 1/s, heading error -> yaw rate
    lead: float = 0.12  # s, feed-forward acceleration is read this far ahead: the attitude's response time
    max_horizontal_accel: float = 5.0  # m/s^2, asked of U^-1 at most
    max_vertical_accel: float = 4.0  # m/s^2, up or down


@dataclass(frozen=True)
class Course:
    """The plan each pilot (row) follows: the task's reference, slid by that pilot's drift faults."""

    position: np.ndarray  # (N, T, 3) m, NED
    velocity: np.ndarray  # (N, T, 3) m/s
    acceleration: np.ndarray  # (N, T, 3) m/s^2
    yaw: np.ndarray  # (N, T) rad
    yaw_rate: np.ndarray  # (N, T) rad/s

    @classmethod
    def of(cls, task: Task, n: int) -> Course:
        """The task's own reference for ``n`` pilots (views, no copies)."""
        return cls(*(np.broadcast_to(a, (n, *a.shape)) for a in
                     (task.position, task.velocity, task.acceleration, task.yaw, task.yaw_rate)))

    @classmethod
    def drifted(cls, task: Task, profiles: Sequence[PilotProfile]) -> Course:
        """Each profile's own plan: in every segment of a sub-skill it drifts in, the reference slid from the
        segment's start by its yaw, side and vertical drift and its missing braking (module docstring)."""
        own = cls.of(task, len(profiles))
        position, velocity, acceleration, yaw, yaw_rate = (np.array(getattr(own, f.name)) for f in fields(cls))
        for i, profile in enumerate(profiles):
            for segment in task.segments:
                h = profile.of(segment.subskill)
                ticks = slice(segment.start, segment.stop)
                t = (np.arange(segment.stop - segment.start) * DT)[:, None]
                coast = 1.0 - h.brake  # share of the entry velocity kept instead of the plan's change
                if coast:
                    entry_p, entry_v = task.position[segment.start], task.velocity[segment.start]
                    position[i, ticks] += coast * (entry_p + entry_v * t - task.position[ticks])
                    velocity[i, ticks] += coast * (entry_v - task.velocity[ticks])
                    acceleration[i, ticks] -= coast * task.acceleration[ticks]
                yaw[i, ticks] += h.yaw_drift * t[:, 0]
                yaw_rate[i, ticks] += h.yaw_drift
                heading = yaw[i, ticks]
                sideways = h.side_drift * np.column_stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)])
                position[i, ticks] += np.cumsum(sideways, axis=0) * DT - sideways * DT
                velocity[i, ticks] += sideways
                position[i, ticks, 2] -= h.vertical_drift * t[:, 0]
                velocity[i, ticks, 2] -= h.vertical_drift
        # A sinking plan stops at GROUND_MARGIN (or the task's own height, if lower): the pilot sees the ground.
        floor = np.minimum(-task.position[:, 2], GROUND_MARGIN)
        np.minimum(position[:, :, 2], -floor, out=position[:, :, 2])
        return cls(position, velocity, acceleration, yaw, yaw_rate)


def tracking_command(
    state: np.ndarray,
    task: Task,
    k: int,
    params: MultirotorParams = MultirotorParams(),
    gains: TrackingGains = TrackingGains(),
    gain: np.ndarray | float = 1.0,
    lag: np.ndarray | int = 0,
    course: Course | None = None,
) -> np.ndarray:
    """The noise-free, undelayed command (N, 4) for states (N, 12) at tick ``k`` of ``task``.

    ``gain`` scales the correction (per row or for all) and ``lag`` (ticks, per row or for
    all) delays the feed-forward; ``course`` is the plan each row follows (default: the
    task's). The defaults are the expert's tracker.
    """
    rows = np.arange(state.shape[0])
    course = Course.of(task, len(rows)) if course is None else course
    target = task.at(k)
    plan = np.broadcast_to(task.at(k - np.asarray(lag)), rows.shape)
    # Near the ground every pilot takes care: full correction, whatever its handling.
    gain = np.where(-state[:, 2] < GROUND_MARGIN, 1.0, gain)
    ahead = task.at(plan + int(round(gains.lead / DT)))
    kp, kd = gains.kp * gain, gains.kd * np.sqrt(gain)
    accel = (
        course.acceleration[rows, ahead]
        + kp[:, None] * (course.position[rows, target] - state[:, 0:3])
        + kd[:, None] * (course.velocity[rows, plan] - state[:, 3:6])
    )
    horizontal = np.hypot(accel[:, 0], accel[:, 1])
    over = horizontal > gains.max_horizontal_accel
    accel[over, :2] *= (gains.max_horizontal_accel / horizontal[over])[:, None]
    np.clip(accel[:, 2], -gains.max_vertical_accel, gains.max_vertical_accel, out=accel[:, 2])
    yaw = state[:, 8]
    roll, pitch, thrust = attitude_from_accel(accel, yaw, params)
    yaw_rate = course.yaw_rate[rows, plan] + gains.k_yaw * wrap_angle(course.yaw[rows, target] - yaw)
    return np.column_stack([roll, pitch, yaw_rate, thrust])


class Pilots:
    """N synthetic pilots flying one task: ``command(state, k)`` once per tick, in tick order.

    ``profiles[i]`` flies vehicle row i. All randomness comes from ``rng``.
    """

    def __init__(
        self,
        profiles: Sequence[PilotProfile],
        task: Task,
        rng: np.random.Generator,
        params: MultirotorParams = MultirotorParams(),
        gains: TrackingGains = TrackingGains(),
    ):
        if not profiles:
            raise ValueError("need at least one pilot profile")
        self.profiles, self.task, self.rng = tuple(profiles), task, rng
        self.params, self.gains = params, gains
        n = len(self.profiles)

        def per(attribute):  # (N, sub-skill) array of one Handling field
            return np.array([[getattr(h, attribute) for h in p.handling] for p in self.profiles])

        # (N, sub-skill, channel) noise std; (N, sub-skill) delay and lag in ticks, gain, OU decay.
        self.noise_std = per("noise") * NOISE_UNIT
        self.delay_ticks = np.rint(per("delay") / DT).astype(int)
        self.lag_ticks = np.rint(per("lag") / DT).astype(int)
        self.gain = per("gain")
        self.course = Course.drifted(task, self.profiles)
        self.decay = np.exp(-DT / per("tau"))
        # Ring buffer of decided commands; before the first decision the pilot holds hover.
        hover = np.array([0.0, 0.0, 0.0, params.hover_thrust])
        self.decided = np.tile(hover, (self.delay_ticks.max() + 1, n, 1))
        self.noise = rng.standard_normal((n, CONTROL_DIM))  # unit OU state, stationary
        self.ticks = 0
        self._rows = np.arange(n)
        self._limits = np.array([params.max_tilt, params.max_tilt, params.max_yaw_rate])

    def command(self, state: np.ndarray, k: int) -> np.ndarray:
        """The (N, 4) commands at tick ``k`` of the task for the observed states (N, 12)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (len(self.profiles), 12):
            raise ValueError(f"expected states ({len(self.profiles)}, 12), got {state.shape}")
        s = self.task.subskill[self.task.at(k)]
        slots = self.decided.shape[0]
        self.decided[self.ticks % slots] = tracking_command(
            state, self.task, k, self.params, self.gains, self.gain[:, s], self.lag_ticks[:, s], self.course)
        delayed = self.decided[(self.ticks - self.delay_ticks[:, s]) % slots, self._rows]
        self.ticks += 1

        decay = self.decay[:, s, None]
        self.noise = decay * self.noise + np.sqrt(1.0 - decay**2) * self.rng.standard_normal(self.noise.shape)
        u = delayed + self.noise * self.noise_std[:, s]
        u[:, :3] = np.clip(u[:, :3], -self._limits, self._limits)
        u[:, 3] = np.clip(u[:, 3], 0.0, self.params.max_thrust)
        return u
