"""MiniRocket features: parameters fitted by aeon, our own batch and streaming kernels.

aeon's :class:`~aeon.transformations.collection.convolution_based.MiniRocket` is
fitted once on training windows (it chooses dilations, channel combinations and
biases); :func:`fit_minirocket` extracts those parameters into a
:class:`MiniRocketParams`. The transform is then ours, in pure module-level numba
kernels that take arrays:

- :func:`transform_at_ends`: features of the length-L windows ending at given steps
  of a (T, C) series (each window from scratch), equal to aeon's ``transform``;
- :class:`MiniRocketStream`: push one sample (C,) per step, get the features of the
  newest window, in O(combinations) work per step instead of O(combinations x L);
- :func:`transform_series`: the features at every ``stride``-th window end of a long
  series, by the streaming recursion (or from scratch when the stride is large), so
  that a replay computes each step's features once.

The maths (why streaming is exact). MiniRocket's kernel k at dilation d on a window
of length L with zero padding gives, at window position i,
``C[i] = sum_m w_m * y[i + (m - 4) d]`` (m = 0..8, weights -1 and +2, terms falling
outside the window dropped), where ``y`` is the sum of the combination's channels
(the convolution is linear, so summing channels first is the same thing). A feature
is the fraction of positions with ``C > bias`` (all L positions, or only the
interior ``4d <= i < L - 4d`` on alternating kernels). When the window slides by
one step, position i holds the global step that was at i + 1, with the same taps,
unless i sits on one of the 8 boundaries where a tap enters or leaves the window
(multiples of d from either end); so per step and combination only those 8
positions, the new one and the one leaving change, and the per-bias counts of
positive values are updated by the difference. Every value is the sum of its taps
in one fixed order, increasing m from 0.0 (float64 sums of float32 inputs): the 4
positions at the right end only gain a last tap, so their new value is the old
one plus that tap, the same sum; the others are recomputed. So the streaming,
series and batch kernels give bit-identical features; they differ from aeon's
float32 arithmetic only where a value is within rounding of its bias, which moves
that one feature by one position (1/L): about 1 feature value in 10,000 at 50
channels, none on most windows.

Cost here (2 shared cores, L = 100, 1,932 features, 47 channels): about 0.018 ms
per step of the Student's stream (median, level block included; 0.037 ms at
L = 512), against 1.3 ms for aeon's transform of one window. The stream's kernels
update the 84 combinations of one dilation together (vectorised, see the lane
kernels). A window from scratch costs about 1.2 ms, some 0.6 L steps, so
:func:`transform_series` steps through the series unless the stride exceeds L / 2.

Examples
--------
>>> import numpy as np
>>> x = np.random.default_rng(0).normal(size=(60, 3))
>>> p = fit_minirocket(stack_windows(x, np.array([29, 44, 59]), 30), 84, seed=0)
>>> p.n_features
84
>>> s = p.stream()
>>> feats = [s.push(row) for row in x]
>>> feats[28] is None, bool(np.array_equal(feats[59], transform_at_ends(p, x, [59])[0]))
(True, True)
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

# numba's cache does not see edits to a callee in another module: after changing
# models/features.py's kernel, touch this file (or clear NUMBA_CACHE_DIR).
from faultbed.models.features import FeatureLayout, level_window
from faultbed.models.windows import stack_windows
from numba import njit

__all__ = [
    "MiniRocketParams",
    "MiniRocketStream",
    "fit_minirocket",
    "stack_windows",
    "transform_at_ends",
    "transform_series",
    "transform_windows",
]

# The 84 kernels: positions (of 9) that carry the weight +2; the other six carry -1.
_INDICES = np.array(list(combinations(range(9), 3)), dtype=np.int64)
_WEIGHTS = np.full((84, 9), -1.0)
for _k, _idx in enumerate(_INDICES):
    _WEIGHTS[_k, _idx] = 2.0

# Kernels per dilation: the lanes that the stream's kernels update together.
_K = 84


@dataclass(frozen=True, eq=False)
class MiniRocketParams:
    """Fitted MiniRocket parameters, in aeon's layout.

    Attributes
    ----------
    window : int
        Window length L.
    n_channels : int
        Channels C of the input.
    n_channels_per_combination : (84 * n_dilations,) int32
    channel_indices : (sum of the above,) int32
    dilations : (n_dilations,) int32
    n_features_per_dilation : (n_dilations,) int32
    biases : (n_features,) float32
    """

    window: int
    n_channels: int
    n_channels_per_combination: np.ndarray
    channel_indices: np.ndarray
    dilations: np.ndarray
    n_features_per_dilation: np.ndarray
    biases: np.ndarray

    def __post_init__(self) -> None:
        _validate(self)
        object.__setattr__(self, "_plan", _make_plan(self))
        object.__setattr__(self, "_lanes", _make_lanes(self, self._plan))

    @property
    def n_features(self) -> int:
        """Number of features per window (84 x features per kernel)."""
        return int(self.biases.shape[0])

    @property
    def n_dilations(self) -> int:
        """Number of dilations."""
        return int(self.dilations.shape[0])

    def aeon_parameters(self) -> tuple[np.ndarray, ...]:
        """The tuple aeon's ``MiniRocket.parameters`` holds (for direct comparison)."""
        return (
            self.n_channels_per_combination,
            self.channel_indices,
            self.dilations,
            self.n_features_per_dilation,
            self.biases,
        )

    def to_arrays(self, prefix: str = "minirocket.") -> dict[str, np.ndarray]:
        """Arrays to store in an artifact (keys prefixed)."""
        return {
            prefix + "window": np.array(self.window, dtype=np.int64),
            prefix + "n_channels": np.array(self.n_channels, dtype=np.int64),
            prefix + "n_channels_per_combination": self.n_channels_per_combination,
            prefix + "channel_indices": self.channel_indices,
            prefix + "dilations": self.dilations,
            prefix + "n_features_per_dilation": self.n_features_per_dilation,
            prefix + "biases": self.biases,
        }

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], prefix: str = "minirocket."
    ) -> MiniRocketParams:
        """Restore from :meth:`to_arrays` output; raises ValueError on bad content."""
        expect = {
            "window": np.int64,
            "n_channels": np.int64,
            "n_channels_per_combination": np.int32,
            "channel_indices": np.int32,
            "dilations": np.int32,
            "n_features_per_dilation": np.int32,
            "biases": np.float32,
        }
        got = {}
        for name, dtype in expect.items():
            key = prefix + name
            if key not in arrays:
                raise ValueError(f"missing array {key!r}")
            a = np.asarray(arrays[key])
            if a.dtype != dtype:
                raise ValueError(f"array {key!r} has dtype {a.dtype}, expected {np.dtype(dtype)}")
            got[name] = a
        for name in ("window", "n_channels"):
            if got[name].shape != ():
                raise ValueError(f"array {prefix + name!r} must be a scalar")
        return cls(
            window=int(got["window"]),
            n_channels=int(got["n_channels"]),
            n_channels_per_combination=got["n_channels_per_combination"],
            channel_indices=got["channel_indices"],
            dilations=got["dilations"],
            n_features_per_dilation=got["n_features_per_dilation"],
            biases=got["biases"],
        )

    def stream(self) -> MiniRocketStream:
        """A new streaming transform for these parameters (scaled, finite samples)."""
        return MiniRocketStream(self)

    def stream_with(
        self,
        mean: np.ndarray,
        scale: np.ndarray,
        constant: bool = False,
        layout: FeatureLayout | None = None,
    ) -> MiniRocketStream:
        """A streaming transform that scales raw samples and holds missing values.

        With ``layout`` the output is that layout's whole vector (level block and
        constant included, :mod:`faultbed.models.features`).
        """
        return MiniRocketStream(self, mean, scale, constant, layout)


