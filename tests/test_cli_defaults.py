"""Every `copilot` default and choice is the one of the code it configures.

The CLI imports the co-pilot's own values; the trainer's and the simulator's it spells out, so
that `copilot --help` imports neither torch nor the simulator, and this test holds each of those
to its dataclass or signature. An option with a default that is in neither table fails here until
it is added.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
from pathlib import Path

import pytest

from copilot.cli import build_parser
from copilot.cli.proxy import DEMO_TASK
from copilot.options import DEFAULT_API, DEFAULT_VEHICLE, CopilotOptions
from copilot.proxy import ProxyConfig
from copilot.service import serve
from copilot.skills.authority import AUTHORITIES
from copilot.conventions import CONFIDENCE_RULES
from sim.endpoint import run_vehicle
from sim.pilot_endpoint import GCS_SYSTEM_ID
from sim.pilot_session import INPUTS, PilotSession
from sim.vehicle import Home
from trainer.datasets import GenerateConfig
from trainer.evaluate import SCENARIOS, EvalConfig
from trainer.labels import DEFAULT_HSMM, LabelConfig
from trainer.pilot_report import measure
from trainer.train_skills import SkillsConfig


def parameter(function, name):
    return inspect.signature(function).parameters[name].default


GENERATE, LABELS, SKILLS, EVAL = GenerateConfig(), LabelConfig(), SkillsConfig(), EvalConfig()
OPTIONS, PROXY = CopilotOptions(), ProxyConfig()
COPILOT = {"mode": OPTIONS.mode, "authority": OPTIONS.authority, "confidence": OPTIONS.confidence,
           "trainee": OPTIONS.trainee, "api": DEFAULT_API, "stats_every": PROXY.stats_every_s}
SKILL_OPTIONS = {"data": SKILLS.data, "out": SKILLS.out, "seed": SKILLS.seed, "device": SKILLS.device,
                 "threads": SKILLS.threads}

SOURCED = {
    ("data", "generate"): {"out": GENERATE.out, "seed": GENERATE.seed, "tasks": list(GENERATE.tasks)},
    ("data", "plot-pilots"): {"repeats": parameter(measure, "repeats")},
    ("train", "hsmm"): {
        "data": LABELS.data, "datasets": list(LABELS.datasets), "smooth": LABELS.smooth, "stride": LABELS.stride,
        "seed": LABELS.seed, "chains": LABELS.chains, "max_states": DEFAULT_HSMM.max_states,
        "trunc": DEFAULT_HSMM.trunc, "dur_prior": [DEFAULT_HSMM.dur_alpha0, DEFAULT_HSMM.dur_beta0],
        "max_sweeps": DEFAULT_HSMM.max_sweeps, "min_sweeps": DEFAULT_HSMM.min_sweeps, "tol": DEFAULT_HSMM.tol,
        "trace_every": LABELS.trace_every},
    ("train", "classifier"): SKILL_OPTIONS,
    ("train", "discriminator"): SKILL_OPTIONS,
    ("train", "all"): SKILL_OPTIONS,
    ("pilot",): {"seed": parameter(PilotSession, "seed"), "system_id": GCS_SYSTEM_ID,
                 "input": parameter(PilotSession, "input")},
    ("eval",): {"out": EVAL.out, "tasks": list(EVAL.tasks), "seed": EVAL.seed},
    ("sim",): {"speed": parameter(run_vehicle, "speed"), "system_id": parameter(run_vehicle, "system_id"),
               "home": dataclasses.astuple(Home()), "autopilot": parameter(run_vehicle, "autopilot"),
               "guid_options": parameter(run_vehicle, "guid_options")},
    ("proxy",): {"vehicle": PROXY.vehicle, **COPILOT},
    ("demo",): {"speed": parameter(serve, "speed"), "task": DEMO_TASK, "autopilot": parameter(serve, "autopilot"),
                **COPILOT},
}
"""Each command's defaults that belong to other code, with the value that code holds."""

CLI_ONLY = {
    ("data", "plot-tasks"): {"out": "data/tasks.png"},
    ("data", "plot-pilots"): {"out": "data/pilots.png", "group": "uneven", "baseline": "progressive-10"},
    ("pilot",): {"profile": "novice-2", "task": "C", "connect": "udpin:0.0.0.0:14540"},
    ("eval",): {"scenario": "all"},
}
"""Defaults no other code holds: what the command does when not told."""

CHOICES = {
    (("proxy",), "authority"): tuple(AUTHORITIES),
    (("proxy",), "confidence"): CONFIDENCE_RULES,
    (("pilot",), "input"): INPUTS,
    (("eval",), "scenario"): (*SCENARIOS, "all"),
}


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(path, parser) of every command that runs something, depth first."""
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subparsers:
        yield path, parser
    for action in subparsers:
        for name, child in action.choices.items():
            yield from commands(child, path + (name,))


def defaults(parser: argparse.ArgumentParser) -> dict[str, object]:
    """The options that default to a value (not None, not a switch's False), as the handler sees it."""
    found = {}
    for action in parser._actions:
        if any(action.default is v for v in (None, False, argparse.SUPPRESS)) or action.dest in ("help", "api_token"):
            continue  # --api-token defaults to $COPILOT_API_TOKEN, read when the parser is built
        value = action.default
        found[action.dest] = action.type(value) if isinstance(value, str) and callable(action.type) else value
    return found


PARSERS = dict(commands(build_parser()))


@pytest.mark.parametrize("path", list(PARSERS), ids=" ".join)
def test_every_default_is_the_one_of_the_code_it_configures(path):
    expected = {**CLI_ONLY.get(path, {}), **SOURCED.get(path, {})}
    found = defaults(PARSERS[path])
    assert set(found) == set(expected), "an option's default is in neither SOURCED nor CLI_ONLY (or is gone)"
    for dest, value in expected.items():
        got = found[dest]
        assert (Path(got) if isinstance(value, Path) else got) == value, dest


@pytest.mark.parametrize(("path", "dest"), list(CHOICES), ids=lambda key: " ".join(key) if isinstance(key, tuple) else key)
def test_choices_are_the_ones_the_code_accepts(path, dest):
    (action,) = [a for a in PARSERS[path]._actions if a.dest == dest]
    assert tuple(action.choices) == CHOICES[(path, dest)]


def test_the_demo_takes_the_proxys_copilot_choices():
    for dest in ("authority", "confidence", "mode"):
        proxy, demo = ([a for a in PARSERS[(name,)]._actions if a.dest == dest][0] for name in ("proxy", "demo"))
        assert (proxy.choices, proxy.default) == (demo.choices, demo.default)


def test_help_texts_show_the_defaults():
    text = PARSERS[("proxy",)].format_help()
    assert f"{ProxyConfig().max_thrust:.2f}" in text and DEFAULT_VEHICLE in text and DEFAULT_API in text
