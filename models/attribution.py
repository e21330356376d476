"""Which channels drive a Student's score (and its uncertainty) at a step:
per-channel attributions.

Two routes for the score, both from the Student alone (no twin, no label), for the operator who gets
a question and 47 channels:

- :func:`occlusion`: replace one channel's last window by its calibration mean (0
  after the Student's scaling, the level the Student learnt as nominal) and take the
  drop of the score; C + 1 feature evaluations of one window per step. MiniRocket's
  multivariate kernels read random subsets of channels, so a channel's drop includes
  what it does through the kernels it shares.
- :func:`head`: the linear head's contributions ``w_i (phi_i - phi0_i)`` against
  ``phi0``, the features of a window that holds every channel at its calibration
  mean, each mapped back to the channels its feature reads: a MiniRocket feature's
  share is spread evenly over its kernel's channel combination (the kernels read
  random subsets of up to 9 channels, so this route cannot tell those channels
  apart), a level feature's goes to its own channel, the intercept to none. One
  feature vector per step (the stream computes it anyway) and a sparse product:
  microseconds, against occlusion's C + 1 windows.
- :func:`uncertainty`: the same split for the uncertainty a question is asked on,
  ``u(phi) - u(phi0) = sigma2 (phi - phi0)' P (phi + phi0)``, feature by feature, mapped
  to the channels as the head route is. P is symmetric, so the terms add up to the
  uncertainty minus the calibration-mean window's; a term may be negative (P's
  off-diagonal). One P-times-vector product: a few milliseconds at k = 2,000.
- :func:`zscore`: the largest-z baseline an operator already has: each channel's
  ``|x - mean| / scale`` at the step, with the Student's scaler.

An attribution is a (C,) array in the Student's channel order, higher = more to
blame; :func:`top_channels` turns it into names with shares.

Examples
--------
>>> import numpy as np
>>> a = np.array([0.1, 3.0, -1.0])
>>> top_channels(a, ("x", "y", "z"), 2)
[('y', 0.968), ('x', 0.032)]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["channel_map", "head", "occlusion", "top_channels", "uncertainty", "zscore"]


def _window(student: Any, x: np.ndarray, step: int) -> np.ndarray:
    L = student.config.window
    if not L - 1 <= step < len(x):
        raise ValueError(f"step {step}: needs a full window of {L} samples (steps {L - 1}..)")
    return np.asarray(x[step - L + 1 : step + 1], dtype=np.float64)


def occlusion(student: Any, x: np.ndarray, step: int) -> np.ndarray:
    """Score drop when each channel's window is replaced by its calibration mean.

    ``x`` is a (T, C) series in the Student's channel order; ``step`` the step to
    explain (a full window must end there).
    """
    w = _window(student, x, step)
    L = student.config.window
    batch = np.repeat(w[None], w.shape[1] + 1, axis=0)
    for c in range(w.shape[1]):
        batch[c + 1, :, c] = student.scaler.mean[c]
    scores = np.array(
        [float(student.score_features(student.stream_features(b, L - 1, L))[0]) for b in batch]
    )
    return scores[0] - scores[1:]


def channel_map(student: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(M, phi0)``: the (n_features, C) matrix that spreads each head input over the
    channels it reads (rows sum to 1, the intercept's to 0) and the features of the
    all-calibration-mean window. Computed once per Student and kept on it."""
    cached = getattr(student, "_attribution_map", None)
    if cached is not None:
        return cached
    from faultbed.models.minirocket.transform import make_plan

    mr, lay = student.minirocket, student.layout
    C = len(student.channels)
    M = np.zeros((student.n_features, C))
    idx = np.asarray(mr.channel_indices)
    for lo, hi, _d, _k, f0, nf, _mode in make_plan(mr):
        chans = idx[lo:hi]
        M[f0 : f0 + nf, chans] += 1.0 / len(chans)
    if lay.levels:
        for c in range(C):
            M[lay.level_start + c, c] = 1.0  # the channel's window mean
            M[lay.level_start + C + c, c] = 1.0  # and its standard deviation
    L = student.config.window
    flat = np.repeat(np.asarray(student.scaler.mean, np.float64)[None], L, axis=0)
    phi0 = np.asarray(student.stream_features(flat, L - 1, L)[0], np.float64)
    student._attribution_map = (M, phi0)
    return M, phi0


def head(student: Any, x: np.ndarray, step: int, weights: np.ndarray | None = None) -> np.ndarray:
    """The head's contributions ``w_i (phi_i - phi0_i)`` at ``step``, summed per channel
    (module notes); they add up to the score minus the score of the calibration-mean
    window. ``weights`` replaces the head's current ``w`` (an online run explains with
    the Student's weights as loaded, whatever the head has learnt since)."""
    win = _window(student, x, step)
    L = student.config.window
    M, phi0 = channel_map(student)
    phi = np.asarray(student.stream_features(win, L - 1, L)[0], np.float64)
    w = np.asarray(student.head.w if weights is None else weights, np.float64)
    return (w * (phi - phi0)) @ M


def uncertainty(student: Any, x: np.ndarray, step: int) -> np.ndarray:
    """The uncertainty's terms ``(phi_i - phi0_i) [sigma2 P (phi + phi0)]_i`` at ``step``,
    summed per channel (module notes); they add up to the uncertainty minus that of the
    calibration-mean window, with the head as it is now."""
    win = _window(student, x, step)
    L = student.config.window
    M, phi0 = channel_map(student)
    phi = np.asarray(student.stream_features(win, L - 1, L)[0], np.float64)
    h = student.head
    q = float(h.sigma2) * np.asarray(h.times(phi + phi0), np.float64)
    return ((phi - phi0) * q) @ M


def zscore(student: Any, x: np.ndarray, step: int) -> np.ndarray:
    """``|x - mean| / scale`` of each channel at ``step`` (the Student's scaler)."""
    v = np.asarray(x[step], dtype=np.float64)
    return np.nan_to_num(np.abs(v - student.scaler.mean) / student.scaler.scale)


def top_channels(
    attribution: np.ndarray, channels: Sequence[str], k: int = 3
) -> list[tuple[str, float]]:
    """The ``k`` channels with the largest positive attribution and their shares of the
    positive total (rounded to 3 digits)."""
    a = np.clip(np.nan_to_num(np.asarray(attribution, dtype=np.float64)), 0.0, None)
    total = float(a.sum())
    order = np.argsort(-a, kind="stable")[:k]
    return [(channels[i], round(float(a[i]) / total, 3) if total else 0.0) for i in order]
