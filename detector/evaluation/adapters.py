"""Detectors for ``faultbed eval --detector module:Class``: library adapters and ours.

Every class here follows the protocol of :mod:`faultbed.detector.evaluation.evaluate`: ``causal``
(does a
step's score use only that step and earlier ones), ``fit(recordings)`` on nominal
training recordings and ``score(recording) -> (T,)``, higher meaning more anomalous.

- :class:`IForest`, :class:`ECOD`: PyOD's detectors (``faultbed[pyod]``) on the per-step
  channel rows, each channel standardised on the training data with faultbed's NaN
  rule (hold the last valid value). IForest scores a row from that row alone
  (causal); ECOD's scores depend on the whole scored batch (not causal).
- :class:`KMeansAD`: aeon's k-means window detector (aeon is a base dependency);
  window scores are spread back over their steps: not causal.
- :class:`PCATeacher`, :class:`TSPulseTeacher`: the project's Teachers
  (:func:`faultbed.models.teacher.make_teacher`), windowed: not causal.
- :class:`Student`: the project's Student distilled from a PCA Teacher, scored by its
  offline head (``x' w``) on the streaming features: causal, no score in its first
  ``window - 1`` steps (``warmup``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from faultbed.models.preprocess import ChannelScaler

__all__ = ["ECOD", "IForest", "KMeansAD", "PCATeacher", "Student", "TSPulseTeacher"]


def _arrays(recordings: Sequence[Any]) -> list[np.ndarray]:
    out = [np.asarray(r.data, dtype=np.float64) for r in recordings]
    if not out:
        raise ValueError("fit: no training recordings")
    return out


class _PyOD:
    """A PyOD detector on standardised per-step rows (a seeded subsample to fit)."""

    causal = True
    model_name = ""

    def __init__(self, *, max_rows: int = 20_000, seed: int = 0, **options: Any) -> None:
        self.max_rows = int(max_rows)
        self.seed = int(seed)
        self.options = options
        self.name = f"PyOD {self.model_name}"

    def _model(self) -> Any:
        raise NotImplementedError

    def fit(self, recordings: Sequence[Any]) -> _PyOD:
        """Standardise on the training rows, fit the model on up to ``max_rows`` of them."""
        xs = _arrays(recordings)
        self.scaler = ChannelScaler().fit(xs)
        rows = np.concatenate([self.scaler.transform(x) for x in xs])
        if rows.shape[0] > self.max_rows:
            pick = np.random.default_rng(self.seed).choice(rows.shape[0], self.max_rows, False)
            rows = rows[np.sort(pick)]
        self.model = self._model()
        self.model.fit(rows)
        return self

    def score(self, recording: Any) -> np.ndarray:
        """PyOD's decision function on each standardised row."""
        z = self.scaler.transform(np.asarray(recording.data, dtype=np.float64))
        return np.asarray(self.model.decision_function(z), dtype=np.float64)


class IForest(_PyOD):
    """PyOD's isolation forest (100 trees, seeded)."""

    model_name = "IForest"

    def _model(self) -> Any:
        from faultbed.models.extras import require

        require("pyod", extra="pyod", what="the PyOD adapter (IForest)")
        from pyod.models.iforest import IForest as _IForest

        return _IForest(random_state=self.seed, **self.options)


class ECOD(_PyOD):
    """PyOD's ECOD (empirical cumulative distribution tails; no parameters to tune).

    Not causal: PyOD's ECOD recomputes its distributions on the scored batch too, so a
    row's score depends on the rest of the recording (``faultbed eval``'s causality
    check finds it).
    """

    model_name = "ECOD"
    causal = False

    def _model(self) -> Any:
        from faultbed.models.extras import require

        require("pyod", extra="pyod", what="the PyOD adapter (ECOD)")
        from pyod.models.ecod import ECOD as _ECOD

        return _ECOD(**self.options)