def _validate(p: MiniRocketParams) -> None:
    def bad(msg: str) -> ValueError:
        return ValueError(f"MiniRocket parameters: {msg}")

    if p.n_channels < 1:
        raise bad(f"n_channels must be >= 1, got {p.n_channels}")
    for name, dtype in (
        ("n_channels_per_combination", np.int32),
        ("channel_indices", np.int32),
        ("dilations", np.int32),
        ("n_features_per_dilation", np.int32),
        ("biases", np.float32),
    ):
        a = getattr(p, name)
        if not isinstance(a, np.ndarray) or a.ndim != 1 or a.dtype != dtype:
            raise bad(f"{name} must be a 1-D {np.dtype(dtype)} array")
    n_dil = p.dilations.shape[0]
    if n_dil < 1 or p.n_features_per_dilation.shape[0] != n_dil:
        raise bad("dilations and n_features_per_dilation must have the same, non-zero length")
    if np.any(p.dilations < 1) or np.any(8 * p.dilations > p.window - 1):
        raise bad(f"dilations must lie in [1, (window - 1) / 8] for window {p.window}")
    if np.any(p.n_features_per_dilation < 1):
        raise bad("n_features_per_dilation must be >= 1")
    if p.n_channels_per_combination.shape[0] != 84 * n_dil:
        raise bad("n_channels_per_combination must have 84 entries per dilation")
    if np.any(p.n_channels_per_combination < 1):
        raise bad("n_channels_per_combination must be >= 1")
    if p.channel_indices.shape[0] != int(p.n_channels_per_combination.sum()):
        raise bad("channel_indices length does not match n_channels_per_combination")
    if np.any(p.channel_indices < 0) or np.any(p.channel_indices >= p.n_channels):
        raise bad(f"channel_indices must lie in [0, {p.n_channels})")
    if p.biases.shape[0] != 84 * int(p.n_features_per_dilation.sum()):
        raise bad("biases length does not match n_features_per_dilation")
    if not np.all(np.isfinite(p.biases)):
        raise bad("biases must be finite")


