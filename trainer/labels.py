"""Skill identification: the HSMM labels the demonstrations with named sub-skills (paper II.B, III.B).

``label_datasets`` runs the whole step behind ``copilot train hsmm``:

1. Features (:data:`BEHAVIOUR_FEATURES`): ``[x, u]`` low-passed by a centred moving mean of
   ``smooth`` frames (1 s), then what the vehicle does rather than where it is: no position;
   the horizontal velocity in the heading frame instead of ``vn, ve`` (a strafe or slow stop
   reads the same at every heading, so one state serves them all); ``vd``, attitude, body
   rates and the four commands; and ``along_accel``, the rate of change of the horizontal
   speed, a slow stop's signature (a long steady braking where a strafe cruises or ramps
   briefly). :data:`DERIVED_FEATURES` lists what can be derived. Normalised with the expert
   dataset's mean and standard deviation and pooled ``stride`` frames to one observation by
   block mean (50 Hz -> 5 Hz) so segment durations fit a short duration truncation. The hand
   noise wanders on 0.3-2 s while sub-skills last seconds: the 1 s mean removes much of it
   and keeps the segment edges (1.5 s: expert slow-stop recall +4 points, hover -6).
   Measured on the shipped datasets, seed 0, Gamma(15, 1) duration prior, unweighted
   labelling: ``vn, ve`` (and ``along_accel``) gave experts 90.1% with slow-stop recall 60%,
   the heading frame 93.8% / 70%; the default Gamma(30, 1) prior (mean 6 s), weighted
   labelling (step 3), 92.7% / 81%.
2. Learning: the HSMM is Gibbs-sampled on the expert runs only, until its log-likelihood
   converges, in a few independent chains of which the most likely is kept. It never reads
   the designed sub-skill column.
3. Labelling: Viterbi with the learned parameters on every run of every dataset (the novice
   runs included, paper D'_N); each observation's state goes back to its frames. A model
   learnt on experts sees novice frames as outliers of every state (their signals spread
   several times wider), where the broadest state wins whatever the behaviour. So each
   dataset is labelled under emissions that marginalise its pilots' extra noise, state ``i``
   emitting ``N(mean_i, cov_i + Q)``: the expert behaviour plus independent pilot noise of
   covariance ``Q``, one per dataset, estimated from its features alone by Viterbi EM
   (:meth:`SkillModel.fit_pilot_noise`): segment, set ``Q`` to the residual second moment
   about each observation's state mean less that state's covariance (a moment estimate,
   clipped to PSD), repeat. It starts from scaling every covariance by the one factor of
   :data:`NOISE_SCALES` under which the dataset is most likely, the remedy it replaces:
   scaling widens the broad states most, and they take the novice frames whatever their
   behaviour; an additive ``Q`` widens every state alike, and being full it follows where
   the noise is (commands, attitude and rates, 2-3 times more than velocities). Measured
   at ``smooth`` 1: novice 61% -> 75%; a per-feature scale fitted by likelihood gave 58%, a
   per-state ``Q`` 70%. On experts ``Q`` comes out ~0 (std <= 0.13 of a feature's).
   Labelling (this noise fit and Viterbi) weighs the emission log-densities by
   ``stride / smooth`` (:attr:`SkillModel.evidence`): with a 1 s mean, five consecutive 5 Hz
   observations share each frame, and unweighted they would count its evidence five times
   against the duration and transition terms; weighted, a pilot's brief wander no longer
   pays for a segment of its own (novice 72.5% -> 80.5%, expert 92.8% -> 92.7%). Learning
   stays unweighted: weighted Gibbs found no slow-stop state.
4. Interpretation: each latent state is named by majority overlap with the *designed*
   segments of the expert runs (the state's frames vote; the ground truth serves here and in
   evaluation only). A state no expert frame takes is named after the nearest named state
   mean. Several states may share a name (strafes in different directions, say).
5. Agreement: the share of frames whose named label equals the designed sub-skill, per
   dataset, task and sub-skill (targets: expert >= 92%, novice >= 85%, every
   recall >= 80%).

Paper III.B picks the Poisson duration hyperparameters by a constrained model selection on
labelling accuracy: ``select_duration_prior`` fits every candidate ``(alpha0, beta0)`` of a
small grid and keeps the most accurate on the expert runs among those whose interpretation
names all five sub-skills (the constraint: no sub-skill may be left without a state).

Written beside the datasets (or into ``out``): ``<dataset>.labels.parquet`` (columns ``run``,
``step``, ``hsmm_state``, ``subskill``; rows in the dataset's order), ``hsmm/params.npz``
(:class:`trainer.hsmm.HSMMParams`), ``hsmm/model.json`` (features, normalisation, smoothing,
stride, hyperparameters, state names, each dataset's pilot noise, convergence trace,
agreement) and ``hsmm/labels.png``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.ndimage import uniform_filter1d

from copilot.conventions import DT
from sim.tasks import SUBSKILLS, TASK_NAMES
from trainer.datasets import FEATURE_COLUMNS, Run, load_dataset, load_runs
from trainer.hsmm import HSMMConfig, HSMMParams, fit, log_likelihood, viterbi

log = logging.getLogger(__name__)


def _column(X: np.ndarray, name: str) -> np.ndarray:
    return X[:, FEATURE_COLUMNS.index(name)]


def _rate(y: np.ndarray) -> np.ndarray:
    """Time derivative of a per-frame signal (zero for a single frame)."""
    return np.gradient(y, DT) if len(y) > 1 else np.zeros_like(y)


def _horizontal_speed(X: np.ndarray) -> np.ndarray:
    return np.hypot(_column(X, "vn"), _column(X, "ve"))


def _heading_frame_velocity(X: np.ndarray, axis: int) -> np.ndarray:
    """Horizontal velocity along the vehicle's heading (axis 0) or to its right (axis 1)."""
    c, s = np.cos(_column(X, "yaw")), np.sin(_column(X, "yaw"))
    vn, ve = _column(X, "vn"), _column(X, "ve")
    return c * vn + s * ve if axis == 0 else -s * vn + c * ve


