"""Assertions on a ``Run`` that say what went wrong: which sub-skill, which frames, how many."""

from __future__ import annotations

import numpy as np

from copilot.testing.wire import verdict

__all__ = ["assert_assisted", "assert_byte_identical", "assert_never_unsafe"]

BOUNDARY_S = 0.001  # pilot frames this close to a decision whose alpha differs from the one before are not judged
SHOWN = 5  # offending frames listed in a failure


def assert_assisted(run, subskill: str, below: float = 0.7) -> None:
    """The co-pilot helped with ``subskill``: its mean alpha there (1: the pilot alone) is below ``below``."""
    alpha = run.mean_alpha
    if subskill not in alpha:
        raise AssertionError(f"the co-pilot never named {subskill!r} in this run; it named: {alpha or 'nothing'}")
    if not alpha[subskill] < below:
        others = ", ".join(f"{s} {a:.2f}" for s, a in sorted(alpha.items()))
        raise AssertionError(f"{subskill}: mean alpha {alpha[subskill]:.2f}, not below {below:g}: the co-pilot "
                             f"hardly assisted it (mean alpha per sub-skill: {others})")


def assert_never_unsafe(run) -> None:
    """No command reached the vehicle that the command guard would refuse or repair.

    A pilot's own frame the guard refuses never leaves the proxy (counted in ``/health``); what
    this checks is everything else that left: the pilot's frames sent on, the co-pilot's blends of
    them and the commands it added itself.
    """
    bad = [c for c in run.commands if c.refused is None and ((v := verdict(c.frame)).drop or v.repairs)]
    if bad:
        lines = [f"  {c.origin} frame seq {c.frame.seq} (msg {c.frame.msgid}) at {c.time:.3f}: "
                 f"{verdict(c.frame).drop or ', '.join(verdict(c.frame).repairs)}" for c in bad[:SHOWN]]
        raise AssertionError(f"{len(bad)} of {len(run.commands)} command frames that reached the vehicle are ones "
                             "the guard would refuse or repair:\n" + "\n".join(lines))


def assert_byte_identical(run) -> None:
    """Every pilot command flown at alpha 1 (the pilot alone) reached the vehicle byte for byte."""
    pilot = [c for c in run.commands if c.origin == "pilot" and c.refused is None]
    if not pilot:
        raise AssertionError("no pilot command in this run: nothing to compare")
    times = np.array([c.time for c in pilot])
    alpha = run.alpha_at(times)
    edge = _near_a_change(run, times)
    alone = [c for c, a, e in zip(pilot, alpha, edge) if a == 1.0 and not e]
    if not alone:
        raise AssertionError(f"none of the {len(pilot)} pilot commands was flown at alpha 1: nothing to compare "
                             f"(mean alpha per sub-skill: {run.mean_alpha})")
    changed = [c for c in alone if c.changed]
    if changed:
        lines = [f"  seq {c.frame.seq} (msg {c.frame.msgid}) at {c.time:.3f}"
                 + (f" (the guard repaired it: {', '.join(r)})" if (r := verdict(c.frame).repairs) else "")
                 for c in changed[:SHOWN]]
        raise AssertionError(f"{len(changed)} of {len(alone)} pilot commands flown at alpha 1 reached the vehicle "
                             "changed:\n" + "\n".join(lines))


def _near_a_change(run, unix_times: np.ndarray) -> np.ndarray:
    """Whether each time lies within ``BOUNDARY_S`` of a decision that changed the alpha pilot frames get."""
    t = run.decisions["t"].to_numpy(dtype=float) + run.clock_offset
    if len(t) < 2:
        return np.zeros(len(unix_times), dtype=bool)
    alpha = run.alpha_at(t + 1e-9)
    changes = t[1:][alpha[1:] != alpha[:-1]]
    if not len(changes):
        return np.zeros(len(unix_times), dtype=bool)
    i = np.clip(np.searchsorted(changes, unix_times), 1, len(changes)) - 1
    nearest = np.minimum(np.abs(unix_times - changes[i]), np.abs(unix_times - changes[np.clip(i + 1, 0, len(changes) - 1)]))
    return nearest < BOUNDARY_S