def _make_plan(p: MiniRocketParams) -> np.ndarray:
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


def _make_lanes(p: MiniRocketParams, plan: np.ndarray) -> tuple[np.ndarray, ...]:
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
    chans = np.zeros((p.n_dilations, Q, _K), dtype=np.int64)
    for j in range(p.n_dilations):
        c = _K * j + np.arange(_K)
        # All-position lanes first; within each part, most channels first, so that
        # the lanes with a q-th channel are a prefix of the part (see _lane_sums).
        order = c[np.lexsort((-n_ch[c], plan[c, 6]))]
        cols[c] = order
        n0 = int(np.sum(plan[c, 6] == 0))
        nf, q0 = int(plan[c[0], 5]), int(plan[c[0], 4])
        groups[j, :5] = (_K * j, n0, plan[c[0], 2], nf, q0)
        for q in range(Q):
            groups[j, 5 + q] = np.sum(n_ch[order[:n0]] > q)
            groups[j, 5 + Q + q] = np.sum(n_ch[order[n0:]] > q)
        for r, comb in enumerate(order):
            chans[j, : n_ch[comb], r] = p.channel_indices[plan[comb, 0] : plan[comb, 1]]
        fmap[q0 : q0 + _K * nf] = (plan[order, 4][None, :] + np.arange(nf)[:, None]).ravel()
    # One tap's weights for one dilation's lanes are contiguous.
    weights = np.ascontiguousarray(
        _WEIGHTS[plan[cols, 3]].reshape(-1, _K, 9).transpose(0, 2, 1)
    ).ravel()
    biases = p.biases[fmap].astype(np.float64)
    den = _denoms(plan, p.window, p.n_features)[fmap]
    return groups, weights, chans, biases, fmap, den


def fit_minirocket(
    windows: np.ndarray, n_kernels: int = 2000, *, seed: int, max_dilations_per_kernel: int = 32
) -> MiniRocketParams:
    """Fit aeon's MiniRocket on training windows and return its parameters.

    Parameters
    ----------
    windows : (n, C, L) array
        Training windows (aeon's layout), finite.
    n_kernels : int
        aeon's ``n_kernels``; rounded down to a multiple of 84 (2,000 gives 1,932).
    seed : int
        aeon's ``random_state``.
    max_dilations_per_kernel : int
        aeon's parameter of the same name.

    Notes
    -----
    aeon seeds numpy's global generator with ``seed``; the global state is saved and
    restored around the fit so that callers' global state is untouched.
    """
    from aeon.transformations.collection.convolution_based import MiniRocket

    x = np.asarray(windows)
    if x.ndim != 3 or x.shape[0] < 1:
        raise ValueError(f"expected windows of shape (n, C, L), got {x.shape}")
    if x.shape[2] < 9:
        raise ValueError(f"window length must be >= 9, got {x.shape[2]}")
    if not np.all(np.isfinite(x)):
        raise ValueError("training windows contain non-finite values")
    state = np.random.get_state()  # noqa: NPY002 (aeon seeds the global generator)
    try:
        mr = MiniRocket(
            n_kernels=int(n_kernels),
            max_dilations_per_kernel=max_dilations_per_kernel,
            random_state=int(seed),
        )
        with warnings.catch_warnings():
            # aeon warns about constant channels (a frozen sensor, a fixed command):
            # they are valid input here and give constant features.
            warnings.filterwarnings("ignore", message=".*very little variation.*")
            mr.fit(x.astype(np.float32))
    finally:
        np.random.set_state(state)  # noqa: NPY002
    n_cpc, chans, dil, nfpd, biases = mr.parameters
    return MiniRocketParams(
        window=int(x.shape[2]),
        n_channels=int(x.shape[1]),
        n_channels_per_combination=np.ascontiguousarray(n_cpc, dtype=np.int32),
        channel_indices=np.ascontiguousarray(chans, dtype=np.int32),
        dilations=np.ascontiguousarray(dil, dtype=np.int32),
        n_features_per_dilation=np.ascontiguousarray(nfpd, dtype=np.int32),
        biases=np.ascontiguousarray(biases, dtype=np.float32),
    )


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
    return _features_at_ends(a, e, L, params._plan, params.channel_indices, _WEIGHTS, params.biases)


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
    return _features_series(a, first, int(stride), L, *params._lanes)


