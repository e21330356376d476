"""MiniRocket: our kernels against aeon's transform, streaming against batch."""

from __future__ import annotations

import numpy as np
import pytest
from aeon.transformations.collection.convolution_based import MiniRocket
from faultbed.models.minirocket import (
    MiniRocketParams,
    fit_minirocket,
    stack_windows,
    transform_at_ends,
    transform_series,
    transform_windows,
)


def _series(T: int, C: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # A random walk plus noise: smooth and rough parts, like sensor channels.
    return np.cumsum(rng.normal(size=(T, C)), axis=0) * 0.1 + rng.normal(size=(T, C))


def _assert_close_to_aeon(ours: np.ndarray, ref: np.ndarray, L: int, p: MiniRocketParams):
    # Rounding (aeon: float32 with fastmath; ours: float64 sums of float32 inputs) may
    # flip a value lying within rounding of its bias: that moves one feature by one
    # counted position, and it must be rare.
    fewest = L - 8 * int(p.dilations.max())
    diff = np.abs(ours.astype(np.float64) - ref.astype(np.float64))
    assert diff.max() <= 1.0 / fewest + 1e-6
    assert (diff > 1e-6).mean() < 1e-3


@pytest.mark.exact
@pytest.mark.parametrize(
    ("C", "L", "k"),
    [(1, 40, 84), (5, 60, 500), (12, 100, 2000)],
)
def test_batch_transform_equals_aeon(C, L, k):
    x = _series(L * 12, C, seed=C)
    ends = np.arange(L - 1, x.shape[0], 7)
    W = stack_windows(x, ends, L)
    p = fit_minirocket(W[:30], k, seed=3)
    aeon = MiniRocket(n_kernels=k, random_state=3).fit(W[:30])
    for theirs, mine in zip(aeon.parameters, p.aeon_parameters(), strict=True):
        np.testing.assert_array_equal(theirs, mine)
    assert p.n_features == 84 * (k // 84)
    ref = aeon.transform(W)
    ours = transform_at_ends(p, x, ends)
    assert ours.dtype == np.float32 and ours.shape == ref.shape
    _assert_close_to_aeon(ours, ref, L, p)
    np.testing.assert_array_equal(transform_windows(p, W), ours)


@pytest.mark.exact
def test_fit_leaves_global_random_state_alone():
    x = _series(200, 3, 0)
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    fit_minirocket(stack_windows(x, np.arange(49, 200, 10), 50), 84, seed=1)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


@pytest.mark.exact
@pytest.mark.parametrize(("C", "L", "k"), [(2, 9, 840), (4, 50, 1000), (3, 512, 2000)])
def test_stream_equals_batch_and_aeon_over_a_long_stream(C, L, k):
    T = 3 * L + 1500 if L < 200 else L + 400
    x = _series(T, C, seed=L)
    # A frozen channel and a step: repeated values are where orders of sums matter.
    x[: T // 2, 0] = 0.25
    x[T // 3 :, -1] = np.round(x[T // 3 :, -1])
    ends = np.arange(L - 1, T)
    p = fit_minirocket(stack_windows(x, ends[::37], L), k, seed=0)
    s = p.stream()
    got = []
    for row in x:
        f = s.push(row)
        got.append(None if f is None else f.copy())
    assert all(g is None for g in got[: L - 1])
    stream = np.stack(got[L - 1 :])
    # Bit for bit: the streaming recursion, the series pass and windows from scratch.
    np.testing.assert_array_equal(stream, transform_series(p, x))
    some = ends[:: max(1, len(ends) // 25)]
    np.testing.assert_array_equal(stream[some - (L - 1)], transform_at_ends(p, x, some))
    aeon = MiniRocket(n_kernels=k, random_state=0)
    aeon.fit(stack_windows(x, ends[:2], L))
    aeon.parameters = p.aeon_parameters()
    _assert_close_to_aeon(stream[some - (L - 1)], aeon.transform(stack_windows(x, some, L)), L, p)
    s.reset()
    assert s.push(x[0]) is None and s.n_seen == 1


@pytest.mark.exact
@pytest.mark.parametrize(("C", "L", "k"), [(1, 17, 168), (7, 33, 840), (47, 100, 2000)])
def test_stream_equals_windows_from_scratch_at_every_step(C, L, k):
    # The stream and the series pass share the lane kernels; windows from scratch
    # (transform_at_ends) are the independent, combination-major path.
    T = L + 700
    x = _series(T, C, seed=C + L)
    x[T // 4 : T // 2, 0] = -0.5
    p = fit_minirocket(stack_windows(x, np.arange(L - 1, T, 23), L), k, seed=4)
    assert 8 * int(p.dilations.max()) > L - 1 - 8  # the widest dilation nearly spans the window
    s = p.stream()
    got = np.stack([f.copy() for f in map(s.push, x) if f is not None])
    np.testing.assert_array_equal(got, transform_at_ends(p, x, np.arange(L - 1, T)))
    np.testing.assert_array_equal(got, transform_series(p, x))
    s.reset()
    again = np.stack([f.copy() for f in map(s.push, x[100:]) if f is not None])
    np.testing.assert_array_equal(again, got[100:])


@pytest.mark.exact
def test_stream_with_more_channels_per_combination_than_aeon_draws():
    # aeon draws at most 9 channels per combination; parameters from elsewhere may
    # have more, and the stream's channel-by-channel sums must keep their order.
    C, L = 14, 40
    x = _series(L + 300, C, seed=9)
    p = fit_minirocket(stack_windows(x, np.arange(L - 1, x.shape[0], 17), L), 168, seed=1)
    n_cpc = p.n_channels_per_combination.copy()
    first = np.random.default_rng(0).permutation(C).astype(np.int32)
    chans = np.concatenate([first, p.channel_indices[n_cpc[0] :]])
    n_cpc[0] = C
    q = MiniRocketParams(L, C, n_cpc, chans, p.dilations, p.n_features_per_dilation, p.biases)
    s = q.stream()
    got = np.stack([f.copy() for f in map(s.push, x) if f is not None])
    np.testing.assert_array_equal(got, transform_at_ends(q, x, np.arange(L - 1, x.shape[0])))


@pytest.mark.exact
@pytest.mark.parametrize("stride", [1, 3, 20])
def test_series_at_a_stride_and_offset(stride):
    L = 30
    x = _series(400, 2, 5)
    p = fit_minirocket(stack_windows(x, np.arange(L - 1, 400, 9), L), 168, seed=2)
    got = transform_series(p, x, stride=stride, first_end=40)
    ends = np.arange(40, 400, stride)
    np.testing.assert_array_equal(got, transform_at_ends(p, x, ends))
    assert transform_series(p, x[:20]).shape == (0, p.n_features)


@pytest.mark.exact
def test_parameters_round_trip_and_validation():
    x = _series(120, 3, 1)
    p = fit_minirocket(stack_windows(x, np.arange(29, 120, 5), 30), 84, seed=0)
    arrays = p.to_arrays()
    q = MiniRocketParams.from_arrays(arrays)
    np.testing.assert_array_equal(transform_series(q, x), transform_series(p, x))
    bad = dict(arrays, **{"minirocket.biases": arrays["minirocket.biases"].astype(np.float64)})
    with pytest.raises(ValueError, match=r"minirocket\.biases"):
        MiniRocketParams.from_arrays(bad)
    chans = arrays["minirocket.channel_indices"].copy()
    chans[0] = 7
    with pytest.raises(ValueError, match="channel_indices"):
        MiniRocketParams.from_arrays(dict(arrays, **{"minirocket.channel_indices": chans}))
    with pytest.raises(ValueError, match=r"missing array 'minirocket\.dilations'"):
        MiniRocketParams.from_arrays({k: v for k, v in arrays.items() if "dilations" not in k})


def test_bad_inputs_are_refused():
    x = _series(100, 2, 0)
    p = fit_minirocket(stack_windows(x, np.arange(29, 100, 10), 30), 84, seed=0)
    with pytest.raises(ValueError, match=r"shape \(T, 2\)"):
        transform_series(p, x[:, :1])
    y = x.copy()
    y[50, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        transform_series(p, y)
    with pytest.raises(ValueError, match="window ends"):
        transform_at_ends(p, x, [10])
    s = p.stream()
    with pytest.raises(ValueError, match="non-finite"):
        s.push(np.array([np.nan, 0.0]))
    assert s.n_seen == 0  # a refused sample changes nothing
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        s.push(np.zeros(3))
    with pytest.raises(ValueError, match="window length"):
        fit_minirocket(np.zeros((2, 2, 5)), 84, seed=0)
