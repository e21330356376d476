"""The classical reference Teacher: windowed PCA reconstruction.

The channels are scaled globally (:class:`faultbed.models.preprocess.ChannelScaler`, fitted on
the training data, NaN held at the last valid value). Windows of ``window`` steps over
all channels are flattened (``window * C`` values) and a PCA is fitted on training
windows (taken every ``train_stride`` steps, at most ``max_train_windows`` of them,
drawn with the seed). A window's error is its squared residual after projection on
the leading components (``n_components``: a count, or the fraction of variance to
keep); a step's error per channel is the mean over every window that covers it.
Errors are calibrated per channel on held-out nominal data
(:mod:`faultbed.models.teacher.calibration`) and combined across channels.

Because the windows span all channels and the scaling is global, a level shift that
breaks the usual relation between channels (more battery current for the same wheel
speeds) leaves a residual even when the shift lasts longer than a window.

Examples
--------
>>> rng = np.random.default_rng(0)
>>> x = np.cumsum(rng.normal(size=(600, 3)), axis=0)
>>> t = PCATeacher(("a", "b", "c"), window=8).fit([x], seed=0)
>>> s = t.score(x)
>>> s.shape, bool(np.isfinite(s).all())
((600,), True)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.teacher.artifact import (
    check_channels,
    check_series,
    finite_scores,
    holdout_split,
    load_npz,
    read_manifest,
    write_manifest,
)
from faultbed.models.teacher.calibration import ErrorCalibration

ARRAYS = "pca.npz"


class PCATeacher:
    """Windowed PCA reconstruction Teacher (see the module docstring)."""

    kind = "pca"

    def __init__(
        self,
        channels: Sequence[str],
        *,
        window: int = 16,
        n_components: float = 0.95,
        train_stride: int = 4,
        max_train_windows: int = 20_000,
        holdout: float = 0.2,
        quantile: float = 0.99,
        reduce: str = "topk",
        topk: int = 3,
        smooth: int = 25,
    ) -> None:
        self.channels = check_channels(channels)
        if int(window) != window or window < 2:
            raise ValueError(f"pca: window must be an integer >= 2, got {window}")
        if not (
            0.0 < n_components < 1.0 or (n_components >= 1 and int(n_components) == n_components)
        ):
            raise ValueError(
                f"pca: n_components must be a count >= 1 or a variance fraction in (0, 1), "
                f"got {n_components}"
            )
        self.window = int(window)
        self.n_components = n_components
        self.train_stride = int(train_stride)
        self.max_train_windows = int(max_train_windows)
        self.holdout = float(holdout)
        self.quantile = float(quantile)
        self.reduce = reduce
        self.topk = int(topk)
        self.smooth = int(smooth)
        self.scaler: ChannelScaler | None = None
        self.mean_: np.ndarray | None = None
        self.components_: np.ndarray | None = None
        self.calibration: ErrorCalibration | None = None
        self.last_score_stats: dict[str, float] = {}
        self.fit_seconds: float = 0.0

    @property
    def min_length(self) -> int:
        """Shortest series the Teacher can fit on or score."""
        return self.window

    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> PCATeacher:
        """Fit scaling, PCA and calibration on nominal (T, C) series.

        ``time_budget_s`` and ``progress`` are accepted for the common interface; the
        fit takes seconds.
        """
        t0 = time.perf_counter()
        if len(series) == 0:
            raise ValueError("pca: no training series given")
        series = [
            check_series(x, len(self.channels), self.window, f"training series {i}")
            for i, x in enumerate(series)
        ]
        train, held = holdout_split(series, self.holdout, max(self.window, 4 * self.window))
        self.scaler = ChannelScaler().fit(train)
        rng = np.random.default_rng(seed)
        windows = np.concatenate(
            [_windows(self.scaler.transform(x), self.window)[:: self.train_stride] for x in train]
        )
        if windows.shape[0] > self.max_train_windows:
            pick = np.sort(rng.choice(windows.shape[0], self.max_train_windows, replace=False))
            windows = windows[pick]
        self.mean_ = windows.mean(axis=0)
        centred = windows - self.mean_
        cov = centred.T @ centred / max(windows.shape[0] - 1, 1)
        eigval, eigvec = np.linalg.eigh(cov)
        order = np.argsort(eigval)[::-1]
        eigval, eigvec = np.clip(eigval[order], 0.0, None), eigvec[:, order]
        if self.n_components < 1:
            ratio = np.cumsum(eigval) / max(eigval.sum(), 1e-300)
            k = int(np.searchsorted(ratio, self.n_components) + 1)
        else:
            k = int(self.n_components)
        k = max(1, min(k, eigvec.shape[1] - 1))
        self.components_ = np.ascontiguousarray(eigvec[:, :k].T)
        self.calibration = ErrorCalibration.fit(
            [self.channel_errors(x) for x in held],
            quantile=self.quantile,
            reduce=self.reduce,
            k=self.topk,
            smooth=self.smooth,
        )
        self.fit_seconds = time.perf_counter() - t0
        return self

    def channel_errors(self, x: np.ndarray) -> np.ndarray:
        """(T, C) uncalibrated squared reconstruction error per step and channel."""
        if self.components_ is None or self.scaler is None:
            raise ValueError("pca: the Teacher is not fitted")
        x = check_series(x, len(self.channels), self.window)
        z = self.scaler.transform(x)
        n_steps, n_ch = z.shape
        w = self.window
        n_win = n_steps - w + 1
        err = np.zeros((n_steps, n_ch))
        count = np.zeros(n_steps)
        v = self.components_
        # Chunks bound the memory of the flattened windows on long recordings.
        chunk = max(1, 2**22 // (w * n_ch))
        for a in range(0, n_win, chunk):
            b = min(n_win, a + chunk)
            win = _windows(z[a : b + w - 1], w) - self.mean_
            resid = win - (win @ v.T) @ v
            r2 = (resid**2).reshape(b - a, w, n_ch)
            for j in range(w):
                err[a + j : b + j] += r2[:, j, :]
                count[a + j : b + j] += 1
        return err / count[:, None]

    def channel_attribution(self, x: np.ndarray) -> np.ndarray:
        """(T, C) per step and channel: the smoothed reconstruction error over the
        channel's calibration scale, the values the score combines."""
        if self.calibration is None:
            raise ValueError("pca: the Teacher is not fitted")
        return self.calibration.calibrated(self.channel_errors(x))

    def score(self, x: np.ndarray) -> np.ndarray:
        """(T,) anomaly score, one finite value per step; higher is more anomalous."""
        if self.calibration is None:
            raise ValueError("pca: the Teacher is not fitted")
        t0 = time.perf_counter()
        s = finite_scores(self.calibration.combine(self.channel_errors(x)))
        dt = time.perf_counter() - t0
        n = float(np.asarray(x).shape[0] * len(self.channels))
        self.last_score_stats = {"channel_steps": n, "seconds": dt, "throughput": n / max(dt, 1e-9)}
        return s

    def save(self, directory: Path) -> None:
        """Write ``faultbed.json`` and ``pca.npz`` into ``directory``."""
        if self.calibration is None or self.scaler is None:
            raise ValueError("pca: cannot save an unfitted Teacher")
        directory = Path(directory)
        write_manifest(directory, self.kind, self.channels, **self._settings())
        np.savez(
            directory / ARRAYS,
            scaler_mean=self.scaler.mean,
            scaler_scale=self.scaler.scale,
            pca_mean=self.mean_,
            components=self.components_,
            calibration_scale=self.calibration.scale,
        )

    def _settings(self) -> dict[str, Any]:
        return {
            "window": self.window,
            "n_components": self.n_components,
            "n_components_fitted": int(self.components_.shape[0]),
            "train_stride": self.train_stride,
            "max_train_windows": self.max_train_windows,
            "holdout": self.holdout,
            "quantile": self.quantile,
            "reduce": self.reduce,
            "topk": self.topk,
            "smooth": self.smooth,
            "calibration": self.calibration.to_json(),
            "fit_seconds": self.fit_seconds,
        }

    @classmethod
    def load(cls, directory: Path) -> PCATeacher:
        """Load a Teacher saved by :meth:`save`; refuses anything else."""
        directory = Path(directory)
        doc = read_manifest(directory, cls.kind)
        where = directory / "faultbed.json"
        try:
            t = cls(
                doc["channels"],
                window=doc["window"],
                n_components=doc["n_components"],
                train_stride=doc["train_stride"],
                max_train_windows=doc["max_train_windows"],
                holdout=doc["holdout"],
                quantile=doc["quantile"],
                reduce=doc["reduce"],
                topk=doc["topk"],
                smooth=doc["smooth"],
            )
            cal = doc["calibration"]
        except KeyError as exc:
            raise ValueError(f"{where}: missing field {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: invalid field ({exc})") from None
        path = directory / ARRAYS
        if not path.is_file():
            raise OSError(f"{path}: missing (the PCA Teacher's arrays)")
        arrays = load_npz(path)
        n_ch, dim = len(t.channels), len(t.channels) * t.window
        expect = {
            "scaler_mean": (n_ch,),
            "scaler_scale": (n_ch,),
            "pca_mean": (dim,),
            "calibration_scale": (n_ch,),
        }
        for name, shape in expect.items():
            if name not in arrays or arrays[name].shape != shape:
                got = arrays[name].shape if name in arrays else "missing"
                raise ValueError(f"{path}: array {name!r} should have shape {shape}, got {got}")
        comp = arrays.get("components")
        if comp is None or comp.ndim != 2 or comp.shape[1] != dim or not 1 <= comp.shape[0] <= dim:
            got = comp.shape if comp is not None else "missing"
            raise ValueError(
                f"{path}: array 'components' should have shape (k, {dim}), 1 <= k <= {dim}, "
                f"got {got}"
            )
        extra = sorted(set(arrays) - {*expect, "components"})
        if extra:
            raise ValueError(f"{path}: unexpected array {extra[0]!r}; not a PCA Teacher file")
        for name, a in arrays.items():
            if a.dtype != np.float64 or not np.all(np.isfinite(a)):
                raise ValueError(f"{path}: array {name!r} must be finite float64")
        t.scaler = ChannelScaler(arrays["scaler_mean"], arrays["scaler_scale"])
        t.mean_ = arrays["pca_mean"]
        t.components_ = comp
        try:
            t.calibration = ErrorCalibration.from_json(cal, arrays["calibration_scale"])
            t.fit_seconds = float(doc.get("fit_seconds", 0.0))
        except KeyError as exc:
            raise ValueError(f"{where}: missing field 'calibration.{exc.args[0]}'") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{where}: invalid field 'calibration' ({exc})") from None
        return t


def _windows(z: np.ndarray, w: int) -> np.ndarray:
    """(T, C) -> (T - w + 1, w * C): each row a window, step-major."""
    view = np.lib.stride_tricks.sliding_window_view(z, w, axis=0)  # (n, C, w)
    return np.ascontiguousarray(view.transpose(0, 2, 1)).reshape(view.shape[0], -1)
