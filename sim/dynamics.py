"""Multirotor dynamics: a pure, batched step function (paper Appendix, eqs. 22-24).

Frames and vectors follow the project conventions: world NED, body FRD, SI units,
radians, gravity along +z.

    x = [p_n, p_e, p_d, v_n, v_e, v_d, roll, pitch, yaw, p, q, r]     (N, 12)
    u = [roll_cmd, pitch_cmd, yaw_rate_cmd, thrust_N]                  (N, 4)

Translation is eq. (23) with the thrust map of eq. (24): the acceleration is the thrust
vector of the *current* attitude, rotated by yaw, plus gravity (and, optionally, linear
drag against the air-relative velocity).

The attitude is not commanded instantaneously: a documented inner loop stands in for
the autopilot's attitude controller, so the vehicle responds like a real one.

* roll and pitch follow their commands as a second-order system
  ``a'' = wn^2 (a_cmd - a) - 2 zeta wn a'`` with the angle rates limited to
  ``max_tilt_rate`` and the angles to ``max_tilt``;
* the heading rate follows the yaw-rate command as a first-order lag with time
  constant ``tau_yaw``, limited to ``max_yaw_rate``. The command is taken as the
  heading rate d(yaw)/dt, which is MAVLink's body yaw rate at level attitude;
* the body rates in the state are the Euler-angle rates mapped through the
  Euler kinematics, so ``x[9:12]`` is what a gyro would read.

Thrust is applied as commanded, clamped to ``[0, max_thrust]`` (motor dynamics are
fast against the 20 ms tick and would add hidden state). The ground is the plane
``p_d = 0``: the vehicle cannot sink below it, and while its thrust cannot lift it,
it sits landed (level, at rest).

``step`` has no hidden state and no randomness: wind comes in as an argument, and
``Wind`` produces a seeded gust sequence for callers that want one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copilot import vehicle_defaults as vehicle
from copilot.conventions import CONTROL_DIM, DT, STATE_DIM  # the 50 Hz outer rate of the simulator and the co-pilot

__all__ = [
    "STATE_DIM",
    "CONTROL_DIM",
    "DT",
    "MultirotorParams",
    "NonFiniteInputError",
    "Wind",
    "hover_state",
    "is_landed",
    "step",
]


# Column indices, named so the arithmetic below reads like the equations.
PN, PE, PD, VN, VE, VD, ROLL, PITCH, YAW, P, Q, R = range(STATE_DIM)
ROLL_CMD, PITCH_CMD, YAW_RATE_CMD, THRUST = range(CONTROL_DIM)


class NonFiniteInputError(ValueError):
    """A state or control row holds NaN or inf; the step refuses to run on it."""

    def __init__(self, what: str, rows: np.ndarray):
        self.rows = rows
        super().__init__(f"non-finite {what} in row(s) {rows.tolist()}; refusing to step")


@dataclass(frozen=True)
class MultirotorParams:
    """Physical and inner-loop parameters of a quadrotor (defaults: a 1.5 kg, 2:1 T/W frame)."""

    mass: float = vehicle.MASS  # kg
    gravity: float = vehicle.GRAVITY  # m/s^2, along +z (down)
    max_thrust: float = vehicle.MAX_THRUST  # N; hover thrust = m g = 0.5 max_thrust
    max_tilt: float = vehicle.MAX_TILT  # rad, limit on roll and pitch (commands and state)
    max_tilt_rate: float = np.radians(220.0)  # rad/s, roll/pitch rate limit (PX4 MC_ROLLRATE_MAX)
    max_yaw_rate: float = vehicle.MAX_YAW_RATE  # rad/s, heading rate limit (PX4 MC_YAWRATE_MAX)
    attitude_wn: float = 14.0  # rad/s, natural frequency of the roll/pitch response
    attitude_zeta: float = 0.9  # damping ratio of the roll/pitch response
    tau_yaw: float = 0.12  # s, time constant of the heading-rate response
    drag_coeff: float = 0.0  # 1/s, linear drag on air-relative velocity (0: exactly eq. 24)
    max_substep: float = 0.01  # s, longest integration substep (a 20 ms step takes 2)

    def __post_init__(self):
        if not 0.0 < self.max_tilt < np.pi / 2:
            raise ValueError(f"max_tilt must be in (0, pi/2) rad for a multirotor, got {self.max_tilt}")

    @property
    def hover_thrust(self) -> float:
        """Thrust that balances gravity at level attitude, N."""
        return self.mass * self.gravity


def hover_state(n: int = 1, altitude: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """States of ``n`` vehicles at rest, ``altitude`` metres above the origin (0: on the ground)."""
    x = np.zeros((n, STATE_DIM))
    x[:, PD] = -altitude
    x[:, YAW] = yaw
    return x


def is_landed(x: np.ndarray, speed_tol: float = 0.05, height_tol: float = 0.02) -> np.ndarray:
    """Which vehicles sit on the ground at rest (for EXTENDED_SYS_STATE), shape (N,)."""
    speed = np.linalg.norm(x[:, VN : VD + 1], axis=1)
    return (x[:, PD] >= -height_tol) & (speed <= speed_tol)


class Wind:
    """Seeded wind: a mean plus an Ornstein-Uhlenbeck gust per vehicle, m/s in NED.

    Wind acts only through drag, so give the params a non-zero ``drag_coeff``.
    """

    def __init__(
        self,
        n: int,
        rng: np.random.Generator,
        mean: tuple[float, float, float] = (0.0, 0.0, 0.0),
        gust_std: float = 1.0,
        gust_tau: float = 2.0,
    ):
        self.rng = rng
        self.mean = np.asarray(mean, dtype=float)
        self.gust_std = gust_std  # m/s, stationary standard deviation of the gust
        self.gust_tau = gust_tau  # s, correlation time of the gust
        self.gust = np.zeros((n, 3))

    def sample(self, dt: float) -> np.ndarray:
        """Advance the gust by ``dt`` seconds and return the wind velocity, (N, 3)."""
        decay = np.exp(-dt / self.gust_tau)
        noise = self.rng.standard_normal(self.gust.shape)
        self.gust = decay * self.gust + self.gust_std * np.sqrt(1.0 - decay**2) * noise
        return self.mean + self.gust


def _check_finite(what: str, a: np.ndarray) -> None:
    if not np.isfinite(a).all():
        raise NonFiniteInputError(what, np.flatnonzero(~np.isfinite(a).all(axis=1)))


def _euler_rates(sr, cr, cp, tp, p, q, r):
    """Body rates -> Euler-angle rates (ZYX kinematics), given sin/cos of roll and pitch."""
    roll_dot = p + (q * sr + r * cr) * tp
    pitch_dot = q * cr - r * sr
    yaw_dot = (q * sr + r * cr) / cp
    return roll_dot, pitch_dot, yaw_dot


def _body_rates(sr, cr, sp, cp, roll_dot, pitch_dot, yaw_dot):
    """Euler-angle rates -> body rates (inverse of ``_euler_rates``)."""
    p = roll_dot - sp * yaw_dot
    q = cr * pitch_dot + sr * cp * yaw_dot
    r = -sr * pitch_dot + cr * cp * yaw_dot
    return p, q, r


def _sin_cos_tilt(tilt):
    """sin and cos of roll/pitch angles; |angle| < pi/2, so cos = sqrt(1 - sin^2) (a sqrt is
    an order of magnitude cheaper than a cos, and trig is most of a batched step)."""
    s = np.sin(tilt)
    return s, np.sqrt(1.0 - s * s)


def _limit_tilt(roll, pitch, max_tilt):
    """Clamp each angle, then scale both so the tilt of body z from world z stays <= max_tilt.

    Scaling both angles keeps the tilt direction and is exact to first order. Returns the
    limited angles and a mask of the rows that were limited.
    """
    clamped_roll = np.minimum(np.maximum(roll, -max_tilt), max_tilt)
    clamped_pitch = np.minimum(np.maximum(pitch, -max_tilt), max_tilt)
    cos_tilt = np.cos(clamped_roll) * np.cos(clamped_pitch)
    over_cone = cos_tilt < np.cos(max_tilt)
    limited = over_cone | (clamped_roll != roll) | (clamped_pitch != pitch)
    if over_cone.any():
        scale = max_tilt / np.arccos(cos_tilt[over_cone])
        clamped_roll[over_cone] *= scale
        clamped_pitch[over_cone] *= scale
    return clamped_roll, clamped_pitch, limited


def step(
    x: np.ndarray,
    u: np.ndarray,
    dt: float = DT,
    params: MultirotorParams = MultirotorParams(),
    wind: np.ndarray | None = None,
) -> np.ndarray:
    """Advance N vehicles by ``dt`` seconds (one 50 Hz tick by default); returns new (N, 12) states.

    Raises ``NonFiniteInputError`` if any row of ``x`` or ``u`` is NaN/inf, so a bad
    command can never leak into a state. ``wind`` is an (N, 3) or (3,) air velocity, NED.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim != 2 or x.shape[1] != STATE_DIM or u.shape != (x.shape[0], CONTROL_DIM):
        raise ValueError(f"expected x (N, {STATE_DIM}) and u (N, {CONTROL_DIM}); got {x.shape}, {u.shape}")
    _check_finite("control", u)
    _check_finite("state", x)

    # Command limits of the autopilot: tilt (per axis and combined), yaw rate, thrust.
    tilt_cmd = np.empty((2, x.shape[0]))
    tilt_cmd[0], tilt_cmd[1], _ = _limit_tilt(u[:, ROLL_CMD], u[:, PITCH_CMD], params.max_tilt)
    yaw_rate_cmd = np.minimum(np.maximum(u[:, YAW_RATE_CMD], -params.max_yaw_rate), params.max_yaw_rate)
    specific_thrust = np.minimum(np.maximum(u[:, THRUST], 0.0), params.max_thrust) / params.mass

    substeps = max(1, int(np.ceil(dt / params.max_substep - 1e-9)))
    h = dt / substeps
    wn2, damp = params.attitude_wn**2, 2.0 * params.attitude_zeta * params.attitude_wn
    rate_lim, g = params.max_tilt_rate, params.gravity

    # Work on rows (component, vehicle) so each update is one numpy call for all axes.
    xt = x.T
    pos, vel = xt[PN : PD + 1].copy(), xt[VN : VD + 1].copy()
    tilt, yaw = xt[ROLL : PITCH + 1].copy(), xt[YAW].copy()
    s, c = _sin_cos_tilt(tilt)
    tilt_dot = np.empty_like(tilt)
    tilt_dot[0], tilt_dot[1], yaw_dot = _euler_rates(s[0], c[0], c[1], s[1] / c[1], xt[P], xt[Q], xt[R])
    drag = params.drag_coeff
    air = 0.0 if wind is None else np.broadcast_to(np.asarray(wind, dtype=float), (x.shape[0], 3)).T

    accel = np.empty_like(vel)
    for _ in range(substeps):
        # Attitude inner loop (semi-implicit Euler: rates first, then angles).
        tilt_dot += h * (wn2 * (tilt_cmd - tilt) - damp * tilt_dot)
        np.clip(tilt_dot, -rate_lim, rate_lim, out=tilt_dot)
        yaw_dot = yaw_dot + (h / params.tau_yaw) * (yaw_rate_cmd - yaw_dot)
        tilt += h * tilt_dot
        yaw = yaw + h * yaw_dot

        # Translation, eq. (24): thrust along -body z, rotated into NED by yaw, plus gravity.
        s, c = _sin_cos_tilt(tilt)
        sy, cy = np.sin(yaw), np.cos(yaw)
        forward, right = c[0] * s[1], -s[0]  # body z in the yaw frame, negated below
        accel[0] = -specific_thrust * (cy * forward - sy * right)
        accel[1] = -specific_thrust * (sy * forward + cy * right)
        accel[2] = g - specific_thrust * c[0] * c[1]
        if drag:
            accel -= drag * (vel - air)
        vel += h * accel
        pos += h * vel

        # Ground contact at p_d = 0. Only vehicles at or below the ground pay for the masks.
        below = pos[2] >= 0.0
        if below.any():
            pos[2, below] = 0.0
            vel[2, below] = np.minimum(vel[2, below], 0.0)
            # Not enough thrust to lift off: it rests on its legs, level and still.
            sitting = below & (accel[2] >= 0.0)
            vel[:, sitting] = 0.0
            tilt[:, sitting] = 0.0
            tilt_dot[:, sitting] = 0.0
            yaw_dot = np.where(sitting, 0.0, yaw_dot)
            s, c = _sin_cos_tilt(tilt)

    # The tilt limit holds on the state too (an attitude controller saturates there).
    if (np.abs(tilt) > params.max_tilt).any() or (c[0] * c[1] < np.cos(params.max_tilt)).any():
        tilt[0], tilt[1], limited = _limit_tilt(tilt[0], tilt[1], params.max_tilt)
        tilt_dot[:, limited] = 0.0
        s, c = _sin_cos_tilt(tilt)

    out = np.empty_like(xt)
    out[PN : PD + 1], out[VN : VD + 1] = pos, vel
    out[ROLL : PITCH + 1] = tilt
    out[YAW] = (yaw + np.pi) % (2.0 * np.pi) - np.pi
    out[P], out[Q], out[R] = _body_rates(s[0], c[0], s[1], c[1], tilt_dot[0], tilt_dot[1], yaw_dot)
    return out.T.copy()