class KMeansAD:
    """aeon's KMeansAD: k-means on sliding windows of the standardised channels.

    Fitted on the nominal training recordings (semi-supervised); a window's distance
    to its centroid is spread over its steps, so a step's score uses later steps.
    """

    causal = False
    name = "aeon KMeansAD"

    def __init__(self, *, n_clusters: int = 8, window_size: int = 25, stride: int = 5,
                 seed: int = 0) -> None:  # fmt: skip
        self.n_clusters = int(n_clusters)
        self.window_size = int(window_size)
        self.stride = int(stride)
        self.seed = int(seed)

    def fit(self, recordings: Sequence[Any]) -> KMeansAD:
        """Standardise, then fit k-means on the windows of the concatenated training data."""
        from aeon.anomaly_detection.series.distance_based import KMeansAD as _KMeansAD

        xs = _arrays(recordings)
        self.scaler = ChannelScaler().fit(xs)
        self.model = _KMeansAD(
            n_clusters=self.n_clusters,
            window_size=self.window_size,
            stride=self.stride,
            random_state=self.seed,
        )
        self.model.fit(np.concatenate([self.scaler.transform(x) for x in xs]), axis=0)
        return self

    def score(self, recording: Any) -> np.ndarray:
        """The window distances spread back over the steps."""
        z = self.scaler.transform(np.asarray(recording.data, dtype=np.float64))
        return np.asarray(self.model.predict(z, axis=0), dtype=np.float64)


class _Teacher:
    causal = False
    kind = ""

    def __init__(self, *, seed: int = 0, time_budget_s: float | None = None, **options: Any):
        self.seed = int(seed)
        self.time_budget_s = time_budget_s
        self.options = options
        self.name = f"faultbed Teacher ({self.kind})"

    def fit(self, recordings: Sequence[Any]) -> _Teacher:
        """Fit the Teacher on the nominal training recordings."""
        from faultbed.models.teacher import make_teacher

        self.teacher = make_teacher(self.kind, tuple(recordings[0].channels), **self.options)
        self.teacher.fit(_arrays(recordings), seed=self.seed, time_budget_s=self.time_budget_s)
        return self

    @property
    def warmup(self) -> int:
        """Steps without a score at the start of a recording (none: Teachers pad)."""
        return 1

    def score(self, recording: Any) -> np.ndarray:
        """The Teacher's score of every step."""
        return np.asarray(self.teacher.score(np.asarray(recording.data)), dtype=np.float64)


class PCATeacher(_Teacher):
    """faultbed's PCA Teacher (windowed reconstruction error)."""

    kind = "pca"


class TSPulseTeacher(_Teacher):
    """faultbed's TSPulse Teacher (``faultbed[tspulse]``)."""

    kind = "tspulse"


class Student:
    """faultbed's Student distilled from a PCA Teacher; its offline head's score."""

    causal = True
    name = "faultbed Student (static, PCA Teacher)"

    def __init__(self, *, n_aug: int = 2, window: int = 50, n_kernels: int = 336,
                 seed: int = 0) -> None:  # fmt: skip
        self.n_aug = int(n_aug)
        self.window = int(window)
        self.n_kernels = int(n_kernels)
        self.seed = int(seed)

    @property
    def warmup(self) -> int:
        """The first ``window - 1`` steps of a recording have no full window: no score."""
        return self.window

    def fit(self, recordings: Sequence[Any]) -> Student:
        """Fit a PCA Teacher, then distil it into the Student (``n_aug`` copies)."""
        from faultbed.models.distill import distill
        from faultbed.models.student import StudentConfig
        from faultbed.models.teacher import make_teacher

        xs = _arrays(recordings)
        teacher = make_teacher("pca", tuple(recordings[0].channels)).fit(xs, seed=self.seed)
        cfg = StudentConfig(window=self.window, n_kernels=self.n_kernels, seed=self.seed)
        self.student, _ = distill(xs, teacher, n_aug=self.n_aug, config=cfg, seed=self.seed)
        return self

    def score(self, recording: Any) -> np.ndarray:
        """``x' w`` of the offline head on the streaming features (NaN in the warm-up)."""
        from faultbed.detector.evaluation.protocol import static_scores

        f = self.student.stream_features(np.asarray(recording.data, dtype=np.float64))
        return static_scores(self.student, f)