DERIVED_FEATURES = {
    "forward_speed": lambda X: _heading_frame_velocity(X, 0),
    "right_speed": lambda X: _heading_frame_velocity(X, 1),
    "speed": _horizontal_speed,
    "along_accel": lambda X: _rate(_horizontal_speed(X)),
    "vertical_speed": lambda X: np.abs(_column(X, "vd")),
    "turn_rate": lambda X: np.abs(_column(X, "r")),
}
"""Features derived from the smoothed ``[x, u]`` frames: ``forward_speed``/``right_speed`` the
horizontal velocity in the heading frame (m/s; the same manoeuvre reads the same at any
heading, where ``vn``/``ve`` need one state per heading); ``speed`` its magnitude;
``along_accel`` the rate of change of ``speed`` (m/s^2, braking < 0: a slow stop's signature);
``vertical_speed`` |vd|; ``turn_rate`` |r|."""

FEATURES = FEATURE_COLUMNS + tuple(DERIVED_FEATURES)
"""Every name ``LabelConfig.features`` may hold."""


def behaviour(run: Run, features: Sequence[str], smooth: int) -> np.ndarray:
    """(T, D) features of a run: ``[x, u]`` low-passed by a centred moving mean of ``smooth``
    frames, then the named columns or derived features of it."""
    X = uniform_filter1d(run.features.astype(np.float64), smooth, axis=0, mode="nearest")
    return np.column_stack([DERIVED_FEATURES[f](X) if f in DERIVED_FEATURES else _column(X, f) for f in features])


BEHAVIOUR_FEATURES = ("forward_speed", "right_speed", "vd", "roll", "pitch", "p", "q", "r",
                      "roll_cmd", "pitch_cmd", "yaw_rate_cmd", "thrust", "along_accel")
"""The default HSMM features: ``[x, u]`` without position and heading, the horizontal velocity
in the heading frame (a slow stop looks the same at any heading), and the braking signature."""

