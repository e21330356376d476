"""MiniRocket features: parameters fitted by aeon, our own batch and streaming kernels.

The package, by job: :mod:`~faultbed.models.minirocket.parameters` (the fitted
parameters, their validation and serialisation, the aeon fit),
:mod:`~faultbed.models.minirocket.kernels` (pure numba kernels, ``cache=True``),
:mod:`~faultbed.models.minirocket.transform` (batch transforms, the kernels' lane
planning) and :mod:`~faultbed.models.minirocket.stream` (the per-step transform).
It imports nothing else of the project but :mod:`faultbed.models.windows`.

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

from faultbed.models.minirocket.parameters import MiniRocketParams, fit_minirocket
from faultbed.models.minirocket.stream import MiniRocketStream
from faultbed.models.minirocket.transform import (
    transform_at_ends,
    transform_series,
    transform_windows,
)
from faultbed.models.windows import stack_windows

__all__ = [
    "MiniRocketParams",
    "MiniRocketStream",
    "fit_minirocket",
    "stack_windows",
    "transform_at_ends",
    "transform_series",
    "transform_windows",
]
