"""What the API's bodies and answers are: pydantic models, so FastAPI checks them and the OpenAPI schema says them.

A request model forbids unknown fields and is strict (no "1" for 1): anything outside it is a
422 before a handler runs. An answer model declares the fields clients rely on and lets a field
added later through (``Reply``), so a new field never breaks an answer before it is documented.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from copilot.conventions import MODES, SUBSKILLS, TASKS
from copilot.skills.decision import PLAN_MODE, REFERENCE_MODE

__all__ = ["MAX_BODY", "MAX_MESSAGE", "NO_TASK", "NO_TRAINEE", "NOTHING_TO_START", "REFUSALS", "ModeReply", "ModeRequest",
           "ProgressReply", "SessionReply", "SessionRequest", "SessionView", "SkillsReply", "TaskPathReply", "TraineesReply",
           "VehicleView"]

MAX_BODY = 16 * 1024  # bytes of a request body; the largest valid one is under 200
MAX_MESSAGE = 4 * 1024  # bytes of a WebSocket message from a client (/stream takes none)
FIXED_MODE = r"^fixed:(0(\.[0-9]+)?|1(\.0+)?|\.[0-9]+)$"  # fixed:ALPHA, ALPHA a decimal in [0, 1]


class SessionRequest(BaseModel):
    """``POST|PUT /session``: arm a session on ``task``; ``start`` "now" starts its clock on the next tick."""

    model_config = ConfigDict(extra="forbid", strict=True,
                              json_schema_extra={"examples": [{"task": "C", "trainee": "ann", "start": "at_start"}]})
    task: Literal[TASKS]
    trainee: str = Field("", max_length=64, pattern=r"^[^\x00-\x1f\x7f]*$")  # no control characters
    start: Literal["at_start", "now"] = "at_start"


class ModeRequest(BaseModel):
    """``PUT /mode``: one of the named modes, or ``fixed:ALPHA``."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [{"mode": "sd-sc"}]})
    mode: Literal[(*MODES, REFERENCE_MODE, PLAN_MODE)] | Annotated[str, Field(pattern=FIXED_MODE)]


class Reply(BaseModel):
    """An answer's documented fields; a field added later passes through until it is declared here."""

    model_config = ConfigDict(extra="allow")


class SessionView(Reply):
    task: Literal[TASKS]
    trainee: str
    state: Literal["armed", "guiding", "countdown", "active", "ended"]
    k: int | None  # ticks since the task's start
    length: int  # ticks of the task
    t: float | None  # s since the task's start
    end_reason: str | None
    countdown_s: float | None  # s left before the task starts, while counting down


class SessionReply(Reply):
    session: SessionView | None


class ModeReply(Reply):
    mode: str
    modes: list[str]


class VehicleView(Reply):
    """The vehicle's latest telemetry, position taken from where it last armed (as the task's path)."""

    position: list[float]  # m, NED: north, east, down
    velocity: list[float]  # m/s, NED
    attitude: list[float]  # rad: roll, pitch, yaw


class SkillsReply(Reply):
    t: float | None
    subskill: Literal[SUBSKILLS] | None
    confidence: float | None
    mode: str
    alpha: float
    assistance: float
    score: float | None
    scores: dict[Literal[SUBSKILLS], float | None]
    session: SessionView | None
    fallback: str | None
    mpc_status: str | None
    input: Literal["attitude", "sticks"] | None  # what the pilot flies: SET_ATTITUDE_TARGET or MANUAL_CONTROL
    vehicle_mode: str | None  # the PX4 main mode the vehicle reported ("offboard", "stabilized", "altctl", ...)
    note: str | None
    vehicle: VehicleView | None  # None before the vehicle's position and attitude are known


class TaskPathReply(Reply):
    """``GET /tasks/{task}/path``: the path the co-pilot holds a session of ``task`` to, one point per tick.

    A session's tick ``k`` indexes it: ``position[k]`` is where the trainee should be ``k`` ticks
    into the task, ``yaw[k]`` the heading. It is the expert distribution's mean (the MPC's
    reference), from where the vehicle last armed, as ``SkillsReply.vehicle``.
    """

    task: Literal[TASKS]
    tick_s: float
    position: list[list[float]]  # m, NED, one [n, e, d] per tick
    yaw: list[float]  # rad, one per tick


REFUSALS = {  # what a change may answer besides 2xx, for the OpenAPI schema
    400: {"description": "the co-pilot refuses it (say, a task this bundle lacks)"},
    413: {"description": f"body over {MAX_BODY} bytes"},
    422: {"description": "not JSON, or not the schema: unknown fields, wrong types, values outside it"},
}
NOTHING_TO_START = {409: {"description": "no session waits to start (none armed, or it is active or ended)"}}


class TraineeView(Reply):
    id: int
    name: str  # "" is the unnamed trainee
    sessions: int
    first: str | None  # ISO 8601 UTC start of the first session
    last: str | None


class TraineesReply(Reply):
    trainees: list[TraineeView]


class SubskillProgress(Reply):
    seconds: float  # in this sub-skill, as the classifier named it
    mean_score: float | None
    mean_assistance: float  # 1 - alpha
    tracking_rmse_m: float | None  # position RMSE from the task's expert reference


class SessionProgress(Reply):
    id: int
    task: str
    started: str  # ISO 8601 UTC
    duration_s: float  # flight time: ticks x 20 ms
    ticks: int
    task_fraction: float  # how far into the task it got: (last tick + 1) / the task's ticks
    mean_assistance: float
    tracking_rmse_m: float | None
    modes: list[str]
    bundle: str | None
    end_reason: str
    subskills: dict[Literal[SUBSKILLS], SubskillProgress]
    inputs: list[str]  # what the trainee flew with: "input/vehicle mode", e.g. "sticks/stabilized"


class ProgressReply(Reply):
    trainee: TraineeView
    sessions: list[SessionProgress]  # in the order flown


NO_TASK = {404: {"description": "this co-pilot's bundle has no such task"}}
NO_TRAINEE = {404: {"description": "the id is not a positive integer, or no trainee has it"}}
