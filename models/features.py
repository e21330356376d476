"""The Student's feature vector: its layout and the level block's kernel.

MiniRocket's 84 kernels have weights summing to zero (six -1, three +2), so a
constant shift of a channel changes no convolution value except at the zero-padded
window edges: a power drain (+4.5 A on a current) or an overload is nearly invisible
to PPV features alone. The Student therefore appends *level features*: per channel,
the mean and the standard deviation (population, ``ddof=0``) of the same length-L
window of scaled, NaN-held values MiniRocket sees. :class:`FeatureLayout` is the one
definition of the vector, used by the batch path (:meth:`FeatureLayout.series`,
what ``Student.fit`` and ``Student.stream_features`` use) and, through its offsets,
by the streaming kernel of :class:`faultbed.models.minirocket.MiniRocketStream`
(which writes the blocks at this layout's offsets)::

    [ MiniRocket PPV (n_rocket) | means (C) | stds (C) | 1 ]
      ^ 0                         ^ level_start          ^ n_features - 1

The level block is absent when ``levels`` is False (then the layout is the original
``[PPV | 1]``). Both paths compute the level block with :func:`level_window` (a kernel of
:mod:`faultbed.models.minirocket.kernels`, re-exported here): float64
sums of the float32 scaled values, oldest sample first, mean first, then the mean of
squared deviations (two passes, so no cancellation), each rounded to float32, hence
stream and batch give the same bits.

Scale. Level values are clipped to ``[-clip, clip]`` (stds to ``[0, clip]``; default
clip 10, i.e. ten training standard deviations, already an unmistakable fault) and
divided by ``clip``, so the block lies in [-1, 1] like the PPV features in [0, 1]:

- one window far outside training (a +50 sigma fault) cannot blow up the ridge or
  an RLS update;
- the ridge penalty treats both blocks alike. Unscaled (values up to 10), the level
  block was the cheaper one to use, the chosen penalty rose 100-fold and shrank the
  PPV features away: on the distillation test (tests/models/test_distill.py) the
  Student then scored an injected cutoff (std -> 0) *below* nominal (score gaps
  -0.49 and 0.99 on its two new series, against 0.72 and 1.91 without level
  features). Scaled: 0.66 and 1.89, and a pure level shift is still caught
  (tests/models/test_features.py).

Signed means only: an ``|mean|`` block (direction-free) was tried and did not help
(a head trained on upward shifts still scored downward ones low). Cost: O(L x C)
per step, about 2 x 4,700 flops at L = 100, C = 47 (microseconds).

Examples
--------
>>> import numpy as np
>>> lay = FeatureLayout(n_rocket=84, n_channels=2, levels=True)
>>> lay.n_features, lay.level_start, lay.constant_index
(89, 84, 88)
>>> z = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 40.0]], dtype=np.float32)
>>> [round(float(v), 4) for v in level_block(z, np.array([2]), 3, 10.0)[0]]  # 14 -> 10
[0.2, 1.0, 0.1633, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from faultbed.models.minirocket import transform_series

# numba's cache does not see edits to a callee in another module: after changing
# level_window in models/minirocket/kernels.py, touch this file (or clear NUMBA_CACHE_DIR).
from faultbed.models.minirocket.kernels import level_window
from numba import njit

__all__ = ["LEVEL_CLIP", "FeatureLayout", "level_block", "level_window"]

LEVEL_CLIP = 10.0


@dataclass(frozen=True)
class FeatureLayout:
    """Where each block sits in the Student's feature vector (module notes).

    Attributes
    ----------
    n_rocket : int
        MiniRocket features (first block).
    n_channels : int
        Channels C; the level block holds C means then C stds.
    levels : bool
        Whether the level block is present.
    clip : float
        Level values are clipped to ``[-clip, clip]`` (> 0).
    """

    n_rocket: int
    n_channels: int
    levels: bool = True
    clip: float = LEVEL_CLIP

    def __post_init__(self) -> None:
        if self.n_rocket < 0 or self.n_channels < 1:
            raise ValueError(
                f"FeatureLayout: bad sizes n_rocket={self.n_rocket}, n_channels={self.n_channels}"
            )
        if not (np.isfinite(self.clip) and self.clip > 0):
            raise ValueError(f"FeatureLayout.clip: expected a number > 0, got {self.clip!r}")

    @property
    def n_level(self) -> int:
        """Length of the level block (2 C, or 0 without it)."""
        return 2 * self.n_channels if self.levels else 0

    @property
    def level_start(self) -> int:
        """Index of the first level feature (the first channel's mean)."""
        return self.n_rocket

    @property
    def constant_index(self) -> int:
        """Index of the constant 1 (the head's intercept), the last entry."""
        return self.n_rocket + self.n_level

    @property
    def n_features(self) -> int:
        """Length of the whole vector, constant included."""
        return self.constant_index + 1

    def names(self, channels: tuple[str, ...] | list[str]) -> list[str]:
        """A name per entry: ``ppv[i]``, ``mean[ch]``, ``std[ch]``, ``const``."""
        if len(channels) != self.n_channels:
            raise ValueError(f"expected {self.n_channels} channel names, got {len(channels)}")
        out = [f"ppv[{i}]" for i in range(self.n_rocket)]
        if self.levels:
            out += [f"{k}[{c}]" for k in ("mean", "std") for c in channels]
        return [*out, "const"]

    def series(self, params, z: np.ndarray, stride: int = 1) -> np.ndarray:
        """Features without the constant at window ends ``L - 1, L - 1 + stride, ...``.

        Parameters
        ----------
        params : models.minirocket.MiniRocketParams
        z : (T, C) array
            Scaled, filled (finite) series.
        stride : int
            Distance between window ends.

        Returns
        -------
        (n, n_features - 1) float32, the same bits as the stream's vectors.
        """
        rocket = transform_series(params, z, stride)
        if not self.levels:
            return rocket
        L = params.window
        ends = np.arange(L - 1, z.shape[0], int(stride), dtype=np.int64)
        out = np.empty((rocket.shape[0], self.n_features - 1), dtype=np.float32)
        out[:, : self.n_rocket] = rocket
        del rocket
        z32 = np.ascontiguousarray(z, dtype=np.float32)
        out[:, self.level_start :] = level_block(z32, ends, L, self.clip)
        return out


def level_block(z: np.ndarray, ends: np.ndarray, L: int, clip: float) -> np.ndarray:
    """(len(ends), 2 C) float32: means then stds of ``z[e - L + 1 : e + 1]``, clipped
    to ``[-clip, clip]`` and divided by ``clip``."""
    z32 = np.ascontiguousarray(z, dtype=np.float32)
    e = np.ascontiguousarray(ends, dtype=np.int64).reshape(-1)
    if z32.ndim != 2:
        raise ValueError(f"expected a (T, C) series, got shape {z32.shape}")
    if e.size and (e.min() < L - 1 or e.max() >= z32.shape[0]):
        raise ValueError(f"window ends must lie in [{L - 1}, {z32.shape[0]})")
    return _level_block(z32, e, int(L), float(clip))


@njit(cache=True)
def _level_block(z, ends, L, clip):
    C = z.shape[1]
    out = np.zeros((ends.shape[0], 2 * C), dtype=np.float32)
    row = np.zeros(2 * C)
    acc = np.zeros(C)
    for n in range(ends.shape[0]):
        level_window(z, ends[n] - L + 1, L, clip, acc, row, 0)
        for j in range(2 * C):
            out[n, j] = row[j]
    return out
