"""A person's flight, scripted: ``copilot pilot --input manual`` sends what QGroundControl's joystick
sends (MANUAL_CONTROL at 25 Hz, axes truncated to int16, throttle 0..1000, STABILIZED by
MAV_CMD_DO_SET_MODE) to ``make demo``'s service over UDP, with the session ``make demo`` arms
(task C) and no script calling the API.

Real parts: ``copilot demo``'s service (simulator, proxy, co-pilot, uvicorn API) in a thread, with
a tlog of every frame, and ``copilot pilot`` as a subprocess on 127.0.0.1.
"""

import re

import numpy as np
import pytest
from bundles import trained_on_the_tasks
from test_copilot_e2e import CopilotThread, options, pilot

from copilot.mavlink.manual_control import MANUAL_CONTROL
from copilot.mavlink.tlog import read_tlog
from copilot.proxy import ProxyConfig

COPILOT = 191  # the co-pilot's own component: what it adds, it sends as itself


# How often an expert on sticks is left alone, and that its frames at alpha 1 reach the vehicle byte for
# byte (frame by frame, through the same proxy core), is judged in lockstep (tests/test_sticks_eval.py). In
# real time the same flight (expert-1, seed 1, task C) is left alone in 58% to 98% of its ticks over sticks
# (44% to 90% over attitude targets), at 2x and at 1x: its strafe dips under the threshold, and the
# co-pilot's assistance then makes the pilot look less expert (bench/expert_alone.py; docs/hand-flying.md,
# "An expert on sticks").


def fly_by_hand(tmp_path, profile: str):
    """(pilot output, every decision, the tlog's MANUAL_CONTROL frames from the pilot)."""
    tlog = tmp_path / "flight.tlog"
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0, tlog=tlog)
    with CopilotThread(config, options(mode="md-sc", task="C"), builtin_vehicle=True, speed=2.0) as service:
        with pilot(service, profile, "--input", "manual") as flight:
            output = flight.communicate()[0]
        decisions = list(service.decisions)
    assert flight.returncode == 0, "\n".join(output.splitlines()[-15:])
    sticks = [frame for _, frame in read_tlog(tlog) if frame.msgid == MANUAL_CONTROL and frame.compid != COPILOT]
    return output, decisions, sticks


def re_encoded(sticks) -> int:
    """How many of the pilot's frames went to the vehicle changed: the proxy records each pilot frame as
    it came and, right after, its re-encoding (same source and sequence number, other bytes)."""
    return sum(1 for before, after in zip(sticks, sticks[1:])
               if after.seq == before.seq and after.sysid == before.sysid and after.raw != before.raw)


@pytest.mark.slow
@trained_on_the_tasks
def test_a_novice_on_sticks_is_armed_in_stabilized_guided_started_and_assisted(tmp_path):
    output, decisions, sticks = fly_by_hand(tmp_path, "novice-2")
    flown = [d for d in decisions if d.k is not None]
    said = re.findall(r"co-pilot: task C.*", output)
    assert said[:5] == ["co-pilot: task C: fly to the start and hold", "co-pilot: task C in 3", "co-pilot: task C in 2",
                        "co-pilot: task C in 1", "co-pilot: task C: go"], said
    assert len(flown) > 4000 and {d.input for d in flown} == {"sticks"}
    assert {d.vehicle_mode for d in flown} == {"stabilized"}
    mean_alpha = float(np.mean([d.alpha for d in flown]))
    assert mean_alpha < 0.7, mean_alpha
    assert re_encoded(sticks) > 0.3 * len(sticks) / 2, "assisted sticks go out re-encoded"
    print(output.splitlines()[-1], f"mean alpha {mean_alpha:.2f}")
