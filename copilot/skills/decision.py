"""The decision core: one 50 Hz tick of (time, x, u_h) in, one ``Decision`` out (docs/architecture.md, "One tick").

The proxy drives it online (``copilot.skills.assist``); evaluation drives it offline, so what
is evaluated is what ships. It is sans-IO: nothing blocks, nothing raises on input. Its clock
is its ticks: each ``step`` is one tick of ``DT``, so smoothing, dwell and slew mean the same
in real time, at a sped-up simulator's rate or replaying a dataset; ``now`` only stamps the
``Decision``. Per tick, ``step(now, x, u_h)``:

1. push ``[x, u_h]`` into the streaming classifier (the pilot's own command, ``stream.py``);
2. the session clock advances (``session.py``); without an active session alpha is 1, but
   while the session guides the trainee to the task's start the MPC holds the start (k = 0)
   at the authority its scores give (4-5);
3. once the classifier has seen ``min_window`` ticks (1 s), it gives p(z | window) and
   z = argmax, every tick (a few LSTM steps each, not the whole window); before that there
   is no z and no MD-SC score, so alpha stays 1. In ``md-sc-plan`` inside a session z is the
   task's designed sub-skill at tick k (the bundle's plan), or the classifier's once it has
   disagreed for ``plan_override_s`` (``plan.py``); outside a session it is md-sc;
4. the score path, two orthogonal choices (``DecisionConfig.discriminator`` and ``memory``,
   by default the mode's preset, ``PRESETS``): a discriminator scores the tick (conditional:
   under each sub-skill; unconditioned; reference: conditional on the tracking error, inside a
   session, else the conditional one stands in) and its output is smoothed into a memory
   (``scores.py``: subskill, one score per sub-skill under the confidence rule, z picking
   which; or global, one score: D itself if unconditioned, else D under z). sd-sc is
   unconditioned + global (the paper's SD-SC), md-sc and md-sc-plan conditional + subskill,
   md-sc-ref reference + subskill; the other two pairs are evaluation's ablations. Each path keeps its
   own memory, so a mode switched back to resumes its scores;
5. alpha: ``nsc`` 1; ``fixed:A`` A; else the authority mapping of the path's score (z's score
   under subskill memory, the global one under global);
6. alpha = 1 ends here: ``u`` is None, the pilot's frame goes out as it came;
7. else the MPC on the session's task expert distribution at tick k gives u_a, and
   ``u = alpha u_h + (1 - alpha) u_a``, clipped into the vehicle's limits (``blend.py``).

Never worse than no co-pilot. Each of these leaves ``u`` None (the pilot's command) and is
counted in ``counts`` by reason: ``no_telemetry`` (no state yet), ``stale_telemetry`` (x
older than ``stale_after_s``), ``mpc_failed: <status>``, ``non_finite_assist``. ``clipped``
counts blends the limits changed (that command is still sent).

``blend_latest(u_h, x_age)`` re-blends a newer pilot command with the last step's alpha and
u_a: the proxy transforms each pilot frame with it, at no solver cost, while ``step`` runs on
the proxy's 50 Hz tick, exactly once per tick (``assist.py``).

Offline, a rollout drives it directly::

    core = DecisionCore(load_bundle(), DecisionConfig(mode="md-sc"))
    core.start_session("C", immediate=True)      # k = 0 on the next step
    d = core.step(k * DT, x, u_h)                # per tick; fly d.u if it is not None, else u_h
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from copilot.assist.mpc import Mpc, MpcConfig
from copilot.conventions import DT, MODES, SUBSKILLS
from copilot.mavlink.state import main_mode_name
from copilot.skills.authority import AUTHORITIES
from copilot.skills.blend import VehicleSpec, blend
from copilot.skills.features import tracking_error
from copilot.skills.plan import PlannedSubskill
from copilot.skills.scores import ScoreConfig, SmoothedScore, SubskillScores
from copilot.skills.session import Session, Sessions

__all__ = ["ALL_MODES", "PLAN_MODE", "Decision", "DecisionConfig", "DecisionCore", "Pending", "parse_mode"]

REFERENCE_MODE = "md-sc-ref"
PLAN_MODE = "md-sc-plan"
ALL_MODES = (*MODES, REFERENCE_MODE, PLAN_MODE, "fixed:ALPHA")
"""Modes ``--mode`` takes: the paper's three, the reference-aware one, the plan-conditioned one, a fixed alpha."""
DISCRIMINATORS = ("conditional", "unconditioned", "reference")
MEMORIES = ("subskill", "global")
PRESETS = {"sd-sc": ("unconditioned", "global"), "md-sc": ("conditional", "subskill"),
           REFERENCE_MODE: ("reference", "subskill"), PLAN_MODE: ("conditional", "subskill")}
