"""Pseudo-labels from Teacher scores: rolling mean, z-score, weights.

docs/method.md, step 4. For a Teacher score series s (one value per step):

1. ``smooth_scores``: trailing rolling mean over ``smooth`` steps; the first steps
   average what is there (pandas ``rolling(smooth, min_periods=1).mean()``). Trailing,
   so the pseudo-label at step i uses the same steps as a window ending at i;
2. z-score: ``y = (smoothed - mean) / std``;
3. weights ``gamma = exp(y - min(y))`` (>= 1, largest on the most anomalous steps).

Where the mean, std and min(y) come from is the choice that matters. With one
recording, :func:`pseudo_labels` z-scores it on its own. For a training corpus
(original + augmented recordings) use :func:`fit_pseudo_label_scale` once over all
of them and pass the result to :func:`pseudo_labels`, or call
:func:`pseudo_labels_many`: the z-score and min(y) are then **global over the corpus**,
so a nominal recording's pseudo-labels stay low next to an augmented copy's instead
of being stretched to the same spread. ``pseudo_labels_many`` is what the distillation
uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def smooth_scores(scores: np.ndarray, smooth: int) -> np.ndarray:
    """Trailing rolling mean over ``smooth`` steps (shorter at the start).

    Examples
    --------
    >>> smooth_scores(np.array([0.0, 2.0, 4.0, 6.0]), 2).tolist()
    [0.0, 1.0, 3.0, 5.0]
    """
    s = _check_scores(scores)
    if int(smooth) != smooth or smooth < 1:
        raise ValueError(f"smooth must be an integer >= 1, got {smooth}")
    smooth = int(smooth)
    csum = np.concatenate([[0.0], np.cumsum(s)])
    idx = np.arange(1, s.shape[0] + 1)
    lo = np.maximum(idx - smooth, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


@dataclass(frozen=True)
class PseudoLabelScale:
    """Mean, standard deviation and minimum z-score of smoothed scores over a corpus."""

    mean: float
    std: float
    y_min: float

    def zscore(self, smoothed: np.ndarray) -> np.ndarray:
        """z-score smoothed scores with this scale."""
        return (np.asarray(smoothed, dtype=np.float64) - self.mean) / self.std

    def weights(self, y: np.ndarray) -> np.ndarray:
        """gamma = exp(y - y_min) with the corpus minimum."""
        return np.exp(np.asarray(y, dtype=np.float64) - self.y_min)


def fit_pseudo_label_scale(scores: Sequence[np.ndarray], smooth: int) -> PseudoLabelScale:
    """Fit the global z-score (over all steps of all series) and min(y).

    Examples
    --------
    >>> sc = fit_pseudo_label_scale([np.array([0.0, 0.0]), np.array([2.0, 2.0])], 1)
    >>> sc.mean, sc.std, sc.y_min
    (1.0, 1.0, -1.0)
    """
    if len(scores) == 0:
        raise ValueError("fit_pseudo_label_scale: no score series given")
    smoothed = np.concatenate([smooth_scores(s, smooth) for s in scores])
    mean = float(smoothed.mean())
    std = float(smoothed.std())
    # A constant score carries no ranking: keep y = 0 rather than divide by zero.
    if not np.isfinite(std) or std <= 1e-12 * max(1.0, abs(mean)):
        std = 1.0
    y_min = float(((smoothed - mean) / std).min())
    return PseudoLabelScale(mean=mean, std=std, y_min=y_min)


def pseudo_labels(
    scores: np.ndarray, smooth: int, scale: PseudoLabelScale | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo-labels ``y`` and weights ``gamma`` for one score series.

    Parameters
    ----------
    scores : (T,) array
        Teacher scores, finite.
    smooth : int
        Rolling-mean length in steps (1 = no smoothing).
    scale : PseudoLabelScale, optional
        A corpus-wide scale from :func:`fit_pseudo_label_scale`; without one the
        series is z-scored on its own.

    Returns
    -------
    y, gamma : (T,) float64 arrays

    Examples
    --------
    >>> y, g = pseudo_labels(np.array([0.0, 0.0, 3.0, 0.0]), 1)
    >>> y.round(3).tolist(), g.round(3).tolist()
    ([-0.577, -0.577, 1.732, -0.577], [1.0, 1.0, 10.068, 1.0])
    """
    if scale is None:
        scale = fit_pseudo_label_scale([scores], smooth)
    y = scale.zscore(smooth_scores(scores, smooth))
    return y, scale.weights(y)


def pseudo_labels_many(
    scores: Sequence[np.ndarray], smooth: int
) -> tuple[list[tuple[np.ndarray, np.ndarray]], PseudoLabelScale]:
    """Pseudo-labels for a corpus with one global scale; returns the pairs and the scale."""
    scale = fit_pseudo_label_scale(scores, smooth)
    return [pseudo_labels(s, smooth, scale) for s in scores], scale


def _check_scores(scores: np.ndarray) -> np.ndarray:
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores must be a 1-D array, got shape {s.shape}")
    if s.shape[0] == 0:
        raise ValueError("scores is empty")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"scores contain {int((~np.isfinite(s)).sum())} non-finite values")
    return s
