"""Channel scaling and the missing-value rule shared by the Teachers and the Student.

The rule for a missing value (NaN, e.g. GNSS without a fix) is the same offline and
online: a channel holds its last valid value; before any valid value it reads its
training mean (0 after scaling). Scaling is global per channel, fitted once on the
training data, so that level shifts (a power drain, an overload) stay visible to
every model; per-window normalisation would hide them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ChannelScaler:
    """Per-channel standardisation with the forward-fill rule for NaN.

    Examples
    --------
    >>> import numpy as np
    >>> s = ChannelScaler().fit([np.array([[0.0, 1.0], [2.0, np.nan], [4.0, 3.0]])])
    >>> s.transform(np.array([[2.0, np.nan], [np.nan, 3.0]])).round(3).tolist()
    [[0.0, 0.0], [0.0, 1.0]]
    """

    def __init__(self, mean: np.ndarray | None = None, scale: np.ndarray | None = None):
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.scale = None if scale is None else np.asarray(scale, dtype=np.float64)

    @property
    def n_channels(self) -> int:
        """Number of channels the scaler was fitted on."""
        if self.mean is None:
            raise ValueError("ChannelScaler is not fitted")
        return self.mean.shape[0]

    def fit(self, series: Sequence[np.ndarray], min_scale: float = 1e-6) -> ChannelScaler:
        """Fit mean and standard deviation per channel over all series, ignoring NaN."""
        stacked = np.concatenate([np.asarray(x, dtype=np.float64) for x in series], axis=0)
        if stacked.ndim != 2:
            raise ValueError(f"expected (T, C) arrays, got shape {stacked.shape}")
        with np.errstate(all="ignore"):
            mean = np.nanmean(stacked, axis=0)
            std = np.nanstd(stacked, axis=0)
        # A channel that never had a value (or never moved) must not produce NaN/inf.
        self.mean = np.where(np.isfinite(mean), mean, 0.0)
        self.scale = np.where(np.isfinite(std) & (std > min_scale), std, 1.0)
        return self

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Scale a (T, C) array, filling NaN by the forward-fill rule. Returns float64."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_channels:
            raise ValueError(f"expected an array of shape (T, {self.n_channels}), got {x.shape}")
        z = (x - self.mean) / self.scale
        return forward_fill(z, fill=0.0)

    def to_dict(self) -> dict[str, np.ndarray]:
        """Arrays to store in an artifact."""
        return {"mean": self.mean, "scale": self.scale}

    @classmethod
    def from_dict(cls, d: dict[str, np.ndarray]) -> ChannelScaler:
        """Restore from :meth:`to_dict` output."""
        return cls(mean=d["mean"], scale=d["scale"])


def forward_fill(z: np.ndarray, fill: float = 0.0) -> np.ndarray:
    """Replace NaN by the last valid value of the same column; leading NaN by ``fill``."""
    z = np.array(z, dtype=np.float64, copy=True)
    bad = ~np.isfinite(z)
    if not bad.any():
        return z
    n = z.shape[0]
    idx = np.where(~bad, np.arange(n)[:, None], -1)
    np.maximum.accumulate(idx, axis=0, out=idx)
    cols = np.arange(z.shape[1])[None, :]
    filled = np.where(idx >= 0, z[np.maximum(idx, 0), cols], fill)
    return filled