"""Each scoring mode's (discriminator, memory); nsc and fixed:ALPHA score as md-sc."""


def parse_mode(text: str) -> str:
    """``text`` as a mode name (``fixed:0.50`` normalised), or ValueError saying what is allowed."""
    if text in MODES or text in (REFERENCE_MODE, PLAN_MODE):
        return text
    if text.startswith("fixed:"):
        try:
            alpha = float(text[6:])
        except ValueError:
            alpha = math.nan
        if 0.0 <= alpha <= 1.0:
            return f"fixed:{alpha:g}"
    raise ValueError(f"unknown mode {text!r}; choose one of {', '.join(ALL_MODES)} (ALPHA in [0, 1])")


UNBOUNDED_S = 1e3
"""s: a time limit never reached."""


@dataclass(frozen=True)
class DecisionConfig:
    mode: str = "md-sc"
    """nsc, sd-sc, md-sc, md-sc-ref, md-sc-plan or fixed:ALPHA."""
    authority: str = "paper"
    """paper (the step mapping) or smooth (hysteresis, dwell, slew); evaluation picks the default."""
    scores: ScoreConfig = ScoreConfig()
    """Smoothing and confidence rule of the scores."""
    min_window: int = 50
    """Ticks the classifier must have seen before it names a sub-skill (1 s)."""
    stale_after_s: float = 0.2
    """s; older telemetry means pass-through."""
    start_radius: float = 1.0
    """m: a guided session counts down to its start once held within this of the task's start."""
    mpc: MpcConfig = MpcConfig(time_limit=0.006)
    """The MPC's tuning; its time limit stays below the proxy's 10 ms per-tick budget."""
    discriminator: str | None = None
    """conditional, unconditioned or reference; None: the mode's preset (``PRESETS``)."""
    memory: str | None = None
    """subskill (one smoothed score per sub-skill, z picks which) or global (one); None: the preset."""
    plan_override_s: float | None = None
    """md-sc-plan: s the classifier must disagree with the plan before its z is used; None: the plan always."""

    def __post_init__(self):
        object.__setattr__(self, "mode", parse_mode(self.mode))
        if self.discriminator not in (None, *DISCRIMINATORS) or self.memory not in (None, *MEMORIES):
            raise ValueError(f"discriminator must be one of {DISCRIMINATORS} and memory one of {MEMORIES} (or None)")
        if self.authority not in AUTHORITIES:
            raise ValueError(f"authority must be one of {', '.join(AUTHORITIES)}; got {self.authority!r}")

    def on_simulated_clock(self) -> DecisionConfig:
        """This configuration with no wall-clock limit on the MPC, for flights on a simulated clock
        (lockstep, closed-loop rollouts): there a solve slowed by a busy machine must not change a
        decision, and the same seed must give the same flight."""
        return replace(self, mpc=replace(self.mpc, time_limit=UNBOUNDED_S))


@dataclass(frozen=True, slots=True)
class Decision:
    """One tick's decision. ``u`` None: the pilot's command goes out unchanged."""

    t: float
    u: np.ndarray | None
    x: np.ndarray | None  # the state as the core saw it: position from where the vehicle took off
    u_h: np.ndarray
    u_a: np.ndarray | None
    alpha: float
    subskill: str | None
    confidence: float | None  # the probability of ``subskill`` the scores used (1 for the plan's)
    scores: tuple[float | None, ...]  # smoothed score per sub-skill (reference-aware ones in md-sc-ref)
    score: float | None  # the score alpha came from
    mode: str
    k: int | None  # session tick, None outside a session
    mpc_status: str | None = None
    fallback: str | None = None
    clipped: bool = False
    input: str = "attitude"  # what the pilot flies: "attitude" (SET_ATTITUDE_TARGET) or "sticks" (MANUAL_CONTROL)
    vehicle_mode: str | None = None  # PX4 main mode the vehicle reported (None: offline, or not yet heard)

    @property
    def assistance(self) -> float:
        return 1.0 - self.alpha


