"""Synthetic pilots: an expert tracking controller, degraded per sub-skill (paper III.C).

A pilot is

* a nominal tracker: PD on position and velocity towards the task reference plus the
  reference acceleration as feed-forward (read slightly ahead, since the pilot knows the
  plan and the attitude takes a moment to respond) gives a desired NED acceleration, which
  the thrust map's inverse U^-1 turns into roll, pitch and thrust; a P controller on
  heading plus the reference yaw rate gives the yaw-rate command;
* additive Gaussian noise on the four control inputs. It is band-limited (an
  Ornstein-Uhlenbeck process with correlation time ``NOISE_TAU``), like the slow wander of a
  hand on a stick; white noise at 50 Hz would be averaged away by the vehicle;
* a reaction time: the command sent at tick k is the one decided ``delay`` seconds earlier
  from what the pilot saw then.

Noise level and delay are set per sub-skill by a ``PilotProfile``. The pilot knows the plan it
flies, so the sub-skill it is "in" is the task's designed segment at that tick (the learner
never sees that label). ``Pilots`` flies a batch of profiles on one task at once, one call
per tick, in closed loop on whatever state it is given (assisted or not), so it can fly with
the co-pilot blending its commands.

Profile sets (fixed by ``PROFILE_SEED``, so names mean the same pilot everywhere):
``expert-1..6`` and ``novice-1..6`` for training; ``progressive-1..10`` (proficiency from
novice-like to expert-like) and ``uneven-1..3`` (strong in some sub-skills, weak in others)
for evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from copilot.assist.thrust_map import attitude_from_accel
from copilot.rotations import wrap_angle
from sim.dynamics import CONTROL_DIM, DT, MultirotorParams
from sim.tasks import SUBSKILLS, Task

__all__ = [
    "NOISE_UNIT",
    "NOISE_TAU",
    "PROFILE_SEED",
    "PilotProfile",
    "TrackingGains",
    "Pilots",
    "expert_profiles",
    "novice_profiles",
    "progressive_profiles",
    "uneven_profiles",
    "profile_sets",
    "get_profile",
    "tracking_command",
]

# Noise standard deviation at multiplier 1 on [roll_cmd rad, pitch_cmd rad, yaw_rate_cmd rad/s,
# thrust N]: roughly a steady expert's hand.
NOISE_UNIT = np.array([0.02, 0.02, 0.06, 0.35])
NOISE_TAU = 0.3  # s, correlation time of the control noise
PROFILE_SEED = 2024  # fixes the sampled expert and novice profiles

# Ranges the training profiles are drawn from, per sub-skill: noise multiplier and delay (s).
EXPERT_NOISE, EXPERT_DELAY = (0.5, 1.0), (0.10, 0.18)
NOVICE_NOISE, NOVICE_DELAY = (3.0, 5.0), (0.25, 0.40)
# Midpoints: what "expert-like" and "novice-like" mean for the evaluation profiles.
EXPERT_LIKE = (np.mean(EXPERT_NOISE), np.mean(EXPERT_DELAY))
NOVICE_LIKE = (np.mean(NOVICE_NOISE), np.mean(NOVICE_DELAY))


@dataclass(frozen=True)
class PilotProfile:
    """Who flies: a noise multiplier (of ``NOISE_UNIT``) and a reaction delay per sub-skill."""

    name: str  # e.g. "novice-2"
    group: str  # "expert", "novice", "progressive" or "uneven"
    noise: tuple[float, ...]  # multiplier of NOISE_UNIT, one per sub-skill in SUBSKILLS order
    delay: tuple[float, ...]  # s, reaction time, one per sub-skill
    level: int = 0  # proficiency 1 (novice-like) .. 10 (expert-like) for "progressive", else 0

    def __post_init__(self):
        for what, values in (("noise", self.noise), ("delay", self.delay)):
            if len(values) != len(SUBSKILLS) or not all(np.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"{self.name}: {what} needs {len(SUBSKILLS)} finite values >= 0, got {values}")

    @property
    def weak_subskills(self) -> tuple[str, ...]:
        """The sub-skills this pilot flies worse than any expert (evaluation's ground truth)."""
        return tuple(s for s, noise in zip(SUBSKILLS, self.noise) if noise > EXPERT_NOISE[1])

    def as_dict(self) -> dict:
        """Plain data, for a dataset's metadata."""
        return {
            "name": self.name, "group": self.group, "level": self.level,
            "noise": dict(zip(SUBSKILLS, self.noise)), "delay_s": dict(zip(SUBSKILLS, self.delay)),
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


def tracking_command(
    state: np.ndarray,
    task: Task,
    k: int,
    params: MultirotorParams = MultirotorParams(),
    gains: TrackingGains = TrackingGains(),
) -> np.ndarray:
    """The noise-free, undelayed expert command (N, 4) for states (N, 12) at tick ``k`` of ``task``."""
    ahead = task.at(k + int(round(gains.lead / DT)))
    k = task.at(k)
    accel = (
        task.acceleration[ahead]
        + gains.kp * (task.position[k] - state[:, 0:3])
        + gains.kd * (task.velocity[k] - state[:, 3:6])
    )
    horizontal = np.hypot(accel[:, 0], accel[:, 1])
    over = horizontal > gains.max_horizontal_accel
    accel[over, :2] *= (gains.max_horizontal_accel / horizontal[over])[:, None]
    np.clip(accel[:, 2], -gains.max_vertical_accel, gains.max_vertical_accel, out=accel[:, 2])
    yaw = state[:, 8]
    roll, pitch, thrust = attitude_from_accel(accel, yaw, params)
    yaw_rate = task.yaw_rate[k] + gains.k_yaw * wrap_angle(task.yaw[k] - yaw)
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
        # (N, sub-skill, channel) noise std and (N, sub-skill) delay in ticks.
        self.noise_std = np.array([p.noise for p in self.profiles])[:, :, None] * NOISE_UNIT
        self.delay_ticks = np.rint(np.array([p.delay for p in self.profiles]) / DT).astype(int)
        # Ring buffer of decided commands; before the first decision the pilot holds hover.
        hover = np.array([0.0, 0.0, 0.0, params.hover_thrust])
        self.decided = np.tile(hover, (self.delay_ticks.max() + 1, n, 1))
        self.noise = rng.standard_normal((n, CONTROL_DIM))  # unit OU state, stationary
        self.ticks = 0
        self._rows = np.arange(n)
        self._decay = np.exp(-DT / NOISE_TAU)
        self._limits = np.array([params.max_tilt, params.max_tilt, params.max_yaw_rate])

    def command(self, state: np.ndarray, k: int) -> np.ndarray:
        """The (N, 4) commands at tick ``k`` of the task for the observed states (N, 12)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (len(self.profiles), 12):
            raise ValueError(f"expected states ({len(self.profiles)}, 12), got {state.shape}")
        subskill = self.task.subskill[self.task.at(k)]
        slots = self.decided.shape[0]
        self.decided[self.ticks % slots] = tracking_command(state, self.task, k, self.params, self.gains)
        delayed = self.decided[(self.ticks - self.delay_ticks[:, subskill]) % slots, self._rows]
        self.ticks += 1

        self.noise = self._decay * self.noise + np.sqrt(1.0 - self._decay**2) * self.rng.standard_normal(self.noise.shape)
        u = delayed + self.noise * self.noise_std[:, subskill]
        u[:, :3] = np.clip(u[:, :3], -self._limits, self._limits)
        u[:, 3] = np.clip(u[:, 3], 0.0, self.params.max_thrust)
        return u


def _sample(rng: np.random.Generator, bounds: tuple[float, float]) -> tuple[float, ...]:
    return tuple(float(v) for v in np.round(rng.uniform(*bounds, size=len(SUBSKILLS)), 3))


@cache
def _training_profiles() -> dict[str, tuple[PilotProfile, ...]]:
    rng = np.random.default_rng(PROFILE_SEED)
    sets = {}
    for group, noise, delay in (("expert", EXPERT_NOISE, EXPERT_DELAY), ("novice", NOVICE_NOISE, NOVICE_DELAY)):
        sets[group] = tuple(
            PilotProfile(f"{group}-{i}", group, _sample(rng, noise), _sample(rng, delay)) for i in range(1, 7)
        )
    return sets


def expert_profiles() -> tuple[PilotProfile, ...]:
    """Six experts, each with its own noise and delay per sub-skill (drawn from the expert ranges)."""
    return _training_profiles()["expert"]


def novice_profiles() -> tuple[PilotProfile, ...]:
    """Six novices, each with its own noise and delay per sub-skill (drawn from the novice ranges)."""
    return _training_profiles()["novice"]


@cache
def progressive_profiles() -> tuple[PilotProfile, ...]:
    """Ten proficiency levels: level 1 is novice-like, level 10 expert-like, all sub-skills alike.

    Noise falls geometrically and delay linearly between the two, so each level is a
    similar step of improvement.
    """
    (expert_noise, expert_delay), (novice_noise, novice_delay) = EXPERT_LIKE, NOVICE_LIKE
    profiles = []
    for level in range(1, 11):
        f = (level - 1) / 9
        noise = round(float(novice_noise ** (1 - f) * expert_noise**f), 3)
        delay = round(float(novice_delay * (1 - f) + expert_delay * f), 3)
        every = len(SUBSKILLS)
        profiles.append(PilotProfile(f"progressive-{level}", "progressive", (noise,) * every, (delay,) * every, level))
    return tuple(profiles)


# Strong sub-skills of each uneven pilot; the others are weak. Every sub-skill is weak for
# someone. uneven-2 is the paper's Fig. 4 pilot: good at hover, strafe and turn.
UNEVEN_STRENGTHS = {
    "uneven-1": ("hover", "ascend_descend"),
    "uneven-2": ("hover", "strafe", "turn"),
    "uneven-3": ("turn", "ascend_descend", "slow_stop"),
}


@cache
def uneven_profiles() -> tuple[PilotProfile, ...]:
    """Three pilots that fly their strong sub-skills expert-like and the rest novice-like."""
    profiles = []
    for name, strong in UNEVEN_STRENGTHS.items():
        skills = [EXPERT_LIKE if s in strong else NOVICE_LIKE for s in SUBSKILLS]
        profiles.append(PilotProfile(
            name, "uneven",
            tuple(float(noise) for noise, _ in skills), tuple(float(delay) for _, delay in skills),
        ))
    return tuple(profiles)


def profile_sets() -> dict[str, tuple[PilotProfile, ...]]:
    """Every profile set by group name: expert, novice, progressive, uneven."""
    return {
        "expert": expert_profiles(),
        "novice": novice_profiles(),
        "progressive": progressive_profiles(),
        "uneven": uneven_profiles(),
    }


def get_profile(name: str) -> PilotProfile:
    """The profile called ``name``, e.g. ``novice-2`` or ``progressive-7``."""
    for profiles in profile_sets().values():
        for profile in profiles:
            if profile.name == name:
                return profile
    known = ", ".join(p.name for ps in profile_sets().values() for p in (ps[0], ps[-1]))
    raise ValueError(f"unknown pilot profile {name!r} (known: {known}, and those between)")
