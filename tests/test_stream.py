"""The streaming classifier against torch: the numpy LSTM, the restart schedule, every answer's window."""

import numpy as np
import pytest
import torch

from copilot.conventions import STATE_DIM, WINDOW
from copilot.skills.bundle import Bundle, softmax, window_probabilities
from copilot.skills.features import Normaliser
from copilot.skills.lstm import NumpyLstm
from copilot.skills.models import ClassifierShape, SubskillClassifier
from copilot.skills.stream import StreamingClassifier, restart_of
from copilot.skills.window import WindowClassifier


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(3)
    return SubskillClassifier().eval()


@pytest.fixture(scope="module")
def features():
    rng = np.random.default_rng(4)
    return Normaliser(rng.normal(size=16), rng.uniform(0.5, 2.0, size=16))


def weights(module) -> dict:
    return {k: v.detach().numpy() for k, v in module.state_dict().items()}


def raw_ticks(n: int, seed: int = 5) -> np.ndarray:
    """A random walk of raw [x, u], so the LSTM's state carries something from tick to tick."""
    return np.cumsum(np.random.default_rng(seed).normal(scale=0.3, size=(n, 16)), axis=0)


def test_numpy_lstm_steps_equal_torch(model):
    x = np.random.default_rng(6).normal(size=(40, 16))
    with torch.no_grad():
        reference = model(torch.from_numpy(x).float()[None])[0].double().numpy()
    lstm = NumpyLstm(weights(model))
    state = lstm.zeros(2)
    for k, row in enumerate(x):
        if k == 20:  # a restarted sequence starts over: its outputs are a pass from tick 20
            state.restart(1)
            with torch.no_grad():
                restarted = model(torch.from_numpy(x[20:]).float()[None])[0].double().numpy()
        lstm.step(row, state)
        np.testing.assert_allclose(lstm.logits(state, 0), reference[k], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(lstm.logits(state, 1), reference[k] if k < 20 else restarted[k - 20],
                                   rtol=1e-4, atol=1e-5)


def test_numpy_lstm_takes_any_shape():
    torch.manual_seed(7)
    model = SubskillClassifier(ClassifierShape(hidden=8, layers=3)).eval()
    x = np.random.default_rng(8).normal(size=(12, 16))
    lstm = NumpyLstm(weights(model))
    state = lstm.zeros(1)
    for row in x:
        lstm.step(row, state)
    with torch.no_grad():
        expected = model.last_logits(torch.from_numpy(x).float()[None])[0].numpy()
    np.testing.assert_allclose(lstm.logits(state, 0), expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("window, states", [(WINDOW, 2), (WINDOW, 3), (10, 2), (9, 4)])
def test_every_answer_has_seen_between_a_stride_and_a_window_of_ticks(window, states):
    stride = window // states
    seen = np.array([tick - restart_of(tick, window, states) + 1 for tick in range(10 * window)])
    early = np.arange(len(seen)) < (states - 1) * stride
    assert (seen[early] == np.arange(len(seen))[early] + 1).all()  # every tick so far
    assert seen[~early].min() == (states - 1) * stride + 1 and seen[~early].max() == states * stride <= window


def test_each_streamed_answer_is_torch_on_the_window_it_names(model, features):
    """The construction is exact: tick k's answer is the model from a zero state over restart_of(k)..k."""
    xu = raw_ticks(3 * WINDOW + 17)
    stream = StreamingClassifier(NumpyLstm(weights(model)), features, min_ticks=1)
    streamed = np.array([stream.push(row[:STATE_DIM], row[STATE_DIM:]) for row in xu])
    expected = np.array([window_probabilities(model, features, xu[None, restart_of(k):k + 1])[0]
                         for k in range(len(xu))])
    np.testing.assert_allclose(streamed, expected, atol=1e-5)
    with torch.no_grad():  # before the first window fills, that window is every tick: the window classifier's
        prefix = softmax(model(torch.from_numpy(features(xu[None, :WINDOW])))[0].numpy())
    np.testing.assert_allclose(streamed[:WINDOW], prefix, atol=1e-5)


def test_no_answer_before_min_ticks_then_one_every_tick(model, features):
    bundle = Bundle.from_modules({"window": WINDOW}, model, {}, features, features, {})
    stream, window = bundle.streaming(min_ticks=50), WindowClassifier(bundle, min_ticks=50)
    xu = raw_ticks(60)
    answers = [(stream.push(r[:STATE_DIM], r[STATE_DIM:]), window.push(r[:STATE_DIM], r[STATE_DIM:])) for r in xu]
    assert all(s is None and w is None for s, w in answers[:49])
    for s, w in answers[49:]:
        assert s.shape == (5,) and s.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(answers[49][0], answers[49][1], atol=1e-5)  # a window call, the same window


def test_the_decision_core_names_what_the_offline_evaluation_names():
    """One path: the sub-skill the co-pilot names each tick is the trainer's online prediction."""
    from copilot.skills.bundle import load_bundle
    from copilot.skills.decision import DecisionConfig, DecisionCore
    from trainer.skill_metrics import online_predictions

    bundle = load_bundle()
    xu = bundle.features.mean + bundle.features.std * np.random.default_rng(9).normal(scale=0.5, size=(400, 16))
    core = DecisionCore(bundle, DecisionConfig(mode="nsc"))
    named = [core.step(k * 0.02, row[:STATE_DIM], row[STATE_DIM:]).subskill for k, row in enumerate(xu)]
    offline = online_predictions(bundle, xu)
    assert named[:49] == [None] * 49
    assert named[49:] == [bundle.subskills[z] for z in offline[49:]]


def test_the_torch_free_shapes_name_the_modules_tensors():
    from copilot.skills.models import Discriminator, DiscriminatorShape

    for shape in (ClassifierShape(), ClassifierShape(hidden=8, layers=3)):
        assert shape.tensors() == {k: tuple(v.shape) for k, v in SubskillClassifier(shape).state_dict().items()}
    for shape in (DiscriminatorShape(16, 5), DiscriminatorShape(23, 0, (7,))):
        assert shape.tensors() == {k: tuple(v.shape) for k, v in Discriminator(shape).state_dict().items()}


def test_the_service_loads_the_bundle_and_decides_without_importing_torch():
    """Importing torch costs seconds and hundreds of MB (bench/startup.py); the co-pilot needs none of it."""
    import subprocess
    import sys

    script = """
import sys
import numpy as np
from copilot.service import CopilotOptions, build_core
from copilot.skills.blend import VehicleSpec
core = build_core(CopilotOptions(mode="fixed:0.5"), VehicleSpec())
core.start_session("C", immediate=True)
x = np.zeros(12)
x[:3] = core.sessions.starts["C"]
for k in range(60):
    d = core.step(k * 0.02, x, np.array([0.0, 0.0, 0.0, 14.7]))
assert d.subskill is not None and d.mpc_status is not None, d  # scored and solved (in time or not: a wall clock)
assert "torch" not in sys.modules, sorted(m for m in sys.modules if m.startswith("torch"))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
