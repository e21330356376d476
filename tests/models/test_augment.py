"""Augmentation by injection: deterministic, local, relative to each channel's scale."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from faultbed.models.augment import KINDS, Augmented, Segment, augment, robust_scale, segments_label


def series(n: int = 3000, c: int = 6, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(size=(n, c)), axis=0) * np.arange(1, c + 1)
    x[100:200, 1] = np.nan  # a channel without a value for a while
    return x


def outside_mask(aug: Augmented, shape: tuple[int, int]) -> np.ndarray:
    """True where no segment touches (step, channel)."""
    touched = np.zeros(shape, dtype=bool)
    for s in aug.segments:
        touched[s.start : s.end, list(s.channels)] = True
    return ~touched


@pytest.mark.exact
def test_same_seed_same_bytes_other_seed_differs():
    x = series()
    a = augment(x, 3, seed=7)
    b = augment(x, 3, seed=7)
    c = augment(x, 3, seed=8)
    for u, v in zip(a, b, strict=True):
        assert u.data.tobytes() == v.data.tobytes()
        assert u.segments == v.segments
    assert a[0].segments != c[0].segments


@pytest.mark.exact
def test_first_copies_do_not_depend_on_n_aug():
    x = series()
    a = augment(x, 2, seed=3)
    b = augment(x, 5, seed=3)
    assert [u.segments for u in a] == [u.segments for u in b[:2]]
    assert a[1].data.tobytes() == b[1].data.tobytes()


@pytest.mark.exact
def test_only_chosen_segments_change():
    x = series()
    for aug in augment(x, 6, seed=1):
        out = outside_mask(aug, x.shape)
        # Bit-identical outside the segments (NaN included), input untouched.
        assert np.array_equal(aug.data[out], x[out], equal_nan=True)
        assert np.array_equal(np.isnan(aug.data), np.isnan(x))
        for s in aug.segments:
            block, orig = (
                aug.data[s.start : s.end, list(s.channels)],
                x[s.start : s.end, list(s.channels)],
            )
            finite = np.isfinite(orig)
            if finite.any():
                assert not np.array_equal(block[finite], orig[finite]), s
    assert not np.isnan(series()[0]).any()  # the generator itself is sane


def test_segments_valid_and_kinds_drawn():
    x = series(6000)
    kinds = set()
    for aug in augment(x, 8, seed=2):
        segs = aug.segments
        assert segs, "every copy gets at least one segment"
        for s in segs:
            assert s.kind in KINDS
            assert 0 <= s.start < s.end <= x.shape[0]
            assert 1 <= len(s.channels) <= 3 and len(set(s.channels)) == len(s.channels)
            length = s.end - s.start
            assert (1 <= length <= 5) if s.kind == "spike" else (25 <= length <= 250)
            kinds.add(s.kind)
        for s, t in itertools.pairwise(segs):
            assert t.start >= s.end + 50  # the gap
        frac = aug.label().mean()
        assert 0.02 < frac < 0.2
    assert kinds == set(KINDS)


def test_magnitudes_follow_each_channels_scale():
    # Scaling a channel scales the injected change by the same factor (same seed).
    x = series()
    k = np.array([1.0, 1000.0, 0.001, 1.0, 5.0, 1.0])
    a = augment(x, 3, seed=4)
    b = augment(x * k, 3, seed=4)
    for u, v in zip(a, b, strict=True):
        assert u.segments == v.segments
        np.testing.assert_allclose(v.data - x * k, (u.data - x) * k, rtol=1e-9, atol=1e-9)


def test_cutoff_is_constant_and_low():
    x = series()
    scale = robust_scale(x)
    med = np.nanmedian(x, axis=0)
    found = 0
    for aug in augment(x, 10, seed=5, kinds=("cutoff",)):
        for s in aug.segments:
            for c in s.channels:
                col = aug.data[s.start : s.end, c]
                col = col[np.isfinite(col)]
                assert np.ptp(col) == 0.0
                assert col[0] <= med[c] - 3 * scale[c] + 1e-9
                found += 1
    assert found > 0


def test_robust_scale_reference():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20001, 2)) * [2.0, 0.5]
    np.testing.assert_allclose(robust_scale(x), [2.0, 0.5], rtol=0.05)
    const = np.ones((50, 1))
    assert robust_scale(const).tolist() == [1.0]


def test_label_matches_segments():
    segs = (Segment("drift", 2, 5, (0,)), Segment("spike", 8, 9, (1,)))
    assert segments_label(segs, 10).tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 1, 0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kinds": ("wobble",)}, "unknown anomaly kind"),
        ({"anomaly_fraction": 0.9}, "anomaly_fraction"),
        ({"min_length": 10, "max_length": 5}, "min_length"),
        ({"n_aug": -1}, "n_aug"),
    ],
)
def test_bad_arguments(kwargs, match):
    kw = {"n_aug": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        augment(series(500), seed=0, **kw)


def test_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        augment(np.zeros(100), 1, seed=0)
    with pytest.raises(ValueError, match="too short"):
        augment(np.zeros((30, 2)), 1, seed=0)
