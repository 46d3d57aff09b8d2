"""Whether the shipped bundle was trained on today's tasks: tests that fly a task through its expert
paths need it, and skip (naming the cause) when it does not; test_decision.py's
test_the_shipped_bundle_matches_the_tasks fails on that cause itself."""

import numpy as np
import pytest


def _matches() -> bool:
    from copilot.skills.bundle import load_bundle
    from sim.tasks import get_task

    expert = load_bundle().expert
    return all(len(e.mean) == len(get_task(name)) and np.allclose(e.mean[0], get_task(name).position[0], atol=0.5)
               for name, e in expert.items())


trained_on_the_tasks = pytest.mark.skipif(
    not _matches(), reason="the shipped bundle's expert paths are not today's tasks (retrain it)")