class MiniRocketStream:
    """Streaming MiniRocket: one sample in, the newest window's features out.

    Without ``mean``/``scale`` the samples must already be scaled and finite (a
    non-finite value raises). With them (what :class:`faultbed.models.student.Student`'s
    stream does) each raw sample is scaled as ``(x - mean) / scale`` and a
    non-finite value holds the channel's last scaled value (0 before any), the rule
    of :func:`faultbed.models.preprocess.forward_fill`, all inside one compiled call.
    Memory: (combinations x 2L) float64.

    Parameters
    ----------
    params : MiniRocketParams
    mean, scale : (C,) arrays, optional
        Channel scaling applied to each sample.
    constant : bool
        Append a constant 1 to the feature vector (the head's intercept).
    layout : models.features.FeatureLayout, optional
        Return this layout's vector instead: MiniRocket block, level block (from a
        ring of the last L scaled samples, O(L x C) per step) and the constant.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.random.default_rng(1).normal(size=(40, 2))
    >>> p = fit_minirocket(stack_windows(x, np.array([19, 39]), 20), 84, seed=1)
    >>> s = p.stream()
    >>> out = [s.push(r) for r in x]  # the same array each time, updated in place
    >>> bool(np.array_equal(out[-1], transform_series(p, x)[-1]))
    True
    """

    def __init__(
        self,
        params: MiniRocketParams,
        mean: np.ndarray | None = None,
        scale: np.ndarray | None = None,
        constant: bool = False,
        layout: FeatureLayout | None = None,
    ):
        self.params = params
        if layout is not None and (
            layout.n_rocket != params.n_features or layout.n_channels != params.n_channels
        ):
            raise ValueError("feature layout does not match the MiniRocket parameters")
        self.layout = layout
        n_comb = params._plan.shape[0]
        L, C = params.window, params.n_channels
        self._fill = mean is not None
        self._mean = np.zeros(C) if mean is None else np.array(mean, dtype=np.float64)
        self._scale = np.ones(C) if scale is None else np.array(scale, dtype=np.float64)
        if self._mean.shape != (C,) or self._scale.shape != (C,):
            raise ValueError(f"mean and scale must have shape ({C},)")
        self._shape = (C,)
        self._last = np.zeros(C)
        self._y = np.zeros((n_comb // _K, L, _K))
        self._v = np.zeros((n_comb // _K, L, _K))
        self._counts = np.zeros(params.n_features, dtype=np.int64)
        self._buf = np.zeros(31 * _K)
        self._t = np.zeros(1, dtype=np.int64)
        if layout is not None:
            self._out = np.zeros(layout.n_features)
            self._out[layout.constant_index] = 1.0
        else:
            self._out = np.zeros(params.n_features + int(constant))
            if constant:
                self._out[-1] = 1.0
        self._x = np.zeros(C, dtype=np.float32)
        # Level block: a ring of the last L scaled samples (slot t % L), or nothing.
        self._levels = layout is not None and layout.levels
        self._ring = np.zeros((L if self._levels else 1, C), dtype=np.float32)
        self._acc = np.zeros(C)
        self._lev = (layout.level_start, layout.clip) if self._levels else (0, 1.0)
        # _push's arguments after the sample, gathered once: the arrays are updated in
        # place, and at a few microseconds a step the attribute look-ups would show.
        self._args = (
            self._mean,
            self._scale,
            self._last,
            self._fill,
            self._x,
            L,
            *params._lanes,
            self._y,
            self._v,
            self._counts,
            self._buf,
            self._t,
            self._out,
            self._levels,
            self._ring,
            self._acc,
            *self._lev,
        )
        self.reset()

    def reset(self) -> None:
        """Forget every sample pushed so far."""
        self._t[0] = -1
        self._last[:] = 0.0

    @property
    def n_seen(self) -> int:
        """Samples pushed since the last reset."""
        return int(self._t[0]) + 1

    def push(self, sample: np.ndarray) -> np.ndarray | None:
        """Add one (C,) sample; return the newest window's features or None.

        Returns None until L samples have been pushed. The features are float64
        holding the float32 values of the batch kernels; the array is reused by the
        next call: copy it to keep it.
        """
        x = np.asarray(sample, dtype=np.float64)
        if x.shape != self._shape:
            raise ValueError(f"sample has shape {x.shape}, expected {self._shape}")
        state = _push(x, *self._args)
        if state < 0:
            raise ValueError("sample contains non-finite values (scale and fill it first)")
        return self._out if state else None


# ----------------------------------------------------------------------------- kernels
# Every convolution value, in every kernel, is the float64 sum of its in-window taps
# ``w_m * y``, added in increasing m starting from 0.0, so that all entry points
# produce the same bits. The kernels below (combination-major) serve windows from
# scratch; they keep sums in a doubled ring (step tau at tau % L and tau % L + L) so
# that a window is a contiguous slice ``base .. base + L`` with ``base = start % L``:
# no modulo per tap. The lane kernels further down serve the stream and series.


@njit(cache=True, inline="always")
def _combo_sum(row, chans, c0, c1):
    s = 0.0
    for q in range(c0, c1):
        s += np.float64(row[chans[q]])
    return s


@njit(cache=True)
def _window_from_scratch(x, start, L, plan, chans, weights, biases, ybuf, vbuf, counts):
    """Rings and counts (combination-major) of the window ``x[start : start + L]``."""
    counts[:] = 0
    base = start % L
    for c in range(plan.shape[0]):
        c0, c1, d, k, f0, nf, interior = (
            plan[c, 0],
            plan[c, 1],
            plan[c, 2],
            plan[c, 3],
            plan[c, 4],
            plan[c, 5],
            plan[c, 6],
        )
        yrow = ybuf[c]
        for i in range(L):
            s = _combo_sum(x[start + i], chans, c0, c1)
            j = base + i
            yrow[j] = s
            yrow[j - L if j >= L else j + L] = s
        _window_values(yrow, base, vbuf[c], d, weights[k], L, interior, counts, biases, f0, nf)


@njit(cache=True, inline="always")
def _window_values(yrow, base, vrow, d, w, L, interior, counts, biases, f0, nf):
    """All L values of one combination's window into ``vrow`` (by step mod L), counted.

    Loops run tap-outer, position-inner (vectorisable); each position still adds its
    taps in increasing order from 0.0.
    """
    split = L - base  # window positions i < split sit at vrow[base + i], the rest wrap
    for i in range(L):
        vrow[i] = 0.0
    for m in range(9):
        off = (m - 4) * d
        lo = -off if off < 0 else 0
        hi = L - off if off > 0 else L
        wm = w[m]
        for i in range(lo, min(hi, split)):
            vrow[base + i] += wm * yrow[base + i + off]
        for i in range(max(lo, split), hi):
            vrow[base + i - L] += wm * yrow[base + i + off]
    lo = 4 * d if interior else 0
    hi = L - 4 * d if interior else L
    for f in range(f0, f0 + nf):
        b = biases[f]
        n = 0
        for i in range(lo, min(hi, split)):
            n += np.int64(vrow[base + i] > b)
        for i in range(max(lo, split), hi):
            n += np.int64(vrow[base + i - L] > b)
        counts[f] += n


@njit(cache=True)
def _denoms(plan, L, nfeat):
    den = np.zeros(nfeat)
    for c in range(plan.shape[0]):
        for f in range(plan[c, 4], plan[c, 4] + plan[c, 5]):
            den[f] = L - 8 * plan[c, 2] if plan[c, 6] else L
    return den


@njit(cache=True)
def _features_at_ends(x, ends, L, plan, chans, weights, biases):
    n_comb = plan.shape[0]
    nfeat = biases.shape[0]
    out = np.zeros((ends.shape[0], nfeat), dtype=np.float32)
    ybuf = np.zeros((n_comb, 2 * L))
    vbuf = np.zeros((n_comb, L))
    counts = np.zeros(nfeat, dtype=np.int64)
    den = _denoms(plan, L, nfeat)
    for n in range(ends.shape[0]):
        _window_from_scratch(
            x, ends[n] - L + 1, L, plan, chans, weights, biases, ybuf, vbuf, counts
        )
        for f in range(nfeat):
            out[n, f] = counts[f] / den[f]
    return out


# ----------------------------------------------------------------------- lane kernels
# The stream and the series pass keep their state per dilation g, time-major, one
# lane per combination: ``y[g, slot, lane]`` (combination sums) and ``v[g, slot,
# lane]`` (values), slot = step mod L. The 84 combinations of one dilation share
# every tap index, so they are updated by loops over contiguous lanes, which LLVM
# vectorises; the next step's rows sit next to this step's. Lanes are each
# dilation's combinations reordered (all-position ones first, see _make_lanes).


@njit(cache=True)
def _lane_sums(x, groups, chans, y, slot):
    """Combination sums of the sample ``x`` into ring slot ``slot``.

    Channel by channel over the lanes that have one more (a prefix of each part), so
    that each sum still adds its channels in aeon's order from 0.0.
    """
    u = np.uint64
    Q = chans.shape[1]
    for g in range(y.shape[0]):
        n0 = groups[g, 1]
        for r in range(_K):
            y[u(g), u(slot), u(r)] = 0.0
        for q in range(Q):
            for r in range(groups[g, 5 + q]):
                y[u(g), u(slot), u(r)] += np.float64(x[chans[u(g), u(q), u(r)]])
            for r in range(n0, n0 + groups[g, 5 + Q + q]):
                y[u(g), u(slot), u(r)] += np.float64(x[chans[u(g), u(q), u(r)]])


@njit(cache=True, inline="always")
def _lane_add(acc, w, yr):
    for r in range(acc.shape[0]):
        acc[r] += w[r] * yr[r]


@njit(cache=True, inline="always")
def _lane_count(counts, biases, q0, nf, lo, hi, val, sign):
    """``counts += sign * (val > bias)`` on lanes lo..hi of each of the nf biases."""
    vv = val[lo:hi]
    for f in range(nf):
        o = q0 + f * _K
        c = counts[o + lo : o + hi]
        b = biases[o + lo : o + hi]
        for r in range(hi - lo):
            c[r] += sign * np.int64(vv[r] > b[r])


@njit(cache=True)
def _lane_window(base, L, groups, weights, biases, y, v, counts):
    """All values and counts of the window starting at ring slot ``base``.

    Each value adds its in-window taps in increasing order from 0.0.
    """
    counts[:] = 0
    for g in range(groups.shape[0]):
        n0, d, nf, q0 = groups[g, 1], groups[g, 2], groups[g, 3], groups[g, 4]
        for i in range(L):
            row = base + i - L if base + i >= L else base + i
            vr = v[g, row]
            vr[:] = 0.0
            for m in range(9):
                jj = i + (m - 4) * d
                if 0 <= jj < L:
                    w = weights[(9 * g + m) * _K : (9 * g + m + 1) * _K]
                    _lane_add(vr, w, y[g, (base + jj) % L])
            hi = _K if 4 * d <= i < L - 4 * d else n0
            _lane_count(counts, biases, q0, nf, 0, hi, vr, 1)


@njit(cache=True, inline="always")
def _lane_gt(buf, k, r, b):
    return np.int64(buf[np.uint64(k * _K + r)] > b)


@njit(cache=True)
def _lane_step(x_new, t, L, groups, weights, chans, biases, y, v, counts, buf):
    """Advance lane state from the window ending at t - 1 to the one at t.

    Per dilation and lane: the leaving value is replaced by the new last one (taps
    0..4); the 4 positions losing their first tap are recomputed; the 4 gaining a
    last tap are the old value plus that tap (the same sum in the same order).

    The rows involved are first copied into ``buf`` (31 x 84 scratch), so that the
    loops that compute and count read one or two arrays at fixed offsets: LLVM
    vectorises those, not a loop over many runtime-offset rows (too many alias checks).
    """
    u = np.uint64  # unsigned indices: no negative-index fix-up, so loops vectorise
    base = (t - L + 1) % L  # new window start
    slot = t % L  # the leaving step and the new step share this slot
    _lane_sums(x_new, groups, chans, y, slot)
    for g in range(groups.shape[0]):
        n0, d, nf, q0 = groups[g, 1], groups[g, 2], groups[g, 3], groups[g, 4]
        # buf rows 0..7: y of window samples k*d - 1 (k = 1..8); 8..11: y of samples
        # L - 1 - k*d (k = 1..4); 12: the new sample's sums.
        for k in range(8):
            _lane_copy(buf, k, y, g, (base + (k + 1) * d - 1) % L)
        for k in range(4):
            _lane_copy(buf, 8 + k, y, g, (base + L - 1 - (k + 1) * d) % L)
        _lane_copy(buf, 12, y, g, slot)
        # 13..21: old values at the positions that change, by step mod L: the slot,
        # then j*d - 1 (j = 1..4), then L - 1 - j*d; 22..30 get their new values.
        _lane_copy(buf, 13, v, g, slot)
        for j in range(1, 5):
            _lane_copy(buf, 13 + j, v, g, (base + j * d - 1) % L)
            _lane_copy(buf, 17 + j, v, g, (base + L - 1 - j * d) % L)
        w = weights[9 * _K * g : 9 * _K * (g + 1)]
        for r in range(_K):
            w0, w1, w2, w3, w4 = w[r], w[_K + r], w[2 * _K + r], w[3 * _K + r], w[4 * _K + r]
            w5, w6, w7, w8 = w[5 * _K + r], w[6 * _K + r], w[7 * _K + r], w[8 * _K + r]
            y1, y2, y3, y4 = buf[r], buf[_K + r], buf[2 * _K + r], buf[3 * _K + r]
            y5, y6, y7, y8 = buf[4 * _K + r], buf[5 * _K + r], buf[6 * _K + r], buf[7 * _K + r]
            yn = buf[12 * _K + r]
            # New last position L - 1: taps 0..4.
            z = 0.0
            z += w0 * buf[11 * _K + r]
            z += w1 * buf[10 * _K + r]
            z += w2 * buf[9 * _K + r]
            z += w3 * buf[8 * _K + r]
            z += w4 * yn
            buf[22 * _K + r] = z
            # Position j*d - 1 holds taps 5 - j .. 8 (samples d - 1, 2d - 1, ...).
            z = 0.0
            z += w4 * y1
            z += w5 * y2
            z += w6 * y3
            z += w7 * y4
            z += w8 * y5
            buf[23 * _K + r] = z
            z = 0.0
            z += w3 * y1
            z += w4 * y2
            z += w5 * y3
            z += w6 * y4
            z += w7 * y5
            z += w8 * y6
            buf[24 * _K + r] = z
            z = 0.0
            z += w2 * y1
            z += w3 * y2
            z += w4 * y3
            z += w5 * y4
            z += w6 * y5
            z += w7 * y6
            z += w8 * y7
            buf[25 * _K + r] = z
            z = 0.0
            z += w1 * y1
            z += w2 * y2
            z += w3 * y3
            z += w4 * y4
            z += w5 * y5
            z += w6 * y6
            z += w7 * y7
            z += w8 * y8
            buf[26 * _K + r] = z
            # Position L - 1 - j*d gains tap 4 + j, the new sample.
            buf[27 * _K + r] = buf[18 * _K + r] + w5 * yn
            buf[28 * _K + r] = buf[19 * _K + r] + w6 * yn
            buf[29 * _K + r] = buf[20 * _K + r] + w7 * yn
            buf[30 * _K + r] = buf[21 * _K + r] + w8 * yn
        _lane_store(v, g, slot, buf, 22)
        for j in range(1, 5):
            _lane_store(v, g, (base + j * d - 1) % L, buf, 22 + j)
            _lane_store(v, g, (base + L - 1 - j * d) % L, buf, 26 + j)
        for f in range(nf):
            o = q0 + f * _K
            # Lanes counting all positions see every change (new minus old, 9 values).
            for r in range(n0):
                b = biases[u(o + r)]
                n = _lane_gt(buf, 22, r, b) - _lane_gt(buf, 13, r, b)
                for j in range(1, 5):
                    n += _lane_gt(buf, 22 + j, r, b) - _lane_gt(buf, 13 + j, r, b)
                    n += _lane_gt(buf, 26 + j, r, b) - _lane_gt(buf, 17 + j, r, b)
                counts[u(o + r)] += n
            # Interior lanes count [4d, L - 4d): the old value at 4d - 1 leaves it and
            # the new one at L - 1 - 4d enters.
            for r in range(n0, _K):
                b = biases[u(o + r)]
                counts[u(o + r)] += _lane_gt(buf, 30, r, b) - _lane_gt(buf, 17, r, b)


@njit(cache=True, inline="always")
def _lane_copy(buf, k, src, g, row):
    """``buf`` row k = ``src[g, row]``."""
    u = np.uint64
    for r in range(_K):
        buf[u(k * _K + r)] = src[u(g), u(row), u(r)]


@njit(cache=True, inline="always")
def _lane_store(dst, g, row, buf, k):
    """``dst[g, row]`` = ``buf`` row k."""
    u = np.uint64
    for r in range(_K):
        dst[u(g), u(row), u(r)] = buf[u(k * _K + r)]


@njit(cache=True, inline="always")
def _lane_out(counts, den, fmap, out):
    for q in range(counts.shape[0]):
        # The float32 value of the batch kernels, held in float64.
        out[fmap[q]] = np.float32(counts[q] / den[q])


@njit(cache=True)
def _push(x_in, mean, scale, last, fill, x32, L, groups, weights, chans, biases, fmap,
          den, y, v, counts, buf, tstate, out, levels, ring, acc, lev0, clip):  # fmt: skip
    """One stream step; returns -1 (non-finite input, nothing changed), 0 or 1 (ready).

    With ``levels`` the scaled sample also enters ``ring`` (slot t % L) and the level
    block of the window is written at ``out[lev0:]`` by the batch path's own kernel.
    """
    for j in range(x_in.shape[0]):
        z = (x_in[j] - mean[j]) / scale[j]
        if not np.isfinite(z):
            if not fill:
                return -1
            z = last[j]  # hold the last valid value (0 before any)
        last[j] = z
        x32[j] = np.float32(z)
    t = tstate[0] + 1
    tstate[0] = t
    if levels:
        for j in range(x32.shape[0]):
            ring[t % L, j] = x32[j]
    if t < L:
        # Until the first full window only the sums are kept (window start 0).
        _lane_sums(x32, groups, chans, y, t)
        if t < L - 1:
            return 0
        _lane_window(0, L, groups, weights, biases, y, v, counts)
    else:
        _lane_step(x32, t, L, groups, weights, chans, biases, y, v, counts, buf)
    _lane_out(counts, den, fmap, out)
    if levels:
        # The window's oldest sample (step t - L + 1) sits in slot (t + 1) % L.
        level_window(ring, (t + 1) % L, L, clip, acc, out, lev0)
    return 1


@njit(cache=True)
def _features_series(x, first, stride, L, groups, weights, chans, biases, fmap, den):
    n_comb = weights.shape[0] // 9
    T = x.shape[0]
    n_out = (T - 1 - first) // stride + 1
    out = np.zeros((n_out, biases.shape[0]), dtype=np.float32)
    y = np.zeros((n_comb // _K, L, _K))
    v = np.zeros((n_comb // _K, L, _K))
    counts = np.zeros(biases.shape[0], dtype=np.int64)
    buf = np.zeros(31 * _K)
    start = first - L + 1
    for t in range(start, first + 1):
        _lane_sums(x[t], groups, chans, y, t % L)
    _lane_window(start % L, L, groups, weights, biases, y, v, counts)
    n = 0
    for t in range(first, T):
        if t > first:
            _lane_step(x[t], t, L, groups, weights, chans, biases, y, v, counts, buf)
        if (t - first) % stride == 0:
            _lane_out(counts, den, fmap, out[n])
            n += 1
    return out