DEFAULT_HSMM = HSMMConfig(trunc=50, dur_alpha0=30.0, dur_beta0=1.0)
"""Paper III.B's model (20 states) on 5 Hz observations: segments up to 10 s, prior mean 6.2 s."""

NOISE_SCALES = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0)
"""Candidate emission-noise scales: the start of :meth:`SkillModel.fit_pilot_noise`."""

NOISE_ITERATIONS = 3
"""Viterbi EM rounds of the pilot-noise covariance (the agreement is stable after the first)."""

SELECTION_GRID = ((5.0, 1.0), (15.0, 1.0), (30.0, 1.0), (1.0, 0.06))
"""Candidate ``(alpha0, beta0)`` Gamma priors of the Poisson rates for ``--select``: prior mean
durations of 6, 16, 31 and 18 observations (1.2 to 6 s at stride 10), the last one weak."""


@dataclass(frozen=True)
class LabelConfig:
    """What ``copilot train hsmm`` does."""

    data: Path = Path("data")
    """folder holding ``<dataset>.parquet`` (``copilot data generate``)"""
    out: Path | None = None
    """where labels and the model go (default: beside the datasets)"""
    datasets: tuple[str, ...] = ("expert", "novice")
    """datasets to label; the HSMM learns on ``expert`` only, which is always labelled"""
    features: tuple[str, ...] = BEHAVIOUR_FEATURES
    """``[x, u]`` columns and :data:`DERIVED_FEATURES` the HSMM sees"""
    smooth: int = 50
    """frames of the centred moving mean applied before pooling (1: none)"""
    stride: int = 10
    """frames pooled into one HSMM observation (block mean)"""
    seed: int = 0
    """seed of the first Gibbs chain"""
    chains: int = 3
    """independent Gibbs chains; the most likely one is kept"""
    hsmm: HSMMConfig = field(default_factory=lambda: DEFAULT_HSMM)
    """the model's hyperparameters and the sampler's convergence settings"""
    select: tuple[tuple[float, float], ...] = ()
    """candidate ``(alpha0, beta0)`` duration priors for the constrained selection (empty: none)"""
    progress: bool = True
    """show progress bars"""
    trace_every: int = 10
    """print the convergence trace every this many sweeps (0: never)"""
    figure: bool = True
    """save the labels figure"""

    def __post_init__(self):
        unknown = sorted(set(self.features) - set(FEATURES))
        if unknown or not self.features:
            raise ValueError(f"unknown feature(s) {unknown}; choose from {FEATURES}")
        if self.smooth < 1 or self.stride < 1 or self.chains < 1:
            raise ValueError("smooth, stride and chains must be >= 1")


@dataclass(frozen=True)
class Normaliser:
    """z-scoring with the expert dataset's statistics."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def of(cls, X: Sequence[np.ndarray]) -> Normaliser:
        X = np.concatenate(X)
        return cls(X.mean(axis=0), np.maximum(X.std(axis=0), 1e-9))

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mean) / self.std


def pool(X: np.ndarray, stride: int) -> np.ndarray:
    """Block means of ``stride`` rows (the last block may be shorter)."""
    starts = np.arange(0, len(X), stride)
    return np.add.reduceat(X, starts, axis=0) / np.diff(np.append(starts, len(X)))[:, None]


def psd_part(A: np.ndarray) -> np.ndarray:
    """The nearest positive semi-definite matrix to symmetric ``A`` (negative eigenvalues -> 0)."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.maximum(w, 0.0)) @ V.T


def unpool(z: np.ndarray, stride: int, length: int) -> np.ndarray:
    """Per-frame labels of pooled observations."""
    return np.repeat(z, stride)[:length]


def name_states(states: Sequence[np.ndarray], truth: Sequence[np.ndarray], means: np.ndarray) -> np.ndarray:
    """(N,) sub-skill index of every latent state: majority vote of its expert frames.

    States that no expert frame takes get the name of the nearest named state mean.
    """
    N = means.shape[0]
    votes = np.zeros((N, len(SUBSKILLS)))
    np.add.at(votes, (np.concatenate(states), np.concatenate(truth)), 1)
    names = votes.argmax(axis=1)
    named = votes.sum(axis=1) > 0
    if not named.any():
        raise ValueError("no expert frames to name the states by")
    for i in np.flatnonzero(~named):
        nearest = np.flatnonzero(named)[np.argmin(((means[named] - means[i]) ** 2).sum(axis=1))]
        names[i] = names[nearest]
    return names


