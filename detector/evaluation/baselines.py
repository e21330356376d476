"""Baselines the paper compares against: a naive RLS on raw channels, the Teacher alone.

Naive RLS (the paper's "RLS applied at each time step of the time series"): the same
RLS head as the Student (:class:`faultbed.models.rls.RLSHead`, same forgetting factor, same
bounded-P remedy), on the **raw per-step channels** instead of MiniRocket features:
x_t = [z_t, 1], z_t the sample scaled by a :class:`~models.preprocess.ChannelScaler`
fitted on the nominal training missions (NaN held at the last valid value), and 1 an
intercept. It is fitted offline exactly as the Student's head is: a weighted ridge
regression on the original and augmented training recordings against the Teacher's
pseudo-labels (weights gamma), whose solution initialises w and P
(P = (X' G X + alpha I)^-1, sigma^2 = the mean squared training residual).
Online it learns from the same operator, and the answers map onto the score scale
with the Student's own :meth:`answer_to_target`, so both speak the same units.

:class:`NaiveRLSStudent` has what :class:`faultbed.detector.online.detector.OnlineDetector` needs
of a
Student (``channels``, ``config.window``, ``stream()``, ``head``,
``answer_to_target``), so the baseline runs through the very same online loop and
replay as the Student.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> x = rng.normal(size=(500, 3)); y = 2.0 * x[:, 0]
>>> b = NaiveRLSStudent.fit([x], [y], [np.ones(500)], channels=("a", "b", "c"), lam=1.0,
...                         answer_to_target=lambda v: v)
>>> round(float(b.head.w[0] / b.scaler.scale[0]), 2)  # the slope, in raw units
2.0
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.rls import RLSHead


@dataclass(frozen=True)
class _Config:
    window: int = 1


class _RawStream:
    """One sample in, its raw-channel feature vector [z, 1] out (no warm-up)."""

    def __init__(self, scaler: ChannelScaler):
        self.scaler = scaler
        self._last = np.zeros(scaler.n_channels)
        self._out = np.ones(scaler.n_channels + 1)

    def push(self, sample: np.ndarray) -> np.ndarray:
        z = (np.asarray(sample, dtype=np.float64) - self.scaler.mean) / self.scaler.scale
        ok = np.isfinite(z)
        self._last[ok] = z[ok]
        self._out[:-1] = self._last
        return self._out


def raw_features(scaler: ChannelScaler, x: np.ndarray) -> np.ndarray:
    """(T, C+1) features of a (T, C) series: scaled channels (NaN rule) and 1.

    Examples
    --------
    >>> s = ChannelScaler(mean=np.zeros(1), scale=np.full(1, 2.0))
    >>> raw_features(s, np.array([[4.0], [np.nan]])).tolist()
    [[2.0, 1.0], [2.0, 1.0]]
    """
    z = scaler.transform(x)
    return np.hstack([z, np.ones((z.shape[0], 1))])


def weighted_ridge(
    X: np.ndarray, y: np.ndarray, g: np.ndarray, alpha: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted ridge: w, P = (X' G X + alpha I)^-1 and the mean squared residual."""
    if alpha <= 0:
        raise ValueError(f"ridge alpha must be > 0, got {alpha}")
    gram = (X * g[:, None]).T @ X + alpha * np.eye(X.shape[1])
    P = np.linalg.inv(gram)
    P = 0.5 * (P + P.T)
    w = P @ (X.T @ (g * y))
    r = y - X @ w
    sigma2 = float(np.mean(r * r))  # as the Student's head: the mean squared residual
    return w, P, sigma2


