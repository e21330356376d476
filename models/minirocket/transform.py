"""Batch transforms of fitted MiniRocket parameters, and the kernels' lane planning.

:func:`make_plan` and :func:`make_lanes` lay the fitted parameters out as the
kernels read them (computed once, when :class:`~faultbed.models.minirocket.MiniRocketParams`
is built); :func:`transform_at_ends`, :func:`transform_windows` and
:func:`transform_series` are the batch transforms.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from faultbed.models.minirocket.kernels import (
    WEIGHTS,
    K,
    denoms,
    features_at_ends,
    features_series,
)

if TYPE_CHECKING:  # annotations only: parameters.py imports this module
    from faultbed.models.minirocket.parameters import MiniRocketParams

__all__ = ["make_lanes", "make_plan", "transform_at_ends", "transform_series", "transform_windows"]


def make_plan(p: MiniRocketParams) -> np.ndarray:
    """(n_combinations, 7) int64: channel range, dilation, kernel, feature range, mode."""
    n_comb = p.n_channels_per_combination.shape[0]
    plan = np.zeros((n_comb, 7), dtype=np.int64)
    ch = np.concatenate([[0], np.cumsum(p.n_channels_per_combination, dtype=np.int64)])
    f0 = 0
    for j in range(p.n_dilations):
        nf = int(p.n_features_per_dilation[j])
        for k in range(84):
            c = 84 * j + k
            # aeon: features of (dilation j, kernel k) use only the unpadded interior
            # when (j + k) is odd.
            plan[c] = (ch[c], ch[c + 1], p.dilations[j], k, f0, nf, (j + k) % 2)
            f0 += nf
    return plan


def make_lanes(p: MiniRocketParams, plan: np.ndarray) -> tuple[np.ndarray, ...]:
    """The lane layout of the stream and series kernels (see the lane kernels).

    Returns ``groups`` ((n_dilations, 5 + 2Q) int64, Q the most channels of a
    combination (9 from aeon): first lane, lanes counting all positions (n0),
    dilation, features per kernel, first count, then for q = 0..Q-1 the lanes among
    the first n0, then among the others, with more than q channels), ``weights``
    (float64, (dilation, tap, lane) flattened), ``chans`` ((n_dilations, Q, 84)
    int64: lane's q-th channel) and, per count (index ``first count + f * 84 +
    lane``), ``biases`` (float64), ``fmap`` (its feature) and ``den`` (its number
    of positions).
    """
    n_ch = plan[:, 1] - plan[:, 0]
    Q = int(n_ch.max())
    groups = np.zeros((p.n_dilations, 5 + 2 * Q), dtype=np.int64)
    cols = np.zeros(plan.shape[0], dtype=np.int64)
    fmap = np.zeros(p.n_features, dtype=np.int64)
    chans = np.zeros((p.n_dilations, Q, K), dtype=np.int64)
    for j in range(p.n_dilations):
        c = K * j + np.arange(K)
        # All-position lanes first; within each part, most channels first, so that
        # the lanes with a q-th channel are a prefix of the part (see _lane_sums).
        order = c[np.lexsort((-n_ch[c], plan[c, 6]))]
        cols[c] = order
        n0 = int(np.sum(plan[c, 6] == 0))
        nf, q0 = int(plan[c[0], 5]), int(plan[c[0], 4])
        groups[j, :5] = (K * j, n0, plan[c[0], 2], nf, q0)
        for q in range(Q):
            groups[j, 5 + q] = np.sum(n_ch[order[:n0]] > q)
            groups[j, 5 + Q + q] = np.sum(n_ch[order[n0:]] > q)
        for r, comb in enumerate(order):
            chans[j, : n_ch[comb], r] = p.channel_indices[plan[comb, 0] : plan[comb, 1]]
        fmap[q0 : q0 + K * nf] = (plan[order, 4][None, :] + np.arange(nf)[:, None]).ravel()
    # One tap's weights for one dilation's lanes are contiguous.
    weights = np.ascontiguousarray(
        WEIGHTS[plan[cols, 3]].reshape(-1, K, 9).transpose(0, 2, 1)
    ).ravel()
    biases = p.biases[fmap].astype(np.float64)
    den = denoms(plan, p.window, p.n_features)[fmap]
    return groups, weights, chans, biases, fmap, den


def _as_series(params: MiniRocketParams, x: np.ndarray) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim != 2 or a.shape[1] != params.n_channels:
        raise ValueError(f"expected a series of shape (T, {params.n_channels}), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a)):
        raise ValueError("series contains non-finite values (scale and fill it first)")
    return a


def transform_at_ends(
    params: MiniRocketParams, x: np.ndarray, ends: Sequence[int] | np.ndarray
) -> np.ndarray:
    """Features of the windows ``x[e - L + 1 : e + 1]`` for each end ``e``.

    Parameters
    ----------
    params : MiniRocketParams
    x : (T, C) array
        Finite series (cast to float32, as aeon does).
    ends : sequence of int
        Window end steps, each in ``[L - 1, T)``.

    Returns
    -------
    (len(ends), n_features) float32
        Equal to aeon's ``transform`` of the stacked windows (see the module notes).
    """
    a = _as_series(params, x)
    e = np.ascontiguousarray(ends, dtype=np.int64).reshape(-1)
    L = params.window
    if e.size and (e.min() < L - 1 or e.max() >= a.shape[0]):
        raise ValueError(
            f"window ends must lie in [{L - 1}, {a.shape[0]}), got {e.min()}..{e.max()}"
        )
    return features_at_ends(a, e, L, params._plan, params.channel_indices, WEIGHTS, params.biases)


def transform_windows(params: MiniRocketParams, windows: np.ndarray) -> np.ndarray:
    """Features of windows in aeon's (n, C, L) layout (a drop-in for aeon's transform)."""
    w = np.asarray(windows)
    L = params.window
    if w.ndim != 3 or w.shape[1:] != (params.n_channels, L):
        raise ValueError(f"expected windows of shape (n, {params.n_channels}, {L}), got {w.shape}")
    series = np.ascontiguousarray(np.transpose(w, (0, 2, 1))).reshape(-1, params.n_channels)
    return transform_at_ends(params, series, np.arange(w.shape[0]) * L + L - 1)


def transform_series(
    params: MiniRocketParams, x: np.ndarray, stride: int = 1, first_end: int | None = None
) -> np.ndarray:
    """Features at window ends ``first_end, first_end + stride, ...`` of a long series.

    One pass over the series: with a small stride the streaming recursion is used
    (each step's work is O(combinations)), with a large one each window is computed
    from scratch. Both give the same bits as :class:`MiniRocketStream`.

    Parameters
    ----------
    params : MiniRocketParams
    x : (T, C) array
        Finite series.
    stride : int
        Distance between consecutive window ends, >= 1.
    first_end : int, optional
        First window end; default ``L - 1`` (the first full window).

    Returns
    -------
    (n, n_features) float32, row i for the window ending at ``first_end + i * stride``.
    """
    a = _as_series(params, x)
    L = params.window
    first = L - 1 if first_end is None else int(first_end)
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride}")
    if first < L - 1:
        raise ValueError(f"first_end must be >= {L - 1}, got {first}")
    if first >= a.shape[0]:
        return np.zeros((0, params.n_features), dtype=np.float32)
    # A window from scratch costs about 0.6 L steps of the recursion (L = 100, 512).
    if stride > L // 2:
        return transform_at_ends(params, a, np.arange(first, a.shape[0], int(stride)))
    return features_series(a, first, int(stride), L, *params._lanes)