@dataclass(frozen=True)
class Agreement:
    """Frame-level agreement of named labels with the designed sub-skills."""

    overall: float
    by_task: dict[str, float]
    by_subskill: dict[str, float]
    """recall: the share of each designed sub-skill's frames labelled with it"""

    @classmethod
    def of(cls, runs: Sequence[Run], labels: Sequence[np.ndarray]) -> Agreement:
        truth = np.concatenate([r.designed_subskill for r in runs])
        hits = np.concatenate(labels) == truth
        tasks = np.concatenate([np.full(len(r.time), r.task) for r in runs])
        return cls(
            float(hits.mean()),
            {t: float(hits[tasks == t].mean()) for t in TASK_NAMES if (tasks == t).any()},
            {s: float(hits[truth == k].mean()) for k, s in enumerate(SUBSKILLS) if (truth == k).any()},
        )

    def row(self, name: str) -> str:
        tasks = "  ".join(f"{t} {100 * a:5.1f}%" for t, a in self.by_task.items())
        skills = "  ".join(f"{s} {100 * a:5.1f}%" for s, a in self.by_subskill.items())
        return f"{name:<12} {100 * self.overall:5.1f}%   tasks: {tasks}   recall: {skills}"


@dataclass(frozen=True)
class SkillModel:
    """A fitted HSMM with everything needed to label new runs."""

    params: HSMMParams
    features: tuple[str, ...]
    normaliser: Normaliser
    smooth: int
    stride: int
    names: np.ndarray
    """(N,) sub-skill index of each latent state"""
    trace: np.ndarray
    converged: bool
    hsmm: HSMMConfig
    seed: int
    """seed of the kept Gibbs chain"""

    def scaled(self, noise_scale: float) -> HSMMParams:
        """The parameters with every emission covariance times ``noise_scale ** 2``."""
        return dataclasses.replace(self.params, covs=self.params.covs * noise_scale**2)

    def with_noise(self, noise: np.ndarray) -> HSMMParams:
        """The parameters with the pilot-noise covariance ``noise`` added to every emission."""
        return dataclasses.replace(self.params, covs=self.params.covs + noise)

    @property
    def evidence(self) -> float:
        """Weight of the emission log-densities when labelling: ``stride / smooth`` (step 3)."""
        return min(1.0, self.stride / self.smooth)

    def observations(self, runs: Sequence[Run]) -> list[np.ndarray]:
        return [pool(self.normaliser(behaviour(r, self.features, self.smooth)), self.stride) for r in runs]

    def fit_noise_scale(self, runs: Sequence[Run]) -> float:
        """The covariance scale of :data:`NOISE_SCALES` under which ``runs`` are most likely."""
        return self._noise_scale(self.observations(runs))

    def _noise_scale(self, observations: list[np.ndarray]) -> float:
        scores = [log_likelihood(self.scaled(s), observations, self.evidence).sum() for s in NOISE_SCALES]
        return NOISE_SCALES[int(np.argmax(scores))]

    def fit_pilot_noise(self, runs: Sequence[Run]) -> np.ndarray:
        """(D, D) covariance of the pilot noise of ``runs`` beyond the experts' (Viterbi EM).

        Reads the features only. See step 3 of the module docstring.
        """
        observations = self.observations(runs)
        X = np.concatenate(observations)
        params = self.scaled(self._noise_scale(observations))
        for _ in range(NOISE_ITERATIONS):
            z = np.concatenate(viterbi(params, observations, self.evidence))
            residual = X - self.params.means[z]
            noise = psd_part(residual.T @ residual / len(X) - self.params.covs[z].mean(axis=0))
            params = self.with_noise(noise)
        return noise

    def states(self, runs: Sequence[Run], noise: np.ndarray | None = None) -> list[np.ndarray]:
        """Per-frame Viterbi state of every run, under the pilot-noise covariance ``noise`` if given."""
        params = self.params if noise is None else self.with_noise(noise)
        pooled = viterbi(params, self.observations(runs), self.evidence)
        return [unpool(z, self.stride, len(r.time)) for z, r in zip(pooled, runs)]

    def label(self, runs: Sequence[Run], noise: np.ndarray | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``(states, sub-skill indices)`` per frame of every run."""
        states = self.states(runs, noise)
        return states, [self.names[z] for z in states]


def learn(expert: Sequence[Run], config: LabelConfig, hsmm: HSMMConfig) -> SkillModel:
    """Fit the HSMM on the expert runs (features only), then name its states.

    Runs ``config.chains`` Gibbs chains (seeds ``seed, seed + 1, ...``) and keeps the one with
    the highest mean log-likelihood over its final convergence window: single chains can
    settle in a mode that merges two behaviours, and such modes explain the data less well.
    """
    behaviours = [behaviour(r, config.features, config.smooth) for r in expert]  # features only
    normaliser = Normaliser.of(behaviours)
    sequences = [pool(normaliser(X), config.stride) for X in behaviours]
    frames = sum(len(s) for s in sequences)
    print(f"HSMM on {len(sequences)} expert runs, {frames} observations of {len(config.features)} "
          f"features (smooth {config.smooth}, stride {config.stride}); duration prior Gamma({hsmm.dur_alpha0:g}, {hsmm.dur_beta0:g})")
    best, best_level = None, -np.inf
    for seed in range(config.seed, config.seed + config.chains):
        started = time.perf_counter()

        def report(sweep, loglik, sampler, started=started):
            if config.trace_every and (sweep + 1) % config.trace_every == 0:
                print(f"  sweep {sweep + 1:4d}   log-likelihood/obs {loglik / frames:9.4f}   states used "
                      f"{len(np.unique(sampler.states)):2d}   {time.perf_counter() - started:6.1f} s", flush=True)

        result = fit(sequences, hsmm, np.random.default_rng(seed), config.progress, report)
        level = result.trace[-hsmm.window:].mean() / frames
        status = "converged" if result.converged else "NOT converged"
        print(f"  chain seed {seed}: {status} after {len(result.trace)} sweeps (window {hsmm.window}, "
              f"tol {hsmm.tol:g} nats/obs) in {time.perf_counter() - started:.1f} s, "
              f"final log-likelihood/obs {level:.4f}")
        if level > best_level:
            best, best_seed, best_level = result, seed, level
    model = SkillModel(best.params, config.features, normaliser, config.smooth, config.stride, np.zeros(hsmm.max_states, dtype=np.int64),
                       best.trace, best.converged, hsmm, best_seed)
    states = model.states(expert)
    names = name_states(states, [r.designed_subskill for r in expert], best.params.means)
    return dataclasses.replace(model, names=names)


def select_duration_prior(expert: Sequence[Run], config: LabelConfig) -> SkillModel:
    """Constrained model selection (paper III.B) over ``config.select``; returns the chosen fit."""
    best, best_score = None, -1.0
    for alpha0, beta0 in config.select:
        hsmm = dataclasses.replace(config.hsmm, dur_alpha0=alpha0, dur_beta0=beta0)
        model = learn(expert, config, hsmm)
        states, labels = model.label(expert)
        accuracy = Agreement.of(expert, labels).overall
        named = set(model.names[np.unique(np.concatenate(states))].tolist())
        feasible = len(named) == len(SUBSKILLS)
        print(f"  candidate Gamma({alpha0:g}, {beta0:g}): expert agreement {100 * accuracy:.1f}%, "
              f"names {len(named)}/{len(SUBSKILLS)} sub-skills{'' if feasible else ' (infeasible)'}")
        if feasible and accuracy > best_score:
            best, best_score = model, accuracy
    if best is None:
        raise ValueError("no candidate duration prior names all five sub-skills")
    print(f"selected Gamma({best.hsmm.dur_alpha0:g}, {best.hsmm.dur_beta0:g}) "
          f"(expert agreement {100 * best_score:.1f}%)")
    return best


def write_labels(path: Path, runs: Sequence[Run], states: Sequence[np.ndarray],
                 labels: Sequence[np.ndarray]) -> None:
    """``run, step, hsmm_state, subskill`` per frame, in the dataset's row order."""
    names = pa.array(np.asarray(SUBSKILLS)[np.concatenate(labels)]).dictionary_encode()
    table = pa.table({
        "run": pa.array(np.concatenate([np.full(len(r.time), r.run, dtype=np.int32) for r in runs])),
        "step": pa.array(np.concatenate([np.arange(len(r.time), dtype=np.int32) for r in runs])),
        "hsmm_state": pa.array(np.concatenate(states).astype(np.int16)),
        "subskill": names,
    })
    pq.write_table(table, path)


def load_labels(path: str | Path) -> dict[str, np.ndarray]:
    """A ``<dataset>.labels.parquet`` file as numpy columns (``subskill`` as str)."""
    return load_dataset(path)


def save_model(folder: Path, model: SkillModel, config: LabelConfig, agreement: dict[str, Agreement],
               noise: dict[str, np.ndarray]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    model.params.save(folder / "params.npz")
    manifest = {
        "features": list(config.features),
        "mean": model.normaliser.mean.tolist(),
        "std": model.normaliser.std.tolist(),
        "smooth": model.smooth,
        "stride": model.stride,
        "seed": model.seed,
        "hsmm": dataclasses.asdict(model.hsmm),
        "state_subskill": [SUBSKILLS[k] for k in model.names],
        "pilot_noise": {name: q.tolist() for name, q in noise.items()},
        "converged": model.converged,
        "trace": model.trace.tolist(),
        "agreement": {name: dataclasses.asdict(a) for name, a in agreement.items()},
    }
    (folder / "model.json").write_text(json.dumps(manifest, indent=1))


def label_datasets(config: LabelConfig) -> dict[str, Agreement]:
    """Learn on the expert runs, label every dataset, write the outputs; returns the agreements."""
    out = config.out or config.data
    out.mkdir(parents=True, exist_ok=True)
    datasets = ("expert",) + tuple(d for d in config.datasets if d != "expert")
    paths = {name: config.data / f"{name}.parquet" for name in datasets}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"dataset file(s) not found: {', '.join(missing)} "
                                f"(make them with `copilot data generate --out {config.data}`)")
    expert = load_runs(paths["expert"])
    model = select_duration_prior(expert, config) if config.select else learn(expert, config, config.hsmm)
    agreement, noise, expert_labels = {}, {}, []
    for name in datasets:
        runs = expert if name == "expert" else load_runs(paths[name])
        noise[name] = model.fit_pilot_noise(runs)
        states, labels = model.label(runs, noise[name])
        write_labels(out / f"{name}.labels.parquet", runs, states, labels)
        agreement[name] = Agreement.of(runs, labels)
        print(f"labelled {name}: {len(runs)} runs, pilot noise std per feature (expert units) "
              + " ".join(f"{v:.2f}" for v in np.sqrt(np.diag(noise[name]))))
        if name == "expert":
            expert_labels = labels
            used = np.unique(np.concatenate(states))
            print("  state -> sub-skill: " + ", ".join(f"{i}:{SUBSKILLS[model.names[i]]}" for i in used))
    print("frame-level agreement of named labels with the designed sub-skills:")
    for name, a in agreement.items():
        print("  " + a.row(name))
    save_model(out / "hsmm", model, config, agreement, noise)
    if config.figure:
        from trainer.labels_figure import plot_labels

        examples = [next((r, z) for r, z in zip(expert, expert_labels) if r.task == task)
                    for task in TASK_NAMES if any(r.task == task for r in expert)]
        figure = plot_labels(out / "hsmm" / "labels.png", examples)
        print(f"figure: {figure}")
    return agreement