class NaiveRLSStudent:
    """The naive RLS baseline, shaped like a Student for the online detector.

    Use :meth:`fit`; see the module docstring.
    """

    def __init__(
        self,
        channels: Sequence[str],
        scaler: ChannelScaler,
        head: RLSHead,
        answer_to_target: Callable[[float], float],
    ):
        self.channels = tuple(channels)
        self.scaler = scaler
        self.head = head
        self.config = _Config()
        self._answer = answer_to_target

    @classmethod
    def fit(
        cls,
        series: Sequence[np.ndarray],
        targets: Sequence[np.ndarray],
        weights: Sequence[np.ndarray],
        *,
        channels: Sequence[str],
        answer_to_target: Callable[[float], float],
        lam: float = 0.99,
        alpha: float = 1.0,
        beta: float = 0.99,
        kappa: float | None = 10.0,
        nominal: Sequence[np.ndarray] | None = None,
    ) -> NaiveRLSStudent:
        """Fit the scaler (on ``nominal``, default ``series``) and the ridge head.

        Parameters
        ----------
        series, targets, weights : sequences of arrays
            Training recordings (T_i, C), their pseudo-labels (T_i,) and weights (T_i,).
        channels : sequence of str
            Channel names, in column order.
        answer_to_target : callable
            Maps an operator answer in [0, 1] onto the target scale (the Student's).
        lam, alpha, beta, kappa : float
            RLS forgetting factor, ridge strength, sigma^2 EWMA factor, P bound.
        nominal : sequence of arrays, optional
            Recordings to fit the channel scaling on (the nominal ones).

        Raises
        ------
        ValueError
            When the sequences differ in length or an array has the wrong shape.
        """
        if not (len(series) == len(targets) == len(weights)) or not series:
            raise ValueError(
                f"naive RLS: {len(series)} series, {len(targets)} targets, {len(weights)} weights"
            )
        for i, (x, y, g) in enumerate(zip(series, targets, weights, strict=True)):
            if np.ndim(x) != 2 or np.shape(x)[1] != len(channels):
                raise ValueError(
                    f"naive RLS: series {i} has shape {np.shape(x)}, expected (T, {len(channels)})"
                )
            if np.shape(y) != (len(x),) or np.shape(g) != (len(x),):
                raise ValueError(f"naive RLS: targets/weights {i} do not match series {i}")
        scaler = ChannelScaler().fit(list(nominal) if nominal is not None else list(series))
        X = np.vstack([raw_features(scaler, x) for x in series])
        y = np.concatenate([np.asarray(t, dtype=np.float64) for t in targets])
        g = np.concatenate([np.asarray(t, dtype=np.float64) for t in weights])
        w, P, sigma2 = weighted_ridge(X, y, g, alpha)
        head = RLSHead(w, P, lam=lam, sigma2=sigma2, beta=beta, p0=1.0 / alpha, kappa=kappa)
        return cls(channels, scaler, head, answer_to_target)

    def stream(self) -> _RawStream:
        """A per-sample feature stream (for
        :class:`faultbed.detector.online.detector.OnlineDetector`)."""
        return _RawStream(self.scaler)

    def features(self, x: np.ndarray) -> np.ndarray:
        """Features of every step of a (T, C) series (for the fast replay)."""
        return raw_features(self.scaler, x)

    def answer_to_target(self, value: float) -> float:
        """An operator answer in [0, 1] on the target scale (the Student's mapping)."""
        return float(self._answer(value))


def naive_to_arrays(b: NaiveRLSStudent) -> dict[str, np.ndarray]:
    """Arrays that restore a naive RLS baseline (with its answer mapping's two ends)."""
    arrays = {f"rls.{k}": v for k, v in b.head.to_arrays(prefix="").items()}
    arrays["scaler.mean"] = b.scaler.mean
    arrays["scaler.scale"] = b.scaler.scale
    arrays["answer_scale"] = np.array([b.answer_to_target(0.0), b.answer_to_target(1.0)])
    return arrays


def naive_from_arrays(arrays: dict[str, np.ndarray], channels: Sequence[str]) -> NaiveRLSStudent:
    """Inverse of :func:`naive_to_arrays` (ValueError on missing or bad arrays).

    Examples
    --------
    >>> x = np.random.default_rng(0).normal(size=(50, 2))
    >>> b = NaiveRLSStudent.fit([x], [x[:, 0]], [np.ones(50)], channels=("a", "b"),
    ...                         answer_to_target=lambda v: 2 * v)
    >>> c = naive_from_arrays(naive_to_arrays(b), ("a", "b"))
    >>> bool(np.array_equal(c.head.w, b.head.w)), c.answer_to_target(0.5)
    (True, 1.0)
    """
    for key in ("scaler.mean", "scaler.scale", "answer_scale"):
        if key not in arrays:
            raise ValueError(f"naive RLS: missing array {key!r}")
    head = RLSHead.from_arrays(arrays, prefix="rls.")
    scaler = ChannelScaler(mean=arrays["scaler.mean"], scale=arrays["scaler.scale"])
    if scaler.n_channels != len(channels) or head.k != len(channels) + 1:
        raise ValueError(
            f"naive RLS: arrays are for {scaler.n_channels} channels, not {len(channels)}"
        )
    lo, hi = (float(v) for v in np.asarray(arrays["answer_scale"], dtype=np.float64))
    return NaiveRLSStudent(channels, scaler, head, lambda v: lo + float(v) * (hi - lo))
