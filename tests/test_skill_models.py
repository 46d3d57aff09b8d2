"""The skill models' parts against hand-made cases: loss terms, the numpy forward, samplers, metrics."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from copilot.conventions import SUBSKILLS
from copilot.skills.features import FEATURE_NAMES, Normaliser, tracking_error
from copilot.skills.mlp import NumpyMlp
from copilot.skills.models import Discriminator, DiscriminatorShape, SubskillClassifier
from trainer.datasets import FEATURE_COLUMNS
from trainer.expert_distributions import clip_eigenvalues
from trainer.skill_data import BalancedSampler, chunk_starts
from trainer.skill_losses import condition_aware_loss, gradient_penalty, identity_loss, weight_norm, wrong_subskills
from trainer.skill_metrics import auc, confusion


def softplus(v: float) -> float:
    return math.log1p(math.exp(v))


def test_feature_names_are_the_dataset_columns():
    assert FEATURE_NAMES == FEATURE_COLUMNS


def test_identity_loss_is_expert_nll_plus_novice_nll():
    expert, novice = torch.tensor([2.0, -1.0]), torch.tensor([0.5])
    expected = (softplus(-2.0) + softplus(1.0)) / 2 + softplus(0.5)  # -log sigmoid(a) = softplus(-a)
    assert identity_loss(expert, novice).item() == pytest.approx(expected, rel=1e-6)


def test_condition_aware_loss_pushes_mismatched_pairs_to_zero():
    assert condition_aware_loss(torch.tensor([0.0, 3.0])).item() == pytest.approx((math.log(2) + softplus(3.0)) / 2)


def test_weight_norm_is_the_squared_norm_of_every_parameter():
    layer = nn.Linear(2, 1)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([[3.0, -4.0]]))
        layer.bias.fill_(2.0)
    assert weight_norm(layer).item() == pytest.approx(29.0)


def test_gradient_penalty_of_a_linear_d_is_norm_of_w_minus_one_squared():
    w = torch.tensor([0.6, -0.8, 2.0])  # |w| = sqrt(4 + 1) = 2.236...
    inputs = torch.randn(7, 3)
    penalty = gradient_penalty(lambda v: v @ w + 1.5, inputs)
    assert penalty.item() == pytest.approx((math.sqrt(5.0) - 1.0) ** 2, rel=1e-6)
    assert gradient_penalty(lambda v: v @ (w / w.norm()), inputs).item() == pytest.approx(0.0, abs=1e-12)


def test_gradient_penalty_is_differentiable_in_the_weights():
    w = torch.tensor([2.0, 0.0], requires_grad=True)
    gradient_penalty(lambda v: v @ w, torch.randn(4, 2)).backward()
    assert w.grad[0].item() == pytest.approx(2.0)  # d/dw0 (|w| - 1)^2 = 2 (|w| - 1) w0 / |w| = 2


def test_wrong_subskills_never_repeat_the_true_one_and_reach_every_other():
    z = torch.full((2000,), 3)
    wrong = wrong_subskills(z, len(SUBSKILLS), torch.Generator().manual_seed(0))
    assert not (wrong == 3).any()
    assert set(wrong.tolist()) == {0, 1, 2, 4}


@pytest.mark.parametrize("shape", [DiscriminatorShape(16, 5), DiscriminatorShape(16, 0), DiscriminatorShape(23, 5)])
def test_numpy_forward_equals_torch(shape):
    torch.manual_seed(1)
    model = Discriminator(shape).eval()
    inputs = np.random.default_rng(2).normal(size=(64, shape.inputs + shape.conditions))
    with torch.no_grad():
        reference = torch.sigmoid(model.net(torch.from_numpy(inputs).float())).squeeze(-1).double().numpy()
    np.testing.assert_allclose(NumpyMlp.from_state({f"net.{k}": v.numpy() for k, v in model.net.state_dict().items()})(inputs), reference, rtol=1e-5, atol=1e-6)


def test_classifier_prefix_outputs_equal_shorter_windows():
    """Online evaluation relies on it: tick k of a pass from a zero state is the window ending at k."""
    torch.manual_seed(0)
    model = SubskillClassifier().eval()
    x = torch.randn(1, 40, 16)
    with torch.no_grad():
        full = model(x)[0]
        np.testing.assert_allclose(model.last_logits(x[:, :17])[0], full[16], atol=1e-5)
        np.testing.assert_allclose(model.last_logits(x)[0], full[-1], atol=1e-5)


def test_chunks_tile_runs_without_overlap():
    starts = chunk_starts([1000, 150, 450], 200, np.random.default_rng(0))
    for run, length in ((0, 1000), (2, 450)):
        mine = np.sort(starts[starts[:, 0] == run, 1])
        assert np.all(np.diff(mine) == 200) and mine[0] < 200 and mine[-1] + 200 <= length
    assert not (starts[:, 0] == 1).any()  # shorter than a chunk


def test_balanced_batches_have_equal_cells():
    expert = np.repeat([True, False], 500)
    label = np.concatenate([np.zeros(450, int), np.arange(50) % 5, np.arange(500) % 5])
    index = BalancedSampler(expert, label)(250, np.random.default_rng(0))
    counts = np.bincount(expert[index] * 5 + label[index], minlength=10)
    np.testing.assert_array_equal(counts, 25)


def test_auc_and_confusion_on_hand_cases():
    assert auc(np.array([0.9, 0.8]), np.array([0.1, 0.2])) == 1.0
    assert auc(np.array([0.5]), np.array([0.5])) == 0.5
    assert auc(np.array([0.1, 0.6]), np.array([0.5, 0.2])) == 0.5
    np.testing.assert_array_equal(confusion(np.array([0, 1, 1]), np.array([0, 0, 1]), 2), [[1, 0], [1, 1]])


def test_tracking_error_wraps_the_heading():
    state = np.zeros(12)
    state[0], state[8] = 2.0, math.pi - 0.1
    reference = np.zeros(7)
    reference[6] = -math.pi + 0.1
    np.testing.assert_allclose(tracking_error(state, reference), [2, 0, 0, 0, 0, 0, -0.2], atol=1e-12)


def test_normaliser_fits_and_round_trips():
    values = np.column_stack([np.arange(5.0), np.full(5, 3.0)])
    norm = Normaliser.fit(values)
    out = norm(values)
    assert out[:, 0].mean() == pytest.approx(0.0, abs=1e-6) and np.all(out[:, 1] == 0)
    again = Normaliser.from_dict(norm.as_dict(), 2)
    np.testing.assert_array_equal(again.std, norm.std)
    with pytest.raises(ValueError, match="3 entries"):
        Normaliser.from_dict(norm.as_dict(), 3)


def test_clipped_covariance_keeps_directions_and_bounds_eigenvalues():
    rotation = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    cov = rotation @ np.diag([0.0, 0.5, 9.0]) @ rotation.T
    clipped = clip_eigenvalues(cov[None], 1e-3, 4.0)[0]
    np.testing.assert_allclose(np.linalg.eigvalsh(clipped), [1e-3, 0.5, 4.0], atol=1e-9)
    np.testing.assert_allclose(clipped @ rotation[:, 1], 0.5 * rotation[:, 1], atol=1e-9)
