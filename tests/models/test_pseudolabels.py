"""Pseudo-labels against independent computations (pandas, scipy)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from faultbed.models.pseudolabels import (
    fit_pseudo_label_scale,
    pseudo_labels,
    pseudo_labels_many,
    smooth_scores,
)
from scipy import stats


def scores(n: int = 500, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    s = rng.gamma(2.0, size=n)
    s[200:240] += 5.0
    return s


@pytest.mark.parametrize("smooth", [1, 2, 7, 50, 600])
def test_rolling_mean_matches_pandas(smooth):
    s = scores()
    ref = pd.Series(s).rolling(smooth, min_periods=1).mean().to_numpy()
    np.testing.assert_allclose(smooth_scores(s, smooth), ref, rtol=1e-12, atol=1e-12)


def test_single_series_matches_scipy_zscore_and_gamma():
    s = scores()
    y, gamma = pseudo_labels(s, 10)
    sm = pd.Series(s).rolling(10, min_periods=1).mean().to_numpy()
    y_ref = stats.zscore(sm)
    np.testing.assert_allclose(y, y_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gamma, np.exp(y_ref - y_ref.min()), rtol=1e-10)
    assert gamma.min() == pytest.approx(1.0)
    assert np.argmax(gamma) in range(200, 250)


def test_global_scale_over_corpus():
    a, b = scores(300, 1), scores(400, 2) * 3.0
    out, scale = pseudo_labels_many([a, b], 5)
    sm = np.concatenate([pd.Series(v).rolling(5, min_periods=1).mean().to_numpy() for v in (a, b)])
    y_ref = stats.zscore(sm)
    np.testing.assert_allclose(np.concatenate([o[0] for o in out]), y_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        np.concatenate([o[1] for o in out]), np.exp(y_ref - y_ref.min()), rtol=1e-10
    )
    assert scale == fit_pseudo_label_scale([a, b], 5)
    # Global: the lower-scored series stays lower than the other on average.
    assert out[0][0].mean() < out[1][0].mean()


def test_constant_scores_give_zero_labels():
    y, gamma = pseudo_labels(np.full(20, 3.0), 4)
    assert np.all(y == 0.0) and np.all(gamma == 1.0)


@pytest.mark.parametrize(
    "bad, smooth, match",
    [
        (np.array([1.0, np.nan]), 1, "non-finite"),
        (np.zeros((3, 2)), 1, "1-D"),
        (np.array([]), 1, "empty"),
        (np.zeros(5), 0, "smooth"),
        (np.zeros(5), 2.5, "smooth"),
    ],
)
def test_bad_inputs(bad, smooth, match):
    with pytest.raises(ValueError, match=match):
        pseudo_labels(bad, smooth)


def test_empty_corpus():
    with pytest.raises(ValueError, match="no score series"):
        fit_pseudo_label_scale([], 3)
