"""The conventions every part of skill-copilot shares: one home, imported by copilot, sim and trainer.

Frames are world NED and body FRD, SI units, radians. The state is
``x = [p(3), v(3), roll, pitch, yaw, body rates(3)]`` and the control
``u = [roll_cmd, pitch_cmd, yaw_rate_cmd, thrust_N]``; the skill models see ``[x, u]``.
"""

from __future__ import annotations

SUBSKILLS = ("hover", "turn", "strafe", "ascend_descend", "slow_stop")
"""The five sub-skills of paper Table 1, in the order every index and one-hot uses."""
SUBSKILL_COLOURS = dict(zip(SUBSKILLS, ("tab:blue", "tab:purple", "tab:orange", "tab:green", "tab:brown")))
"""Matplotlib colours of the sub-skills in every figure (the dashboard's style.css uses the same)."""

TICK_HZ = 50
DT = 1.0 / TICK_HZ  # s, one tick: one pilot command, one simulator step, one co-pilot decision

STATE_DIM = 12
CONTROL_DIM = 4
FEATURE_DIM = STATE_DIM + CONTROL_DIM  # [x, u]

WINDOW = 150
"""Ticks of ``[x, u_h]`` the sub-skill classifier sees (paper III.B: L = 150, 3 s)."""

AUTHORITY_LEVELS = (0.1, 0.5, 1.0)
"""The pilot's control authority alpha for low, medium and high skill (paper II.E)."""

SCORE_THRESHOLDS = (0.3, 0.7)
"""Score upper bounds of low and medium skill: s <= 0.3 low, <= 0.7 medium, else high."""

TASKS = ("A", "B", "C")
"""The training tasks a bundle's expert distributions are keyed by (sim/tasks.py builds them)."""

MODES = ("nsc", "sd-sc", "md-sc")
"""Co-pilot modes: no shared control, single-dimensional (unconditioned D), multidimensional."""

CONFIDENCE_RULES = ("gate", "weight", "argmax")
"""How the classifier's uncertainty enters the skill scores (copilot.skills.scores)."""


def guide_text(task: str) -> str:
    """What the co-pilot tells a trainee whose session it guides to the task's start (a STATUSTEXT)."""
    return f"co-pilot: task {task}: fly to the start and hold"


def go_text(task: str) -> str:
    """What it says when the task's clock starts: ``copilot pilot`` waits for this after its guide text."""
    return f"co-pilot: task {task}: go"