@dataclass(frozen=True, slots=True)
class Pending:
    """A tick between ``DecisionCore.begin`` and ``finish``: its state and what the skill models must score.

    ``x`` is the state from where the vehicle took off; ``discriminator`` the one to run (None: no bundle,
    nothing to run), ``error`` its tracking error input (the reference-aware one's, else None).
    """

    now: float
    clock: float
    x: np.ndarray
    u_h: np.ndarray
    x_age: float
    session: Session | None
    discriminator: str | None
    error: np.ndarray | None


class DecisionCore:
    """See the module docstring. ``bundle`` None is allowed only in mode nsc (no scores then).

    ``mpcs`` (task -> object with ``solve(x, k)`` and ``reset()``) replaces the MPCs built from
    the bundle's expert distributions: tests inject failing ones. ``classifier`` (an object with
    ``push(x, u) -> p(z) or None``) replaces the bundle's streaming one: benchmarks inject the
    window classifier (``window.py``) to compare.
    """

    def __init__(self, bundle, config: DecisionConfig = DecisionConfig(), vehicle: VehicleSpec = VehicleSpec(),
                 mpcs: dict | None = None, classifier=None):
        if bundle is None and config.mode != "nsc":
            raise ValueError(f"mode {config.mode} needs a model bundle (only nsc runs without one)")
        self.bundle, self.config, self.vehicle = bundle, config, vehicle
        expert = {} if bundle is None else bundle.expert
        self.mpcs = mpcs if mpcs is not None else {
            task: Mpc(vehicle, e.mean, e.cov, e.yaw, config.mpc) for task, e in expert.items()}
        self.references = {task: reference_of(e) for task, e in expert.items()}
        self.sessions = Sessions({task: e.mean for task, e in expert.items()}, config.start_radius)
        self.classifier = classifier or (None if bundle is None else bundle.streaming(config.min_window))
        self.plan = PlannedSubskill(config.plan_override_s)
        self._memories: dict[tuple[str, str], SubskillScores | SmoothedScore] = {}  # by score path
        mapping = {} if bundle is None else {"thresholds": tuple(bundle.manifest["score_thresholds"]),
                                              "levels": tuple(bundle.manifest["authority_levels"])}
        self.authority = AUTHORITIES[config.authority](**mapping)
        self.counts: Counter[str] = Counter()
        self.last: Decision | None = None
        self._mode = config.mode
        self._probs: np.ndarray | None = None
        self._flying: tuple[str, str | None] = ("attitude", None)  # this step's pilot input and vehicle mode

    def set_vehicle(self, vehicle: VehicleSpec) -> None:
        """The vehicle's limits as it published them: the blend and every MPC's thrust map use them from now."""
        self.vehicle = vehicle
        for mpc in self.mpcs.values():
            if hasattr(mpc, "set_vehicle"):  # an injected test MPC may plan for no vehicle
                mpc.set_vehicle(vehicle)

    def warm_up(self) -> None:
        """Run the classifier and each MPC once, so the first real ticks do not pay for first calls."""
        if self.bundle is not None:
            self.bundle.streaming().push(np.zeros(12), np.zeros(4))
        for task, mpc in self.mpcs.items():
            x = np.zeros(12)
            x[:3] = self.sessions.starts[task]
            mpc.solve(x, 0)
            mpc.reset()

    # -- control (API, CLI) ---------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._mode

    def set_mode(self, mode: str) -> str:
        mode = parse_mode(mode)
        if self.bundle is None and mode != "nsc":
            raise ValueError("no model bundle loaded: only nsc is available")
        if mode != self._mode:
            self._mode = mode
            self.authority.reset()
        return mode

    def start_session(self, task: str, trainee: str = "", immediate: bool = False) -> Session:
        """Arm a session (it starts at the task's start); ``immediate``: on the next step (offline)."""
        session = self.sessions.arm(task, trainee, immediate)
        self.mpcs[task].reset()
        self.authority.reset()
        self.plan.reset()
        return session

    def go(self) -> Session:
        """Start the armed session's clock on the next step (an instructor's "go"); ValueError if none waits."""
        return self.sessions.go()

    def pilot_silent(self, now: float, silent_for: float) -> Session | None:
        """The pilot has sent no command for ``silent_for`` s (no step runs then): the session it ends, if any."""
        return self.sessions.silence(now, silent_for)

    def stop_session(self) -> None:
        self.sessions.clear()
        self.authority.reset()

    # -- the tick ---------------------------------------------------------------------------
    def step(self, now: float, x: np.ndarray | None, u_h: np.ndarray, x_age: float = 0.0,
             armed: bool | None = None, custom_mode: int | None = None, pilot_input: str = "attitude") -> Decision:
        """One 50 Hz tick (module docstring). ``armed`` None: no vehicle status (offline).

        ``pilot_input`` and ``custom_mode`` are recorded in the decision: what and in which mode the pilot flies.
        A tick is ``begin``, the skill models on what it asks (``Pending``), ``finish``: ``batch.py``
        runs the models of many cores' ticks in one call between the same two halves.
        """
        pending = self.begin(now, x, u_h, x_age, armed, custom_mode, pilot_input)
        if isinstance(pending, Decision):
            return pending
        if pending.discriminator is None:
            return self.finish(pending, None, None)
        error = None if pending.error is None else pending.error[None]
        d = self.bundle.score_rows(pending.discriminator, pending.x[None], u_h[None], error)[0]
        return self.finish(pending, self.classifier.push(pending.x, u_h), d)

    def begin(self, now: float, x: np.ndarray | None, u_h: np.ndarray, x_age: float = 0.0,
              armed: bool | None = None, custom_mode: int | None = None,
              pilot_input: str = "attitude") -> Decision | Pending:
        """The tick up to the skill models: its decision if it needs none (no telemetry), else what they must score."""
        self._flying = (pilot_input, main_mode_name(custom_mode))
        clock = self.counts["ticks"] * DT  # the core's own time, s
        self.counts["ticks"] += 1
        if x is None:
            return self._decide(now, x, u_h, 1.0, None, None, None, fallback="no_telemetry")
        session = self.sessions.tick(now, x, armed, custom_mode)
        x = self.sessions.relative(x)  # from where the vehicle took off: as the models and tasks see it
        if self.bundle is None:
            return Pending(now, clock, x, u_h, x_age, session, None, None)
        discriminator = self.score_path(session)[0]
        error = (tracking_error(x, self.references[session.task][min(session.k, session.length - 1)])
                 if discriminator == "reference" else None)
        return Pending(now, clock, x, u_h, x_age, session, discriminator, error)

    def finish(self, pending: Pending, probs: np.ndarray | None, d: np.ndarray | None) -> Decision:
        """The rest of the tick from the classifier's ``probs`` (5,) or None and the discriminator's ``d`` (5,)."""
        now, x, u_h, session = pending.now, pending.x, pending.u_h, pending.session
        z, score, scores = self._fold(pending.clock, probs, d, session)
        judged = dict(z=z, score=score, session=session, scores=scores)
        mode = self._mode
        if session is not None:
            task, k = session.task, session.k
        elif self.sessions.guiding:
            task, k = self.sessions.current.task, 0  # hold the task's start
        else:
            task = k = None
        if task is None or mode == "nsc":
            alpha = 1.0
        elif mode.startswith("fixed:"):
            alpha = float(mode[6:])
        else:
            alpha = self.authority.update(score, pending.clock)
        if alpha >= 1.0:
            return self._decide(now, x, u_h, 1.0, **judged)
        if pending.x_age > self.config.stale_after_s:
            return self._decide(now, x, u_h, alpha, fallback="stale_telemetry", **judged)
        result = self.mpcs[task].solve(x, k)
        u_a = np.asarray(result.command, dtype=float)
        if not result.ok:
            return self._decide(now, x, u_h, alpha, u_a=u_a, mpc_status=result.status,
                                fallback=f"mpc_failed: {result.status}", **judged)
        if u_a.shape != (4,) or not np.isfinite(u_a).all():
            return self._decide(now, x, u_h, alpha, mpc_status=result.status, fallback="non_finite_assist", **judged)
        u, clipped = blend(alpha, u_h, u_a, self.vehicle)
        return self._decide(now, x, u_h, alpha, u_a=u_a, mpc_status=result.status, u=u, clipped=clipped, **judged)

    def blend_latest(self, u_h: np.ndarray, x_age: float) -> tuple[np.ndarray | None, str | None]:
        """A newer pilot command blended with the last step's alpha and u_a: (u or None, fallback)."""
        last = self.last
        if last is None or last.u is None:  # pass-through, or the step fell back (counted there)
            return None, None
        if x_age > self.config.stale_after_s:
            self.counts["stale_telemetry"] += 1
            return None, "stale_telemetry"
        u, clipped = blend(last.alpha, u_h, last.u_a, self.vehicle)
        self.counts["clipped"] += clipped
        return u, None

    # -- inside -------------------------------------------------------------------------------
    def score_path(self, session: Session | None = None) -> tuple[str, str]:
        """(discriminator, memory) in use: the config's fields, else the mode's preset.

        The reference-aware D needs a session's reference; outside one the conditional D stands in.
        """
        preset = PRESETS.get(self._mode, PRESETS["md-sc"])
        discriminator = self.config.discriminator or preset[0]
        if discriminator == "reference" and session is None:
            discriminator = "conditional"
        return discriminator, self.config.memory or preset[1]

    def _fold(self, clock: float, probs: np.ndarray | None, d: np.ndarray | None, session: Session | None):
        """Fold the models' answers into the scores: (z index or None, the score alpha comes from, the five scores)."""
        bundle = self.bundle
        if bundle is None:
            return None, None, (None,) * len(SUBSKILLS)
        self._probs = probs
        if self._mode == PLAN_MODE and session is not None:
            planned = int(bundle.expert[session.task].subskill[min(session.k, session.length - 1)])
            probs = self._probs = self.plan.probs(planned, probs)
        discriminator, memory = path = self.score_path(session)
        z = None if probs is None else int(np.argmax(probs))
        if memory == "global":  # one score: D itself if unconditioned, else D under z
            score = self._memories.setdefault(path, SmoothedScore(self.config.scores.tau_s))
            if discriminator == "unconditioned" or z is not None:
                score.update(d[0] if z is None else d[z], DT)
            return z, score.value, (None,) * len(SUBSKILLS)
        scores = self._memories.setdefault(path, SubskillScores(self.config.scores))
        if z is None:
            return None, None, tuple(scores.values())
        scores.update(probs, d, DT, clock)
        return z, scores.scores[z].value, tuple(scores.values())

    def _decide(self, now, x, u_h, alpha, z, score, session, u_a=None, mpc_status=None, fallback=None, u=None,
                clipped=False, scores=(None,) * len(SUBSKILLS)) -> Decision:
        if fallback is not None:
            self.counts[fallback.split(":")[0]] += 1
        self.counts["clipped"] += clipped
        decision = Decision(
            t=now, u=u, x=x, u_h=u_h, u_a=u_a, alpha=alpha,
            subskill=None if z is None else SUBSKILLS[z],
            confidence=None if z is None else float(self._probs[z]),
            scores=scores, score=score, mode=self._mode,
            k=None if session is None else session.k, mpc_status=mpc_status, fallback=fallback, clipped=clipped,
            input=self._flying[0], vehicle_mode=self._flying[1],
        )
        self.last = decision
        return decision


def reference_of(expert) -> np.ndarray:
    """(T, 7) ``[p, v, yaw]`` per tick from an expert distribution: its mean, the mean's rate, its yaw.

    The bundle carries no task reference, so the reference-aware D sees the error from the
    expert mean, which the expert runs track closely.
    """
    velocity = np.gradient(expert.mean, DT, axis=0) if len(expert.mean) > 1 else np.zeros_like(expert.mean)
    return np.hstack([expert.mean, velocity, expert.yaw[:, None]])
