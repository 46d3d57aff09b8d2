"""The model bundle: one folder with everything the online co-pilot needs, and its checked loader.

Layout (``FORMAT_VERSION`` 2)::

    manifest.json             format and package versions, sub-skill names, window, feature and
                              error names, normalisation statistics, thresholds and authority set,
                              model shapes, training config and seed, metrics, sha256 of each file
    classifier.safetensors    SubskillClassifier (LSTM)
    conditional.safetensors   Discriminator: MD-SC, [x, u] + one-hot sub-skill
    unconditioned.safetensors Discriminator: SD-SC, [x, u]
    reference.safetensors     Discriminator: ours, [x, u] + tracking error + one-hot sub-skill
    expert.npz                per task T: T_mean (T, 3), T_cov (T, 3, 3), T_yaw (T,), and
                              T_subskill (T,), the task's designed sub-skill index per tick (its plan)

Format 2 added ``T_subskill`` (format 1 had no plan); ``python -m trainer.bundle_plan FOLDER``
upgrades a format-1 bundle in place without retraining.

Loading never runs code: weights are safetensors, arrays are ``.npz`` read with
``allow_pickle=False``, the manifest is JSON. :func:`load_bundle` checks the format version,
the names against :mod:`copilot.conventions`, every file's hash and every tensor's shape, and
raises :class:`BundleError` saying what is wrong.

Inference: online, the classifier streams (:meth:`Bundle.streaming`, :mod:`copilot.skills.stream`:
a numpy LSTM forward, a few LSTM steps per tick) and the discriminators run a numpy forward
(:mod:`copilot.skills.mlp`), a few microseconds per tick. A bundle holds its weights as numpy
arrays: loading it and everything the service calls never import torch. The torch modules
(``Bundle.classifier``, ``Bundle.discriminator``) are built from them on first use, for the
trainer, the window classifier (:meth:`Bundle.classify`, the reference) and the tests.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file

from copilot.conventions import AUTHORITY_LEVELS, FEATURE_DIM, SCORE_THRESHOLDS, SUBSKILLS, WINDOW
from copilot.skills.features import ERROR_NAMES, FEATURE_NAMES, Normaliser
from copilot.skills.lstm import NumpyLstm
from copilot.skills.mlp import NumpyMlp
from copilot.skills.shapes import ClassifierShape, DiscriminatorShape
from copilot.skills.stream import StreamingClassifier

__all__ = [
    "FORMAT_VERSION", "DEFAULT_BUNDLE", "DISCRIMINATORS", "BundleError", "ExpertDistribution", "Bundle",
    "load_bundle", "save_bundle", "describe", "window_probabilities", "softmax",
]

FORMAT_VERSION = 2
DEFAULT_BUNDLE = Path(__file__).with_name("default_bundle")
MANIFEST = "manifest.json"
EXPERT_FILE = "expert.npz"
CLASSIFIER_FILE = "classifier.safetensors"
EXPERT_PARTS = ("mean", "cov", "yaw", "subskill")

DISCRIMINATORS = {
    "conditional": DiscriminatorShape(FEATURE_DIM, len(SUBSKILLS)),
    "unconditioned": DiscriminatorShape(FEATURE_DIM, 0),
    "reference": DiscriminatorShape(FEATURE_DIM + len(ERROR_NAMES), len(SUBSKILLS)),
}
"""The three discriminators a bundle holds, by name (file ``<name>.safetensors``), and their inputs."""


class BundleError(ValueError):
    """A bundle folder that is missing, incomplete, corrupt or of another format."""


@dataclass(frozen=True)
class ExpertDistribution:
    """One task's expert distribution per 50 Hz tick, as ``copilot.assist.mpc.Mpc`` takes it, and its plan."""

    mean: np.ndarray  # (T, 3) m NED, mean position of the expert runs
    cov: np.ndarray  # (T, 3, 3) m^2, their covariance, eigenvalues clipped
    yaw: np.ndarray  # (T,) rad, circular mean heading
    subskill: np.ndarray  # (T,) int, the task's designed sub-skill (index into SUBSKILLS) at each tick

    def __post_init__(self):
        t = len(self.mean)
        if (self.mean.shape != (t, 3) or self.cov.shape != (t, 3, 3) or self.yaw.shape != (t,)
                or self.subskill.shape != (t,) or t == 0):
            raise BundleError(f"expert distribution shapes mean {self.mean.shape}, cov {self.cov.shape}, "
                              f"yaw {self.yaw.shape}, subskill {self.subskill.shape}: "
                              "expected (T, 3), (T, 3, 3), (T,), (T,) with T >= 1")
        if not all(np.all(np.isfinite(a)) for a in (self.mean, self.cov, self.yaw)):
            raise BundleError("expert distribution holds non-finite values")
        if self.subskill.dtype.kind not in "iu" or not np.all((0 <= self.subskill) & (self.subskill < len(SUBSKILLS))):
            raise BundleError(f"expert plan must hold integer sub-skill indices in [0, {len(SUBSKILLS)})")


