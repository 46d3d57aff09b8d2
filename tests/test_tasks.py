"""Tasks A-C: smooth, followable references whose designed segments have distinct signatures."""

import numpy as np
import pytest

from copilot.cli import main
from sim.dynamics import DT
from sim.tasks import SUBSKILLS, TAKEOFF_ALTITUDE, TASK_NAMES, _Builder, all_tasks, get_task, takeoff

TASKS = {task.name: task for task in all_tasks()}


def _ticks(task, name):
    return task.subskill == SUBSKILLS.index(name)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_reference_is_consistent_and_smooth(name):
    task = TASKS[name]
    # Velocity, acceleration and yaw rate are the derivatives of what they go with
    # (trapezoidal rule, so the check is second-order accurate).
    assert np.allclose(np.diff(task.position, axis=0) / DT, (task.velocity[1:] + task.velocity[:-1]) / 2, atol=2e-3)
    assert np.allclose(np.diff(task.velocity, axis=0) / DT, (task.acceleration[1:] + task.acceleration[:-1]) / 2, atol=1e-2)
    assert np.allclose(np.diff(task.yaw) / DT, (task.yaw_rate[1:] + task.yaw_rate[:-1]) / 2, atol=1e-3)
    # Continuous acceleration (no steps a vehicle could not follow) and within a gentle envelope.
    assert np.abs(np.diff(task.acceleration, axis=0)).max() < 0.2
    assert np.linalg.norm(task.acceleration, axis=1).max() < 4.0
    assert np.linalg.norm(task.velocity, axis=1).max() < 3.0


@pytest.mark.parametrize("name", TASK_NAMES)
def test_starts_and_ends_at_rest_above_takeoff_altitude(name):
    task = TASKS[name]
    assert np.allclose(task.position[0], [0.0, 0.0, -TAKEOFF_ALTITUDE])
    for tick in (0, -1):
        assert np.allclose(task.velocity[tick], 0.0) and task.yaw_rate[tick] == 0.0
    assert -task.position[:, 2].min() >= TAKEOFF_ALTITUDE - 1e-9
    assert np.abs(task.yaw).max() <= np.radians(135.0) + 1e-9  # wrapped yaw never jumps
    assert 40.0 <= task.duration <= 90.0
    # Past the end the final pose holds.
    assert task.at(len(task) + 50) == len(task) - 1


@pytest.mark.parametrize("name", TASK_NAMES)
def test_segments_tile_the_task_and_match_the_labels(name):
    task = TASKS[name]
    assert task.segments[0].start == 0 and task.segments[-1].stop == len(task)
    for before, after in zip(task.segments, task.segments[1:]):
        assert before.stop == after.start
    for segment in task.segments:
        assert 1.0 <= segment.duration <= 9.0
        assert (task.subskill[segment.start : segment.stop] == SUBSKILLS.index(segment.subskill)).all()


def test_tasks_contain_their_designed_subskills():
    present = {name: {SUBSKILLS[i] for i in np.unique(task.subskill)} for name, task in TASKS.items()}
    assert present["A"] == {"hover", "strafe"}
    assert present["B"] >= {"hover", "strafe", "ascend_descend"}
    assert present["C"] == set(SUBSKILLS)
    # B's helix coordinates axes: its strafe arcs move north and east at once.
    strafe = _ticks(TASKS["B"], "strafe")
    both = (np.abs(TASKS["B"].velocity[strafe, :2]) > 0.3).all(axis=1)
    assert both.mean() > 0.4


@pytest.mark.parametrize("name", TASK_NAMES)
def test_each_subskill_has_its_physical_signature(name):
    task = TASKS[name]
    speed = np.linalg.norm(task.velocity, axis=1)
    horizontal = np.linalg.norm(task.velocity[:, :2], axis=1)
    still = _ticks(task, "hover")
    assert np.allclose(task.velocity[still], 0.0) and np.allclose(task.yaw_rate[still], 0.0)
    turn = _ticks(task, "turn")
    if turn.any():
        assert np.allclose(task.velocity[turn], 0.0)
        assert (np.abs(task.yaw_rate[turn]) > 0.2).mean() > 0.6  # a constant-rate plateau
    strafe = _ticks(task, "strafe")
    assert np.allclose(task.velocity[strafe, 2], 0.0) and np.allclose(task.yaw_rate[strafe], 0.0)
    # Mostly at cruise: the speed sits on its segment's plateau.
    for segment in (s for s in task.segments if s.subskill == "strafe"):
        cruise = horizontal[segment.start : segment.stop]
        assert (np.abs(cruise - cruise.max()) < 0.05 * cruise.max()).mean() > 0.4
    climb = _ticks(task, "ascend_descend")
    if climb.any():
        assert np.allclose(task.velocity[climb, :2], 0.0) and np.allclose(task.yaw_rate[climb], 0.0)
        assert (np.abs(task.velocity[climb, 2]) > 0.3).mean() > 0.6
    for segment in (s for s in task.segments if s.subskill == "slow_stop"):
        profile = speed[segment.start : segment.stop + 1]
        assert profile[0] > 1.0 and profile[-1] < 1e-9
        assert (np.diff(profile) <= 1e-12).all()  # decelerates all the way
        assert segment.duration >= 3.0  # gently: far longer than a strafe's own ramp-out


def test_builder_refuses_impossible_plans():
    with pytest.raises(ValueError, match="forward motion"):
        _Builder("x", "x").slow_stop(3.0)
    with pytest.raises(ValueError, match="too short"):
        _Builder("x", "x").strafe(5.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="at rest"):
        _Builder("x", "x").strafe(5.0, 0.0, 4.0, stop=False).hover(2.0)
    with pytest.raises(ValueError, match="unknown task"):
        get_task("D")


def test_plot_tasks_writes_a_figure(tmp_path):
    out = tmp_path / "fig" / "tasks.png"
    assert main(["data", "plot-tasks", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_takeoff_climbs_from_the_ground_to_where_the_tasks_start():
    climb = takeoff()
    assert np.allclose(climb.position[0], 0.0) and np.allclose(climb.position[-1], get_task("C").position[0])
    assert np.allclose(climb.velocity[[0, -1]], 0.0)
    assert [s.subskill for s in climb.segments] == ["hover", "ascend_descend", "hover"]
