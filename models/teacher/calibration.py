"""Per-channel calibration of reconstruction errors, and their combination per step.

A Teacher produces a (T, C) error (squared reconstruction error per step and
channel). Each channel's error is first smoothed by a centred moving average of
``smooth`` steps (25 by default, half a second at 50 Hz: a persistent shift builds up,
an isolated nominal burst does not; 1 turns it off). Raw errors are not comparable
across channels: a noisy wheel current has large errors everywhere, a battery voltage
tiny ones. Each channel's error is divided
by its nominal scale, the ``quantile`` (0.99 by default) of that channel's error on
held-out nominal data, so a calibrated value above 1 is rarer than 1 in 100 on
nominal data in every channel. Channels are then combined per step:

``mean``  the mean over channels (smooth; dilutes a fault on one channel of 50);
``max``   the largest calibrated error (sensitive; noisier);
``topk``  the mean of the ``k`` largest (default, k = 3: a fault on one to a few
          channels stands out, one noisy channel alone does not).

The combined score's mean and standard deviation on the held-out nominal data are
kept too: the ensemble Teacher z-scores its members with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

REDUCTIONS = ("mean", "max", "topk")


@dataclass
class ErrorCalibration:
    """Per-channel nominal error scale and the rule combining channels."""

    scale: np.ndarray
    reduce: str = "topk"
    k: int = 3
    smooth: int = 25
    nominal_mean: float = 0.0
    nominal_std: float = 1.0

    @classmethod
    def fit(
        cls,
        errors: Sequence[np.ndarray],
        *,
        quantile: float = 0.99,
        reduce: str = "topk",
        k: int = 3,
        smooth: int = 25,
    ) -> ErrorCalibration:
        """Fit on (T, C) errors of held-out nominal data.

        Examples
        --------
        >>> e = np.abs(np.random.default_rng(0).normal(size=(1000, 2))) * [1.0, 10.0]
        >>> cal = ErrorCalibration.fit([e], reduce="mean")
        >>> bool(abs(cal.scale[1] / cal.scale[0] - 10) < 2)
        True
        """
        if reduce not in REDUCTIONS:
            raise ValueError(f"channel reduction must be one of {REDUCTIONS}, got {reduce!r}")
        if not 0.0 < quantile <= 1.0:
            raise ValueError(f"calibration quantile must be in (0, 1], got {quantile}")
        if int(smooth) != smooth or smooth < 1:
            raise ValueError(f"calibration smooth must be an integer >= 1, got {smooth}")
        smooth = int(smooth)
        stacked = np.concatenate([_smooth(e, smooth) for e in errors], axis=0)
        q = np.quantile(stacked, quantile, axis=0)
        # A channel that never errs (constant) must not turn float noise into alarms.
        positive = q[q > 0]
        floor = 1e-3 * float(np.median(positive)) if positive.size else 1.0
        scale = np.maximum(q, max(floor, 1e-12))
        cal = cls(scale=scale, reduce=reduce, k=int(k), smooth=smooth)
        combined = np.concatenate([cal.combine(e) for e in errors])
        cal.nominal_mean = float(combined.mean())
        std = float(combined.std())
        cal.nominal_std = std if std > 1e-12 else 1.0
        return cal

    def calibrated(self, errors: np.ndarray) -> np.ndarray:
        """(T, C) errors -> (T, C) smoothed errors over each channel's nominal scale."""
        return _smooth(errors, self.smooth) / self.scale

    def combine(self, errors: np.ndarray) -> np.ndarray:
        """(T, C) errors -> (T,) calibrated score."""
        z = self.calibrated(errors)
        if self.reduce == "mean":
            return z.mean(axis=1)
        if self.reduce == "max":
            return z.max(axis=1)
        k = min(self.k, z.shape[1])
        return np.partition(z, z.shape[1] - k, axis=1)[:, -k:].mean(axis=1)

    def to_json(self) -> dict:
        """Settings for ``faultbed.json``; the scale array is stored separately."""
        return {
            "reduce": self.reduce,
            "k": self.k,
            "smooth": self.smooth,
            "nominal_mean": self.nominal_mean,
            "nominal_std": self.nominal_std,
        }

    @classmethod
    def from_json(cls, d: dict, scale: np.ndarray) -> ErrorCalibration:
        """Inverse of :meth:`to_json` plus the stored scale."""
        reduce = d.get("reduce")
        if reduce not in REDUCTIONS:
            raise ValueError(f"calibration field 'reduce' is {reduce!r}, not one of {REDUCTIONS}")
        return cls(
            scale=np.asarray(scale, dtype=np.float64),
            reduce=reduce,
            k=int(d.get("k", 3)),
            smooth=int(d.get("smooth", 1)),
            nominal_mean=float(d["nominal_mean"]),
            nominal_std=float(d["nominal_std"]),
        )


def _smooth(errors: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` steps per column (edges: nearest value)."""
    e = np.asarray(errors, dtype=np.float64)
    if n <= 1:
        return e
    from scipy.ndimage import uniform_filter1d

    out = uniform_filter1d(e, n, axis=0, mode="nearest")
    # The running sum cancels catastrophically after a huge or non-finite value (a
    # 1e30 spike left every later step at 1e44); such columns are averaged exactly.
    wild = ~np.all(np.abs(e) <= _RUNNING_SUM_SAFE, axis=0)
    for c in np.flatnonzero(wild):
        padded = np.pad(e[:, c], (n // 2, n - 1 - n // 2), mode="edge")
        out[:, c] = np.lib.stride_tricks.sliding_window_view(padded, n).mean(axis=1)
    return out


# Largest error the running-sum moving average handles without visible cancellation.
_RUNNING_SUM_SAFE = 1e6
