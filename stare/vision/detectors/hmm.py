"""One Gaussian HMM per action class over the sequence of per-crop feature vectors.

Each crop descriptor (`stare.vision.features.CropFeatures`), every value standardised and
without its signed mean flow (which the SVM uses; see `train_hmm`), is reduced by PCA
to ``pca_dims`` whitened components (the standardisation is folded into the stored
components, so models of either way load alike); the crops of a track's last ``window_steps``
observed steps form one sequence. For each class a left-to-right-free ergodic
Gaussian HMM (hmmlearn ``GaussianHMM``, diagonal covariances, ``states`` states)
is fitted on that class's sequences. At prediction the log-likelihood of the
sequence under each class model, divided by the sequence length (so the vector
does not sharpen with the number of crops) and by a temperature fitted on the
training sequences (minimum negative log-likelihood of the true class), goes
through a softmax.

The stored arrays are the PCA mean, components and scales and, stacked over
classes, the HMMs' ``startprob_``, ``transmat_``, ``means_`` and ``covars_``;
hmmlearn models are rebuilt from them on load.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from stare.vision.detectors.base import ActionDetector, softmax
from stare.vision.features import FeatureConfig

__all__ = ["HmmDetector", "train_hmm"]


def _model(startprob, transmat, means, covars):
    from hmmlearn.hmm import GaussianHMM

    m = GaussianHMM(n_components=len(startprob), covariance_type="diag")
    m.n_features = means.shape[1]
    m.startprob_ = startprob
    m.transmat_ = transmat
    m.means_ = means
    m.covars_ = covars
    return m


class HmmDetector(ActionDetector):
    kind = "hmm"

    def __init__(self, terminals, features, classes, floor, *, pca_mean: np.ndarray,
                 pca_components: np.ndarray, pca_scale: np.ndarray, startprob: np.ndarray,
                 transmat: np.ndarray, means: np.ndarray, covars: np.ndarray,
                 temperature: float) -> None:
        super().__init__(terminals, features, classes, floor)
        k, d = len(self.classes), features.descriptor_size
        p = np.asarray(pca_components).shape[0] if np.ndim(pca_components) == 2 else 0
        s = np.asarray(startprob).shape[-1] if np.ndim(startprob) == 2 else 0
        shapes = {"pca_mean": (pca_mean, (d,)), "pca_components": (pca_components, (p, d)),
                  "pca_scale": (pca_scale, (p,)), "startprob": (startprob, (k, s)),
                  "transmat": (transmat, (k, s, s)), "means": (means, (k, s, p)),
                  "covars": (covars, (k, s, p))}
        for name, (array, shape) in shapes.items():
            a = np.asarray(array, dtype=float)
            if a.shape != shape or not np.isfinite(a).all() or p < 1 or s < 1:
                raise ValueError(f"array {name} must be finite with shape {shape}, got {a.shape}")
            setattr(self, name, a)
        if (self.pca_scale <= 0).any() or (self.covars <= 0).any():
            raise ValueError("arrays pca_scale and covars must be positive")
        if not float(temperature) > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        self.temperature = float(temperature)
        try:
            self._models = [_model(*(a[i] for a in (self.startprob, self.transmat, self.means,
                                                    self.covars))) for i in range(k)]
        except ValueError as exc:  # hmmlearn's checks (rows summing to 1, ...)
            raise ValueError(f"HMM parameters: {exc}") from None

    def reduce(self, descriptors: np.ndarray) -> np.ndarray:
        return (np.asarray(descriptors, dtype=float) - self.pca_mean) @ self.pca_components.T \
            / self.pca_scale

    def mean_log_likelihoods(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """Per-class log-likelihood of the sequence, per crop."""
        x = self.reduce(np.concatenate(list(steps)))
        ll = np.array([m.score(x) for m in self._models]) / len(x)
        return np.where(np.isfinite(ll), ll, -1e12)

    def class_probabilities(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        return softmax(self.mean_log_likelihoods(steps) / self.temperature)

    def parameters(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        names = ("pca_mean", "pca_components", "pca_scale", "startprob", "transmat", "means",
                 "covars")
        return {"temperature": self.temperature}, {n: getattr(self, n) for n in names}

    @classmethod
    def from_parameters(cls, terminals, features, classes, floor, settings: Mapping[str, Any],
                        arrays: Mapping[str, np.ndarray]) -> HmmDetector:
        names = ("pca_mean", "pca_components", "pca_scale", "startprob", "transmat", "means",
                 "covars")
        return cls(terminals, features, classes, floor, temperature=settings["temperature"],
                   **{n: arrays[n] for n in names})


def _fit_temperature(scores: np.ndarray, labels: np.ndarray) -> float:
    """The temperature minimising the mean negative log-likelihood of the true class."""
    best, best_t = np.inf, 1.0
    for t in np.geomspace(0.01, 100.0, 81):
        z = scores / t
        z = z - z.max(axis=1, keepdims=True)
        nll = -(z[np.arange(len(z)), labels] - np.log(np.exp(z).sum(axis=1))).mean()
        if nll < best:
            best, best_t = nll, float(t)
    return best_t


def train_hmm(sequences: Sequence[np.ndarray], labels: np.ndarray, terminals: Sequence[str],
              features: FeatureConfig, *, floor: float = 0.01, pca_dims: int = 12,
              states: int = 3, n_iter: int = 20, seed: int = 0,
              max_sequences: int = 400, standardise: bool = True,
              signed_flow: bool = False) -> HmmDetector:
    """Fit on crop-descriptor sequences (one per training step window) with ``labels``
    (indices into ``terminals``). At most ``max_sequences`` per class are used for the
    Baum-Welch fit (a random subset) and the temperature."""
    from hmmlearn.hmm import GaussianHMM
    from sklearn.decomposition import PCA

    labels = np.asarray(labels, dtype=np.int64)
    classes = np.unique(labels)
    if len(classes) < 2:
        raise ValueError(f"training needs at least two action classes; got only "
                         f"{[terminals[i] for i in classes]}")
    rng = np.random.default_rng(seed)
    all_crops = np.concatenate(list(sequences))
    dims = min(pca_dims, all_crops.shape[1], len(all_crops) - 1)
    # Each descriptor value standardised first, so that no part (HOG, flow words, signed
    # flow) dominates the components by its units; folded into the stored components.
    # The signed mean flow (`FeatureConfig.motion_cells`) is left out unless asked for:
    # on the generated test clips it lowered the HMM's accuracy (0.77 -> 0.73) while it
    # raises the SVM's; a zero column of the components ignores it.
    used = np.ones(all_crops.shape[1], dtype=bool)
    if not signed_flow:
        start = features.hog_size + features.flow_size
        used[start:start + features.motion_size] = False
    unit = all_crops.std(axis=0) if standardise else np.ones(all_crops.shape[1])
    unit[unit < 1e-6] = 1.0
    dims = min(dims, int(used.sum()))
    pca = PCA(n_components=dims, random_state=seed).fit(all_crops[:, used] / unit[used])
    pca_mean = np.zeros(all_crops.shape[1])
    components = np.zeros((dims, all_crops.shape[1]))
    pca_mean[used], components[:, used] = pca.mean_ * unit[used], pca.components_ / unit[used]
    scale = np.sqrt(np.maximum(pca.explained_variance_, 1e-12))
    reduce = lambda d: (d - pca_mean) @ components.T / scale  # noqa: E731
    params: list[list[np.ndarray]] = [[], [], [], []]
    chosen: list[int] = []
    for cls in classes:
        members = np.flatnonzero(labels == cls)
        if len(members) > max_sequences:
            members = rng.choice(members, max_sequences, replace=False)
        chosen.extend(members.tolist())
        xs = [reduce(sequences[i]) for i in members]
        if sum(len(x) for x in xs) < 4 * states:
            raise ValueError(f"class {terminals[cls]!r} has {sum(len(x) for x in xs)} crops, "
                             f"too few for {states} HMM states: give more training clips")
        m = GaussianHMM(n_components=states, covariance_type="diag", n_iter=n_iter,
                        random_state=seed, min_covar=1e-2)
        m.fit(np.concatenate(xs), [len(x) for x in xs])
        # Smoothed so that no transition is impossible: an unseen state order in a test
        # sequence lowers its likelihood instead of zeroing it.
        start = m.startprob_ + 1e-3
        trans = m.transmat_ + 1e-3
        for store, value in zip(params, (start / start.sum(), trans / trans.sum(1)[:, None],
                                         m.means_, m._covars_), strict=True):
            store.append(np.asarray(value, dtype=float))
    detector = HmmDetector(terminals, features, classes, floor, pca_mean=pca_mean,
                           pca_components=components, pca_scale=scale,
                           startprob=np.stack(params[0]), transmat=np.stack(params[1]),
                           means=np.stack(params[2]), covars=np.stack(params[3]),
                           temperature=1.0)
    scores = np.array([detector.mean_log_likelihoods([sequences[i]]) for i in chosen])
    index = {int(c): j for j, c in enumerate(classes)}
    detector.temperature = _fit_temperature(scores, np.array([index[int(labels[i])]
                                                               for i in chosen]))
    return detector
