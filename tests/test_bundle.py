"""Bundle I/O: the contract's calls on the shipped bundle, round trips, and bad bundles rejected."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from copilot.assist.mpc import Mpc
from copilot.cli import main as cli_main
from copilot.conventions import FEATURE_DIM, SUBSKILLS, WINDOW
from copilot.skills.bundle import (
    DEFAULT_BUNDLE,
    DISCRIMINATORS,
    FORMAT_VERSION,
    BundleError,
    ExpertDistribution,
    load_bundle,
    save_bundle,
)
from copilot.skills.features import Normaliser
from copilot.skills.models import Discriminator, DiscriminatorShape, SubskillClassifier
from sim.dynamics import MultirotorParams
from sim.tasks import get_task
from trainer.bundle_plan import add_plans
from trainer.skill_metrics import window_predictions
from trainer.train_skills import SkillsConfig, training_manifest


@pytest.fixture(scope="module")
def shipped():
    return load_bundle()


@pytest.fixture()
def folder(tmp_path):
    """A bundle of freshly initialised models, written by save_bundle."""
    torch.manual_seed(0)
    ticks = 60
    expert = {"A": ExpertDistribution(np.zeros((ticks, 3)), np.tile(np.eye(3), (ticks, 1, 1)), np.zeros(ticks),
                                     np.zeros(ticks, dtype=np.int8))}
    return save_bundle(tmp_path / "bundle", SubskillClassifier(), {k: Discriminator(s) for k, s in DISCRIMINATORS.items()},
                       Normaliser(np.zeros(16), np.ones(16)), Normaliser(np.zeros(7), np.ones(7)), expert,
                       training={"seed": 0}, metrics={})


def flight_window(n: int = WINDOW) -> np.ndarray:
    rng = np.random.default_rng(0)
    window = np.zeros((n, FEATURE_DIM))
    window[:, 2] = -5.0  # 5 m up
    window[:, 15] = 14.7  # about hover thrust, N
    return window + rng.normal(scale=0.01, size=window.shape)


def test_the_shipped_bundle_answers_the_contract(shipped):
    assert shipped.window == WINDOW and shipped.subskills == SUBSKILLS
    for n in (1, 40, WINDOW):
        p = shipped.classify(flight_window(n))
        assert p.shape == (5,) and p.dtype == np.float64 and p.sum() == pytest.approx(1.0)
    x, u = flight_window(1)[0, :12], flight_window(1)[0, 12:]
    conditional, reference = shipped.score_conditional(x, u), shipped.score_reference(x, u, np.zeros(7))
    assert conditional.shape == reference.shape == (5,)
    assert np.all((0 <= conditional) & (conditional <= 1)) and np.all((0 <= reference) & (reference <= 1))
    assert 0.0 <= shipped.score_unconditioned(x, u) <= 1.0
    with pytest.raises(ValueError, match="window must be"):
        shipped.classify(flight_window(WINDOW + 1))


def test_the_shipped_expert_distributions_drive_the_mpc(shipped):
    assert sorted(shipped.expert) == ["A", "B", "C"]
    dist = shipped.expert["B"]
    mpc = Mpc(MultirotorParams(), dist.mean, dist.cov, dist.yaw)
    state = np.zeros(12)
    state[0:3], state[8] = dist.mean[0], dist.yaw[0]
    assert mpc.solve(state, 0).ok


def test_the_shipped_manifest_is_what_the_pipeline_writes(shipped, folder):
    manifest = shipped.manifest
    written = json.loads((folder / "manifest.json").read_text())
    assert set(manifest) == set(written) and manifest["format_version"] == FORMAT_VERSION
    assert set(manifest["files"]) == set(written["files"]) and manifest["models"] == written["models"]
    rebuilt = training_manifest(SkillsConfig(seed=0, holdout=tuple(manifest["training"]["holdout"])))
    assert manifest["training"] == rebuilt, "retrain the default bundle: copilot train all --seed 0 --bundle ..."


def test_a_saved_bundle_loads_with_the_same_outputs(folder):
    bundle = load_bundle(folder)
    again = load_bundle(folder)
    window = flight_window()
    np.testing.assert_array_equal(bundle.classify(window), again.classify(window))
    with torch.no_grad():
        logits = bundle.classifier(torch.from_numpy(window[None]).float())[0, -1].double()
    np.testing.assert_allclose(bundle.classify(window), torch.softmax(logits, -1).numpy(), atol=1e-6)


def rewrite_manifest(folder, **changes):
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest.update(changes)
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_a_corrupt_file_is_rejected_by_its_hash(folder):
    data = bytearray((folder / "conditional.safetensors").read_bytes())
    data[-1] ^= 0xFF
    (folder / "conditional.safetensors").write_bytes(bytes(data))
    with pytest.raises(BundleError, match="conditional.safetensors: sha256 does not match"):
        load_bundle(folder)


def test_another_format_version_is_rejected(folder):
    rewrite_manifest(folder, format_version=FORMAT_VERSION + 1)
    with pytest.raises(BundleError, match=f"'format_version' is {FORMAT_VERSION + 1}; this package expects {FORMAT_VERSION}"):
        load_bundle(folder)


def strip_plans(folder, tasks):
    """Make ``folder`` a format-1 bundle: expert.npz without the plans, the manifest rehashed."""
    with np.load(folder / "expert.npz") as arrays:
        kept = {name: arrays[name] for name in arrays.files if not name.endswith("_subskill")}
    np.savez_compressed(folder / "expert.npz", **kept)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"]["expert.npz"] = hashlib.sha256((folder / "expert.npz").read_bytes()).hexdigest()
    rewrite_manifest(folder, format_version=1, files=manifest["files"], tasks=tasks)


def test_a_format_1_bundle_is_upgraded_with_the_task_plans_without_retraining(tmp_path):
    folder = Path(shutil.copytree(DEFAULT_BUNDLE, tmp_path / "old"))
    strip_plans(folder, ["A", "B", "C"])
    with pytest.raises(BundleError, match="'format_version' is 1; this package expects 2"):
        load_bundle(folder)
    weights = {name: (folder / name).read_bytes() for name in ("classifier.safetensors", "conditional.safetensors")}
    upgraded = load_bundle(add_plans(folder))
    for task in "ABC":
        np.testing.assert_array_equal(upgraded.expert[task].subskill, get_task(task).subskill)
        np.testing.assert_array_equal(upgraded.expert[task].mean, load_bundle().expert[task].mean)
    assert all((folder / name).read_bytes() == data for name, data in weights.items())


def test_a_bundle_of_other_tasks_is_not_given_today_s_plans(folder):
    strip_plans(folder, ["A"])
    with pytest.raises(BundleError, match="task A has 2476 ticks, the bundle's expert distribution 60"):
        add_plans(folder)


@pytest.mark.parametrize("plan, problem", [(np.full(60, 5, np.int8), "indices in \\[0, 5\\)"),
                                           (np.zeros(60), "integer sub-skill indices"),
                                           (np.zeros(59, np.int8), "subskill \\(59,\\)")])
def test_a_bad_plan_is_rejected(folder, plan, problem):
    with np.load(folder / "expert.npz") as arrays:
        kept = {name: arrays[name] for name in arrays.files}
    np.savez_compressed(folder / "expert.npz", **{**kept, "A_subskill": plan})
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"]["expert.npz"] = hashlib.sha256((folder / "expert.npz").read_bytes()).hexdigest()
    rewrite_manifest(folder, files=manifest["files"])
    with pytest.raises(BundleError, match=problem):
        load_bundle(folder)


def test_other_subskill_names_are_rejected(folder):
    rewrite_manifest(folder, subskills=["hover", "turn", "strafe", "climb", "slow_stop"])
    with pytest.raises(BundleError, match="'subskills'"):
        load_bundle(folder)


def test_a_missing_file_is_named(folder):
    (folder / "expert.npz").unlink()
    with pytest.raises(BundleError, match="missing file expert.npz"):
        load_bundle(folder)


def test_wrong_tensor_shapes_are_named(folder):
    torch.manual_seed(0)
    small = Discriminator(DiscriminatorShape(16, 5, (32, 16, 8)))
    save_file(small.state_dict(), str(folder / "reference.safetensors"))
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"]["reference.safetensors"] = hashlib.sha256((folder / "reference.safetensors").read_bytes()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match=r"reference.safetensors: tensors do not match the model: net.0.bias \(32,\)"):
        load_bundle(folder)


def test_wrong_model_inputs_are_rejected(folder):
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["models"]["unconditioned"]["conditions"] = 5
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="'unconditioned' takes 16 inputs \\+ 5 conditions; expected 16 \\+ 0"):
        load_bundle(folder)


def test_not_a_bundle(tmp_path):
    with pytest.raises(BundleError, match="not a folder"):
        load_bundle(tmp_path / "nothing")
    with pytest.raises(BundleError, match="no manifest.json"):
        load_bundle(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(BundleError, match="not valid JSON"):
        load_bundle(tmp_path)


def test_bundle_show_prints_the_manifest_and_metrics(capsys):
    assert cli_main(["bundle", "show", str(DEFAULT_BUNDLE)]) == 0
    out = capsys.readouterr().out
    assert f"bundle format {FORMAT_VERSION}" in out and "held-out pilots" in out and "classifier, held-out pilots" in out


def test_bundle_show_reports_a_bad_bundle_without_a_traceback(folder, capsys):
    (folder / "classifier.safetensors").unlink()
    assert cli_main(["bundle", "show", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "error: " in err and "missing file classifier.safetensors" in err and "Traceback" not in err


def test_the_docs_state_the_shipped_figures(shipped):
    """The training page's skill-model tables are the shipped manifest's metrics (retrain -> update both)."""
    readme = (Path(__file__).parents[1] / "docs" / "training.md").read_text()
    classifier = shipped.manifest["metrics"]["classifier"]
    for group in ("expert", "novice"):
        r = classifier[group]
        assert f"| held-out {group} | {100 * r['accuracy_hsmm']:.1f}% | {100 * r['accuracy_designed']:.1f}% |" in readme
    holdout = {k: d["holdout"] for k, d in shipped.manifest["metrics"]["discriminators"].items()}
    lowest_auc = " | ".join(f"{min(v['auc'] for v in holdout[k].values()):.3f}" for k in DISCRIMINATORS)
    assert f"(target >= 0.95) | {lowest_auc} |" in readme


def test_window_predictions_are_the_bundle_called_every_few_ticks(folder):
    """The evaluation's fast path (a prefix pass, then batched windows) equals calling classify online."""
    bundle = load_bundle(folder)
    xu = flight_window(WINDOW + 60) + np.random.default_rng(1).normal(scale=0.3, size=(WINDOW + 60, FEATURE_DIM))
    every = 7
    named = window_predictions(bundle, xu, every, batch=16)
    called = {k: bundle.classify(xu[max(0, k - WINDOW + 1):k + 1]).argmax() for k in range(0, len(xu), every)}
    np.testing.assert_array_equal(named, [called[k - k % every] for k in range(len(xu))])
