"""The skill-model pipeline end to end on tiny real data: simulator -> HSMM labels -> `copilot train`."""

import dataclasses
import json
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from copilot.cli import main as cli_main
from copilot.skills.bundle import load_bundle
from trainer.datasets import GenerateConfig, generate
from trainer.labels import DEFAULT_HSMM, LabelConfig, label_datasets
from trainer.skill_data import DataError, load_labelled, split_by_pilot

ROOT = Path(__file__).resolve().parents[1]
BIN = "/venv-bin"  # a stand-in for the Makefile's venv: the steps run in this interpreter instead


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Expert and novice runs of task A, one per pilot, labelled by a short HSMM fit."""
    folder = tmp_path_factory.mktemp("skills-data")
    generate(GenerateConfig(out=folder, datasets=("expert", "novice"), tasks=("A",), runs=1, progress=False))
    hsmm = dataclasses.replace(DEFAULT_HSMM, max_states=10, min_sweeps=5, max_sweeps=5)
    label_datasets(LabelConfig(data=folder, chains=1, hsmm=hsmm, progress=False, trace_every=0, figure=False))
    return folder


def test_quick_training_writes_a_bundle_that_loads(data, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli_main(["train", "all", "--quick", "--data", str(data), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "held-out pilots: expert-6, novice-6" in printed and "AUC" in printed
    bundle = load_bundle(out / "bundle")
    assert sorted(bundle.expert) == ["A"] and bundle.manifest["training"]["holdout"] == ["expert-6", "novice-6"]
    assert bundle.classify(np.zeros((10, 16)) + 1e-3).sum() == pytest.approx(1.0)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["discriminators"]) == {"conditional", "unconditioned", "reference"}
    for name in ("classifier", "discriminator_conditional", "discriminator_unconditioned", "discriminator_reference"):
        rows = json.loads((out / f"{name}.json").read_text())
        assert len(rows) == 3 and all(k.startswith(("epoch", "losses/", "metrics/")) for k in rows[0])
        assert (out / f"{name}.csv").is_file() and (out / f"{name}_losses.png").is_file()
    assert (out / "confusion.png").is_file()


def test_the_held_out_pilots_never_reach_training(data):
    runs = load_labelled(data, "expert") + load_labelled(data, "novice")
    train, held = split_by_pilot(runs, ("expert-6", "novice-6"))
    assert {r.pilot for r in held} == {"expert-6", "novice-6"}
    assert not {r.pilot for r in train} & {r.pilot for r in held}


def test_missing_labels_are_a_clear_error(tmp_path, capsys):
    generate(GenerateConfig(out=tmp_path, datasets=("expert",), tasks=("A",), runs=1, progress=False))
    with pytest.raises(DataError, match="labels not found"):
        load_labelled(tmp_path, "expert")
    assert cli_main(["train", "classifier", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    said = capsys.readouterr().err
    assert "dataset not found" in said and "copilot data generate --out" in said and "copilot train hsmm" in said


def test_cuda_is_refused_cleanly_when_absent(data, tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    assert cli_main(["train", "all", "--quick", "--device", "cuda", "--data", str(data), "--out", str(tmp_path)]) == 2
    assert "no CUDA device" in capsys.readouterr().err


def test_the_streaming_classifier_is_within_a_point_of_the_window_classifier(data, tmp_path):
    """Held-out accuracy, against the HSMM labels and the designed segments, streamed every tick vs the
    window classifier every 5th tick: the construction changes the cost, not what the model knows."""
    from copilot.conventions import SUBSKILLS, WINDOW
    from copilot.skills.bundle import Bundle
    from copilot.skills.features import Normaliser
    from trainer.run_log import RunLog
    from trainer.skill_data import stack
    from trainer.skill_metrics import accuracies, online_predictions, window_predictions
    from trainer.train_classifier import ClassifierConfig, train_classifier

    runs = load_labelled(data, "expert") + load_labelled(data, "novice")
    train, held = split_by_pilot(runs, ("expert-6", "novice-6"))
    features = Normaliser.fit(stack(train)["xu"])
    config = ClassifierConfig(epochs=10, chunks_per_epoch=192)
    model = train_classifier(config, train, held, features, RunLog(tmp_path, "classifier"),
                             np.random.default_rng(0), progress=False)
    bundle = Bundle.from_modules({"window": WINDOW, "subskills": list(SUBSKILLS)}, model, {}, features, features, {})
    streaming = accuracies(held, [online_predictions(bundle, r.xu) for r in held])
    window = accuracies(held, [window_predictions(bundle, r.xu, 5) for r in held])
    label = np.concatenate([r.label for r in held])
    assert streaming["all"]["accuracy_hsmm"] > np.bincount(label).max() / len(label) + 0.05  # beats the majority
    for group in ("expert", "novice", "all"):
        for key in ("accuracy_hsmm", "accuracy_designed"):
            assert streaming[group][key] >= window[group][key] - 0.01, (group, key, streaming, window)  # loses <= 1 point


@pytest.mark.skipif(shutil.which("make") is None, reason="no make on PATH")
def test_make_reproduce_quick_chains_data_labels_and_a_bundle(tmp_path):
    """The steps `make reproduce QUICK=1` runs, read from the Makefile (`make -n`) and run here up to the
    bundle; its last step, the quick evaluation, flies for about a minute on its own, so it stays out."""
    printed = subprocess.run(
        ["make", "-n", "reproduce", "QUICK=1", f"BIN={BIN}", f"STAMP={tmp_path / 'stamp'}", f"REPRODUCE={tmp_path}"],
        cwd=ROOT, capture_output=True, text=True, check=True).stdout
    steps = [shlex.split(line)[1:] for line in printed.replace("\\\n", " ").splitlines()
             if line.startswith(f"{BIN}/copilot ")]
    assert [step[:2] for step in steps] == [["data", "generate"], ["train", "hsmm"], ["train", "all"], ["eval", "all"]]
    assert "--quick" in steps[2] and "--quick" in steps[3]
    for step in steps[:3]:
        assert cli_main([*step, "--no-progress"]) == 0, step
    assert sorted(load_bundle(tmp_path / "bundle").expert) == ["A"]
    assert (tmp_path / "data" / "novice.labels.parquet").is_file() and (tmp_path / "skills" / "metrics.json").is_file()