@dataclass
class Bundle:
    """Trained skill models with their normalisation; the online calls of the bundle contract.

    ``weights``: per model (``classifier`` and each of ``DISCRIMINATORS``; the trainer's partial
    bundle of one stage may lack some) its tensors by ``state_dict`` name, as numpy arrays.
    """

    manifest: dict
    weights: dict[str, dict[str, np.ndarray]]
    features: Normaliser
    errors: Normaliser
    expert: dict[str, ExpertDistribution]
    _forward: dict[str, NumpyMlp] = field(init=False, repr=False)
    _lstm: NumpyLstm | None = field(init=False, repr=False)
    _modules: dict = field(init=False, repr=False)

    def __post_init__(self):
        self._forward = {name: NumpyMlp.from_state(self.weights[name]) for name in DISCRIMINATORS
                         if name in self.weights}
        self._lstm = NumpyLstm(self.weights["classifier"]) if "classifier" in self.weights else None
        self._conditions = np.eye(len(SUBSKILLS))
        self._modules = {}

    @classmethod
    def from_modules(cls, manifest: dict, classifier, discriminators: dict, features: Normaliser,
                     errors: Normaliser, expert: dict[str, ExpertDistribution]) -> Bundle:
        """A bundle of trained torch modules (the trainer's; ``classifier`` None: not trained in this stage)."""
        modules = {**({} if classifier is None else {"classifier": classifier}), **discriminators}
        bundle = cls(manifest, {name: {k: v.detach().cpu().numpy() for k, v in m.state_dict().items()}
                                for name, m in modules.items()}, features, errors, expert)
        bundle._modules.update({name: m.eval() for name, m in modules.items()})
        return bundle

    @property
    def classifier(self):
        """The classifier as a torch :class:`SubskillClassifier` (imports torch; built on first use)."""
        return self._module("classifier")

    def discriminator(self, name: str):
        """Discriminator ``name`` as a torch :class:`Discriminator` (imports torch; built on first use)."""
        return self._module(name)

    def _module(self, name: str):
        if name not in self._modules:
            import torch

            from copilot.skills.models import Discriminator, SubskillClassifier

            classifier, discriminators = _shapes(self.manifest)
            module = SubskillClassifier(classifier) if name == "classifier" else Discriminator(discriminators[name])
            module.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in self.weights[name].items()})
            self._modules[name] = module.eval()
        return self._modules[name]

    @property
    def window(self) -> int:
        return int(self.manifest["window"])

    @property
    def subskills(self) -> tuple[str, ...]:
        return tuple(self.manifest["subskills"])

    # --- the classifier
    def streaming(self, min_ticks: int = 1, streams: int = 1) -> StreamingClassifier:
        """A fresh streaming classifier (the online one): p(z) per pushed tick once ``min_ticks`` were pushed;
        ``streams`` runs in lockstep (``push_rows``)."""
        return StreamingClassifier(self._lstm, self.features, min_ticks, self.window, streams=streams)

    def classify(self, window: np.ndarray) -> np.ndarray:
        """(5,) sub-skill probabilities after the last tick of ``window`` (n, 16) raw ``[x, u]``, oldest first."""
        window = np.asarray(window)
        if window.ndim != 2 or window.shape[1] != FEATURE_DIM or not 1 <= len(window) <= self.window:
            raise ValueError(f"window must be (n, {FEATURE_DIM}) with 1 <= n <= {self.window}; got {window.shape}")
        return self.classify_windows(window[None])[0]

    def classify_windows(self, windows: np.ndarray) -> np.ndarray:
        """(B, 5) probabilities for a batch of equal-length windows (B, n, 16)."""
        return window_probabilities(self.classifier, self.features, windows)

    # --- the discriminators, one tick of one run or of a batch of runs
    def score_conditional(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(5,) MD-SC score of this tick under each sub-skill, in [0, 1]."""
        return self.score_rows("conditional", x[None], u[None])[0]

    def score_unconditioned(self, x: np.ndarray, u: np.ndarray) -> float:
        """The SD-SC score of this tick, in [0, 1]."""
        return float(self.score_rows("unconditioned", x[None], u[None])[0, 0])

    def score_reference(self, x: np.ndarray, u: np.ndarray, error: np.ndarray) -> np.ndarray:
        """(5,) reference-aware score under each sub-skill; ``error`` (7,) as :func:`features.tracking_error`."""
        return self.score_rows("reference", x[None], u[None], error[None])[0]

    def score_rows(self, name: str, x: np.ndarray, u: np.ndarray, error: np.ndarray | None = None) -> np.ndarray:
        """(n, 5) scores of discriminator ``name`` on n runs' ticks (n, 12), (n, 4), errors (n, 7) for the
        reference-aware one: under each sub-skill, or the unconditioned score in every column.
        Each row is the same whatever n (``rowwise.py``)."""
        inputs = self.features(np.hstack([x, u]))
        if name == "reference":
            inputs = np.hstack([inputs, self.errors(error)])
        k = len(SUBSKILLS)
        if not DISCRIMINATORS[name].conditions:
            return np.repeat(self._forward[name](inputs)[:, None], k, axis=1)
        rows = np.hstack([np.repeat(inputs, k, axis=0), np.tile(self._conditions, (len(inputs), 1))])
        return self._forward[name](rows).reshape(len(inputs), k)

    # --- the discriminators, many ticks (evaluation)
    def score_ticks(self, name: str, xu: np.ndarray, subskill: np.ndarray | None = None,
                    error: np.ndarray | None = None) -> np.ndarray:
        """(N,) scores of discriminator ``name`` on raw ``xu`` (N, 16), sub-skill indices (N,), errors (N, 7)."""
        inputs = [self.features(xu)]
        if DISCRIMINATORS[name].inputs > FEATURE_DIM:
            inputs.append(self.errors(error))
        if DISCRIMINATORS[name].conditions:
            inputs.append(self._conditions[subskill])
        return self._forward[name](np.hstack(inputs))


def softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax in float64."""
    logits = np.asarray(logits, dtype=np.float64)
    p = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return p / p.sum(axis=-1, keepdims=True)


def window_probabilities(classifier, features: Normaliser, windows: np.ndarray) -> np.ndarray:
    """(B, 5) sub-skill probabilities after the last tick of raw windows (B, n, 16), each from a zero state.

    ``classifier``: a torch :class:`copilot.skills.models.SubskillClassifier`.
    """
    import torch

    with torch.inference_mode():
        return softmax(classifier.last_logits(torch.from_numpy(features(windows))).numpy())


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def package_version() -> str:
    try:
        return version("skill-copilot")
    except PackageNotFoundError:
        return "unknown"


def save_bundle(folder: str | Path, classifier, discriminators: dict, features: Normaliser, errors: Normaliser,
                expert: dict[str, ExpertDistribution], training: dict, metrics: dict) -> Path:
    """Write a bundle folder (created or overwritten) and return its path; the models are torch modules."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if set(discriminators) != set(DISCRIMINATORS):
        raise ValueError(f"a bundle holds discriminators {sorted(DISCRIMINATORS)}; got {sorted(discriminators)}")
    tensors = {CLASSIFIER_FILE: classifier.state_dict()}
    tensors.update({f"{name}.safetensors": d.state_dict() for name, d in discriminators.items()})
    for name, state in tensors.items():
        save_file({k: v.detach().contiguous() for k, v in state.items()}, str(folder / name))
    save_expert(folder / EXPERT_FILE, expert)
    manifest = {
        "format_version": FORMAT_VERSION,
        "package_version": package_version(),
        "subskills": list(SUBSKILLS),
        "window": WINDOW,
        "features": list(FEATURE_NAMES),
        "errors": list(ERROR_NAMES),
        "normalisation": {"features": features.as_dict(), "errors": errors.as_dict()},
        "score_thresholds": list(SCORE_THRESHOLDS),
        "authority_levels": list(AUTHORITY_LEVELS),
        "models": {"classifier": classifier.shape.as_dict(),
                   **{name: d.shape.as_dict() for name, d in discriminators.items()}},
        "tasks": sorted(expert),
        "training": training,
        "metrics": metrics,
    }
    write_manifest(folder, manifest, [*tensors, EXPERT_FILE])
    return folder


def save_expert(path: Path, expert: dict[str, ExpertDistribution]) -> None:
    """Write ``expert.npz``: each task's distribution and plan (``EXPERT_PARTS``)."""
    np.savez_compressed(path, **{f"{task}_{part}": getattr(dist, part)
                                 for task, dist in expert.items() for part in EXPERT_PARTS})


def write_manifest(folder: Path, manifest: dict, files: list[str]) -> None:
    """Write ``manifest`` into ``folder`` with the sha256 of each of ``files``."""
    manifest = {**manifest, "files": {name: _sha256(folder / name) for name in sorted(files)}}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")


def describe(bundle: Bundle) -> str:
    """The manifest in words: versions, names, models, tasks, training config and files."""
    m = bundle.manifest
    models = ", ".join(f"{name} {shape}" for name, shape in m["models"].items())
    lines = [
        f"bundle format {m['format_version']}, package {m['package_version']}",
        f"sub-skills: {', '.join(m['subskills'])}; window {m['window']} ticks",
        f"features: {' '.join(m['features'])}; errors: {' '.join(m['errors'])}",
        f"thresholds {m['score_thresholds']}, authority levels {m['authority_levels']}",
        f"models: {models}",
        "expert distributions: " + ", ".join(f"{t} ({len(d.mean)} ticks)" for t, d in bundle.expert.items()),
        f"training: {json.dumps(m.get('training', {}))}",
        "files: " + ", ".join(f"{name} {digest[:12]}" for name, digest in m["files"].items()),
    ]
    return "\n".join(lines)


def _expect(manifest: dict, key: str, expected) -> None:
    if manifest.get(key) != expected:
        raise BundleError(f"manifest {key!r} is {manifest.get(key)!r}; this package expects {expected!r}")


def read_manifest(folder: str | Path, format_version: int = FORMAT_VERSION) -> dict:
    """The manifest of a bundle folder, with its format checked (not yet its files)."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise BundleError(f"{folder}: no {MANIFEST} (not a model bundle)")
    try:
        manifest = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BundleError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(manifest, dict):
        raise BundleError(f"{path}: expected a JSON object")
    _expect(manifest, "format_version", format_version)
    _expect(manifest, "subskills", list(SUBSKILLS))
    _expect(manifest, "window", WINDOW)
    _expect(manifest, "features", list(FEATURE_NAMES))
    _expect(manifest, "errors", list(ERROR_NAMES))
    return manifest


def _check_files(folder: Path, manifest: dict) -> None:
    files = manifest.get("files")
    expected = {CLASSIFIER_FILE, EXPERT_FILE, *(f"{name}.safetensors" for name in DISCRIMINATORS)}
    if not isinstance(files, dict) or not expected <= set(files):
        raise BundleError(f"manifest 'files' must list {sorted(expected)}")
    for name, digest in files.items():
        path = folder / name
        if not path.is_file():
            raise BundleError(f"{folder}: missing file {name}")
        if _sha256(path) != digest:
            raise BundleError(f"{path}: sha256 does not match the manifest (corrupt or changed file)")


def _load_weights(path: Path, expected: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The tensors of a safetensors file as numpy arrays, checked against ``expected`` names and shapes."""
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as error:
        raise BundleError(f"{path}: unreadable safetensors file ({error})") from None
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if found != expected:
        wrong = sorted(k for k in expected.keys() | found.keys() if expected.get(k) != found.get(k))
        raise BundleError(f"{path}: tensors do not match the model: "
                          + ", ".join(f"{k} {found.get(k)} (expected {expected.get(k)})" for k in wrong))
    if not all(v.dtype == np.float32 and np.all(np.isfinite(v)) for v in tensors.values()):
        raise BundleError(f"{path}: tensors must be finite float32")
    return tensors


def _load_expert(path: Path, tasks: list[str]) -> dict[str, ExpertDistribution]:
    try:
        with np.load(path, allow_pickle=False) as arrays:
            return {task: ExpertDistribution(*(np.asarray(arrays[f"{task}_{part}"], dtype=np.float64)
                                               for part in ("mean", "cov", "yaw")), arrays[f"{task}_subskill"])
                    for task in tasks}
    except KeyError as error:
        raise BundleError(f"{path}: missing array {error}") from None
    except (OSError, ValueError) as error:
        raise BundleError(f"{path}: unreadable ({error})") from None


def _shapes(manifest: dict) -> tuple[ClassifierShape, dict[str, DiscriminatorShape]]:
    models = manifest.get("models", {})
    try:
        classifier = ClassifierShape(**models["classifier"])
        discriminators = {name: DiscriminatorShape.from_dict(models[name]) for name in DISCRIMINATORS}
    except (KeyError, TypeError, ValueError) as error:
        raise BundleError(f"manifest 'models' is incomplete or malformed ({error!r})") from None
    if (classifier.inputs, classifier.classes) != (FEATURE_DIM, len(SUBSKILLS)):
        raise BundleError(f"classifier maps {classifier.inputs} features to {classifier.classes} classes; "
                          f"expected {FEATURE_DIM} -> {len(SUBSKILLS)}")
    for name, shape in discriminators.items():
        want = DISCRIMINATORS[name]
        if (shape.inputs, shape.conditions) != (want.inputs, want.conditions):
            raise BundleError(f"discriminator {name!r} takes {shape.inputs} inputs + {shape.conditions} "
                              f"conditions; expected {want.inputs} + {want.conditions}")
    return classifier, discriminators


def load_bundle(path: str | Path | None = None) -> Bundle:
    """Load and check a bundle folder; None loads the default bundle shipped in the package."""
    folder = DEFAULT_BUNDLE if path is None else Path(path)
    if not folder.is_dir():
        raise BundleError(f"{folder}: not a folder (a model bundle is a folder with {MANIFEST})")
    manifest = read_manifest(folder)
    _check_files(folder, manifest)
    classifier_shape, shapes = _shapes(manifest)
    try:
        norm = manifest["normalisation"]
        features = Normaliser.from_dict(norm["features"], FEATURE_DIM)
        errors = Normaliser.from_dict(norm["errors"], len(ERROR_NAMES))
    except (KeyError, TypeError, ValueError) as error:
        raise BundleError(f"manifest 'normalisation' is malformed ({error})") from None
    weights = {"classifier": _load_weights(folder / CLASSIFIER_FILE, classifier_shape.tensors())}
    weights |= {name: _load_weights(folder / f"{name}.safetensors", shape.tensors()) for name, shape in shapes.items()}
    tasks = manifest.get("tasks")
    if not isinstance(tasks, list) or not tasks:
        raise BundleError("manifest 'tasks' must list the expert distributions' tasks")
    expert = _load_expert(folder / EXPERT_FILE, tasks)
    return Bundle(manifest, weights, features, errors, expert)
