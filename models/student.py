"""The Student: channel scaler + MiniRocket features + an RLS head, in one safe file.

docs/method.md, steps 5 and 6. Offline, :meth:`Student.fit` learns from series,
per-step targets (the pseudo-labels) and per-step weights (gamma):

- the window *ending at step t* (samples ``t - L + 1 .. t``, only the past, as online)
  is labelled with the target at t;
- windows are taken every ``stride`` steps; when that would exceed ``max_windows`` in
  all, the stride grows uniformly until it does not (memory is bounded);
- aeon's MiniRocket is fitted on ``fit_windows`` of them drawn at random (seeded);
- features are our batch kernels' (:mod:`faultbed.models.minirocket`), then (with
  ``level_features``, the default) each channel's window mean and standard deviation
  of the scaled values, clipped to ``[-level_clip, level_clip]`` (MiniRocket's
  zero-sum kernels cannot see a level shift; :mod:`faultbed.models.features` defines the
  layout ``[PPV | means | stds | 1]``), followed by a constant 1: the **intercept is
  a constant feature**, penalised like the others (with thousands of windows of
  weight >= 1 the shrinkage of the intercept is negligible), so that the online RLS
  adapts the level too;
- weighted ridge: ``A = X^T G X + alpha I``, ``w = A^{-1} X^T G y``; the RLS head
  starts from that ``w`` and ``P = A^{-1}`` (the regularised inverse Gram matrix,
  so an RLS step with lam = 1 from here is exactly the ridge on one more window),
  ``sigma2`` = the mean squared training residual, prior ``p0 = 1 / alpha``;
- ``alpha`` is given, or (``alpha=None``, the default) chosen by the weighted error
  on the last 20 % (or ``holdout``) of every series among 1e-3 .. 1e2 times the mean
  diagonal of ``X^T G X`` (a scale-free grid), after which the final ridge uses
  every window; the file records the chosen value.

The file (:meth:`Student.save`) is one ``.npz`` read with ``allow_pickle=False``:
``format`` ("faultbed.student"), ``version``, ``config`` (JSON as uint8),
``scaler.mean``/``scaler.scale``, ``answer_scale``, the ``minirocket.*`` parameters
and the head's ``rls.w``, ``rls.P`` (full, symmetric) and ``rls.scalars``; loading
checks every key, dtype, shape and the version, and names the file when it refuses.
A file whose config has no ``level_features`` key (written before level features
existed) loads with them off, which is the layout it was fitted with.

Online, :meth:`Student.stream` turns one raw sample at a time into the head's feature
vector (scaled, NaN held at the last valid value, 0 before any), and
:meth:`Student.answer_to_target` maps an operator answer in [0, 1] onto the target
scale: linearly, 0 -> the median of the training targets (the nominal level: most
windows are nominal) and 1 -> their ``answer_quantile`` (0.99: a clear anomaly, as
the Teacher scored the injected ones); both stored in the file.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> x = rng.normal(size=(300, 2))
>>> y = np.convolve(x[:, 0] ** 2, np.ones(10) / 10, "same")
>>> cfg = StudentConfig(window=20, n_kernels=84, stride=2, channels=("a", "b"))
>>> s = Student.fit([x], [y], [np.ones(300)], cfg)
>>> s.n_features, s.stream().push(x[0]) is None  # 84 PPV + 2 means + 2 stds + 1
(89, True)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from faultbed.models.features import LEVEL_CLIP, FeatureLayout
from faultbed.models.minirocket import MiniRocketParams, fit_minirocket
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.rls import RLSHead
from faultbed.models.teacher.artifact import load_npz
from faultbed.models.windows import stack_windows, window_ends

from faultbed.checks import check_int, check_number
from faultbed.files import atomic_path

__all__ = ["FORMAT", "VERSION", "Student", "StudentConfig", "StudentStream"]

FORMAT = "faultbed.student"
VERSION = 1
_CHUNK = 4096  # rows of features turned into float64 at a time


@dataclass(frozen=True)
class StudentConfig:
    """Settings of a Student (stored in its file).

    Attributes
    ----------
    window : int
        Window length L (>= 9).
    n_kernels : int
        aeon's MiniRocket ``n_kernels`` (2,000 gives 1,932 features).
    lam : float
        RLS forgetting factor in (0, 1].
    alpha : float or None
        Ridge penalty (> 0); the prior variance of the head is ``1 / alpha``. None:
        chosen by weighted held-out error among 1e-3 .. 1e2 times the mean diagonal
        of the Gram matrix (the fitted Student's config records the choice).
    beta : float
        EWMA factor of the noise variance, in [0, 1).
    kappa : float or None
        RLS boundedness remedy (see :mod:`faultbed.models.rls`); None disables it.
    seed : int
        Seed of every random choice of the fit.
    stride : int
        Distance between training windows, before the ``max_windows`` cap.
    max_windows : int
        Most training windows in all.
    fit_windows : int
        Windows given to aeon's MiniRocket fit (it draws one per kernel/dilation).
    answer_quantile : float
        Target quantile an answer of 1 maps to.
    channels : tuple of str
        Channel names, in column order.
    level_features : bool
        Append each channel's window mean and std (scaled) to the features
        (:mod:`faultbed.models.features`); files without this key load with it False.
    level_clip : float
        Level features are clipped to ``[-level_clip, level_clip]`` (> 0).
    """

    window: int = 100
    n_kernels: int = 2000
    lam: float = 0.99
    alpha: float | None = None
    beta: float = 0.99
    kappa: float | None = 10.0
    seed: int = 0
    stride: int = 5
    max_windows: int = 30_000
    fit_windows: int = 1024
    answer_quantile: float = 0.99
    channels: tuple[str, ...] = field(default=())
    level_features: bool = True
    level_clip: float = LEVEL_CLIP

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(self.channels))
        check_int("StudentConfig.window", self.window, 9)
        check_int("StudentConfig.n_kernels", self.n_kernels, 1)
        check_int("StudentConfig.seed", self.seed, 0)
        check_int("StudentConfig.stride", self.stride, 1)
        check_int("StudentConfig.max_windows", self.max_windows, 1)
        check_int("StudentConfig.fit_windows", self.fit_windows, 1)
        check_number("StudentConfig.lam", self.lam, 0.0, 1.0, low_open=True)
        check_number("StudentConfig.beta", self.beta, 0.0, 1.0, high_open=True)
        check_number("StudentConfig.answer_quantile", self.answer_quantile, 0.5, 1.0)
        if self.alpha is not None and not (
            isinstance(self.alpha, int | float) and math.isfinite(self.alpha) and self.alpha > 0
        ):
            raise ValueError(f"StudentConfig.alpha: expected a number > 0, got {self.alpha!r}")
        if self.kappa is not None and not (
            isinstance(self.kappa, int | float) and math.isfinite(self.kappa) and self.kappa > 1
        ):
            raise ValueError(
                f"StudentConfig.kappa: expected a number > 1 or None, got {self.kappa!r}"
            )
        if not isinstance(self.level_features, bool):
            raise ValueError(
                f"StudentConfig.level_features: expected true or false, got {self.level_features!r}"
            )
        check_number(
            "StudentConfig.level_clip",
            self.level_clip,
            0.0,
            math.inf,
            low_open=True,
            high_open=True,
        )
        if not all(isinstance(c, str) and c for c in self.channels):
            raise ValueError("StudentConfig.channels: expected non-empty channel names")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError("StudentConfig.channels: duplicate channel names")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = dataclasses.asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StudentConfig:
        """Build from :meth:`to_dict` output; unknown keys are refused."""
        if not isinstance(d, dict):
            raise ValueError("StudentConfig: expected a JSON object")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"StudentConfig: unknown key {unknown[0]!r}")
        return cls(**d)


class StudentStream:
    """One raw sample in, the head's feature vector of the newest window out.

    The sample is scaled with the Student's scaler; a non-finite value holds the
    channel's last valid scaled value (0, the training mean, before any), exactly
    as :meth:`faultbed.models.preprocess.ChannelScaler.transform` fills a whole series (one
    compiled call does scaling, filling, the MiniRocket step and the level block).
    The vector follows :attr:`Student.layout` (MiniRocket features, level block,
    constant 1), float64 holding the float32 values of
    :meth:`Student.stream_features`; it is reused by the next call (copy it to keep
    it).
    """

    def __init__(self, student: Student):
        self._mr = student.minirocket.stream_with(
            student.scaler.mean, student.scaler.scale, layout=student.layout
        )

    @property
    def n_seen(self) -> int:
        """Samples pushed so far."""
        return self._mr.n_seen

    def push(self, sample: np.ndarray) -> np.ndarray | None:
        """Add one (C,) raw sample; the (F + 1,) feature vector, or None in the warm-up."""
        return self._mr.push(sample)


class Student:
    """A fitted Student. Build with :meth:`fit` or :meth:`load`.

    Attributes
    ----------
    config : StudentConfig
    scaler : ChannelScaler
    minirocket : MiniRocketParams
    head : RLSHead
        Over ``layout.n_features`` inputs (MiniRocket, level block, constant 1).
    answer_scale : (2,) float64
        Targets an answer of 0 and of 1 map to.
    fit_info : dict
        What the fit measured (strides, counts, held-out correlations); not saved.
    """

    def __init__(
        self,
        config: StudentConfig,
        scaler: ChannelScaler,
        minirocket: MiniRocketParams,
        head: RLSHead,
        answer_scale: np.ndarray,
        fit_info: dict[str, Any] | None = None,
    ):
        self.config = config
        self.scaler = scaler
        self.minirocket = minirocket
        self.head = head
        self.answer_scale = np.asarray(answer_scale, dtype=np.float64)
        self.fit_info = dict(fit_info or {})
        self.layout = FeatureLayout(
            minirocket.n_features, minirocket.n_channels, config.level_features, config.level_clip
        )
        if head.k != self.layout.n_features:
            raise ValueError(
                f"head has {head.k} inputs, expected {self.layout.n_features} "
                f"(MiniRocket features{' + level block' if config.level_features else ''}"
                " + constant)"
            )

    # ------------------------------------------------------------------ basics
    @property
    def channels(self) -> tuple[str, ...]:
        """Channel names, in the order samples must come."""
        return self.config.channels

    @property
    def n_features(self) -> int:
        """Length of the head's feature vector (see :attr:`layout`)."""
        return self.layout.n_features

    def stream(self) -> StudentStream:
        """A new streaming feature extractor (its own state; the head is shared)."""
        return StudentStream(self)

    def answer_to_target(self, v: float) -> float:
        """Target for an operator answer ``v`` in [0, 1] (0 nominal, 1 fault).

        Examples
        --------
        >>> import numpy as np
        >>> s = Student.__new__(Student)
        >>> s.answer_scale = np.array([-0.5, 2.5])
        >>> s.answer_to_target(0.0), s.answer_to_target(0.5), s.answer_to_target(1.0)
        (-0.5, 1.0, 2.5)
        """
        v = float(v)
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"answer must be in [0, 1], got {v}")
        lo, hi = self.answer_scale
        return float(lo + v * (hi - lo))

    def stream_features(self, x: np.ndarray, start: int = 0, stop: int | None = None) -> np.ndarray:
        """The stream's feature vectors for steps ``start .. stop - 1`` of a raw series.

        Row j is what :meth:`stream` would return after pushing ``x[: start + j + 1]``
        (the same bits), NaN in the warm-up steps (before L samples). float32; cut a
        long series into ``start``/``stop`` chunks to bound memory (each chunk costs
        one extra window).
        """
        a = np.asarray(x, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != len(self.channels):
            raise ValueError(f"expected a series of shape (T, {len(self.channels)}), got {a.shape}")
        T = a.shape[0]
        stop = T if stop is None else min(int(stop), T)
        start = int(start)
        if not 0 <= start <= stop:
            raise ValueError(f"bad step range {start}..{stop} for a series of {T} steps")
        L = self.config.window
        out = np.full((stop - start, self.n_features), np.nan, dtype=np.float32)
        first = max(start, L - 1)
        if first < stop:
            # The fill rule looks at the whole past: fill on the full prefix.
            z = self.scaler.transform(a[:stop])[first - L + 1 :]
            out[first - start :, :-1] = self.layout.series(self.minirocket, z)
            out[first - start :, -1] = 1.0
        return out

    def score_features(self, X: np.ndarray) -> np.ndarray:
        """Scores ``X w`` of (n, n_features) feature vectors with the current head."""
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"expected features of shape (n, {self.n_features}), got {X.shape}")
        return self.head.predict_many(X)

    def score(self, x: np.ndarray) -> np.ndarray:
        """Static scores of every step of a raw series (NaN in the warm-up)."""
        T = np.asarray(x).shape[0]
        out = np.full(T, np.nan)
        for s in range(0, T, 2 * _CHUNK):
            f = self.stream_features(x, s, s + 2 * _CHUNK)
            ok = np.isfinite(f[:, 0])
            out[s : s + f.shape[0]][ok] = self.head.predict_many(f[ok])
        return out

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        series: Sequence[np.ndarray],
        targets: Sequence[np.ndarray],
        weights: Sequence[np.ndarray],
        config: StudentConfig | None = None,
        *,
        seed: int | None = None,
        holdout: float = 0.0,
        progress: bool = False,
    ) -> Student:
        """Fit on raw (T, C) series with per-step targets and weights (module notes).

        Parameters
        ----------
        series, targets, weights : sequences of arrays
            (T_i, C) raw series (NaN allowed), (T_i,) finite targets, (T_i,) weights > 0.
        config : StudentConfig, optional
            Defaults to ``StudentConfig()``; empty ``channels`` become ``x0, x1, ...``.
        seed : int, optional
            Overrides ``config.seed``.
        holdout : float
            Fraction in [0, 0.5] of the end of every series to evaluate on first: the
            ridge is fitted on the rest (choosing alpha when ``config.alpha`` is None),
            ``fit_info`` gets its held-out Pearson and Spearman correlations, then the
            final ridge uses every window.
        progress : bool
            Show a progress bar on stderr.
        """
        t0 = time.perf_counter()
        cfg = config if config is not None else StudentConfig()
        if seed is not None:
            cfg = dataclasses.replace(cfg, seed=int(seed))
        xs, ys, gs = _check_training(series, targets, weights, cfg)
        C = xs[0].shape[1]
        if not cfg.channels:
            cfg = dataclasses.replace(cfg, channels=tuple(f"x{i}" for i in range(C)))
        if not 0.0 <= holdout <= 0.5:
            raise ValueError(f"holdout must be in [0, 0.5], got {holdout}")
        L = cfg.window
        scaler = ChannelScaler().fit(xs)
        zs = [np.ascontiguousarray(scaler.transform(x), dtype=np.float32) for x in xs]
        total = sum(x.shape[0] - L + 1 for x in xs)
        stride = max(cfg.stride, math.ceil(total / cfg.max_windows))
        ends = [window_ends(x.shape[0], L, stride) for x in xs]

        seq_fit, seq_pick = np.random.SeedSequence(cfg.seed).spawn(2)
        rng = np.random.default_rng(seq_pick)
        # aeon draws one window per (kernel, dilation) for its biases: a sample suffices.
        owner = np.concatenate([np.full(e.size, i) for i, e in enumerate(ends)])
        flat = np.concatenate(ends)
        pick = np.sort(rng.choice(flat.size, size=min(cfg.fit_windows, flat.size), replace=False))
        fit_w = np.concatenate(
            [stack_windows(zs[owner[j]], flat[j : j + 1], L) for j in pick.tolist()]
        )
        mr = fit_minirocket(fit_w, cfg.n_kernels, seed=int(seq_fit.generate_state(1)[0] >> 1))
        del fit_w

        feats: list[np.ndarray] = []
        it = range(len(zs))
        if progress:
            from tqdm.autonotebook import tqdm

            it = tqdm(it, desc="Student features", leave=False)
        layout = FeatureLayout(mr.n_features, C, cfg.level_features, cfg.level_clip)
        for i in it:
            feats.append(layout.series(mr, zs[i], stride))
        t_feat = time.perf_counter()

        # Masks: training part and held-out part (no window shares a sample with both).
        # Alpha is chosen on a held-out split even when none is asked for.
        h = holdout if holdout > 0 else (0.2 if cfg.alpha is None else 0.0)
        train_m, held_m = [], []
        for x, es in zip(xs, ends, strict=True):
            split = math.floor(x.shape[0] * (1.0 - h)) if h > 0 else x.shape[0]
            train_m.append(es < split)
            held_m.append(es >= split + L - 1)
        k = layout.n_features
        info: dict[str, Any] = {"stride": stride, "n_windows": int(sum(e.size for e in ends))}
        A, b = _gram(feats, ys, gs, ends, train_m, k)
        if h > 0:
            tgt_h = np.concatenate([y[e[m]] for y, e, m in zip(ys, ends, held_m, strict=True)])
            g_h = np.concatenate([g[e[m]] for g, e, m in zip(gs, ends, held_m, strict=True)])
            if tgt_h.size == 0:
                raise ValueError(
                    "Student.fit: the held-out part holds no window (series too short)"
                )
            alphas = _alpha_grid(A) if cfg.alpha is None else [cfg.alpha]
            best = None
            for a in alphas:
                w_tr, _ = _ridge(A, b, a, want_inverse=False)
                pred = np.concatenate(
                    [_predict(f[m], w_tr) for f, m in zip(feats, held_m, strict=True)]
                )
                mse = float(np.sum(g_h * (tgt_h - pred) ** 2) / np.sum(g_h))
                info.setdefault("alpha_search", []).append((float(a), mse))
                if best is None or mse < best[1]:
                    best = (float(a), mse, pred)
            alpha, _, pred = best
            if holdout > 0:
                info.update(
                    n_train=int(sum(m.sum() for m in train_m)),
                    n_heldout=int(tgt_h.size),
                    heldout_pearson=_pearson(pred, tgt_h),
                    heldout_spearman=_spearman(pred, tgt_h),
                )
            cfg = dataclasses.replace(cfg, alpha=alpha)
        rest = [~m for m in train_m]
        if any(m.any() for m in rest):
            A2, b2 = _gram(feats, ys, gs, ends, rest, k)
            A += A2
            b += b2
        w, P = _ridge(A, b, cfg.alpha, want_inverse=True)
        pred = np.concatenate([_predict(f, w) for f in feats])
        tgt = np.concatenate([y[e] for y, e in zip(ys, ends, strict=True)])
        sigma2 = float(np.mean((tgt - pred) ** 2))
        info.update(
            alpha=cfg.alpha,
            train_pearson=_pearson(pred, tgt),
            seconds_features=t_feat - t0,
            seconds=time.perf_counter() - t0,
        )
        lo = float(np.median(tgt))
        hi = float(np.quantile(tgt, cfg.answer_quantile))
        if not hi - lo > 1e-9:
            hi = lo + 1.0  # targets without spread: keep the map monotone
        head = RLSHead(w, P, cfg.lam, sigma2, cfg.beta, p0=1.0 / cfg.alpha, kappa=cfg.kappa)
        return cls(cfg, scaler, mr, head, np.array([lo, hi]), info)

    fit_arrays = fit  # the name some callers use

    # ------------------------------------------------------------------ files
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the file (see :meth:`save`)."""
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FORMAT),
            "version": np.array(VERSION, dtype=np.int64),
            "config": np.frombuffer(json.dumps(self.config.to_dict()).encode(), dtype=np.uint8),
            "scaler.mean": np.asarray(self.scaler.mean, dtype=np.float64),
            "scaler.scale": np.asarray(self.scaler.scale, dtype=np.float64),
            "answer_scale": self.answer_scale.copy(),
        }
        arrays.update(self.minirocket.to_arrays("minirocket."))
        arrays.update(self.head.to_arrays("rls."))
        return arrays

    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` (no pickle); atomic: a failed write leaves no file."""
        path = Path(path)
        with atomic_path(path, what="the Student") as tmp, open(tmp, "wb") as f:
            np.savez(f, **self.to_arrays())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Student:
        """Read a file written by :meth:`save`; refuse anything else with ValueError."""
        path = Path(path)
        if not path.is_file():
            raise OSError(f"{path}: no such Student file")
        try:
            arrays = load_npz(path)
        except ValueError as exc:
            raise ValueError(f"{exc} (not a readable Student file)") from None
        try:
            return cls.from_arrays(arrays, take=True)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, take: bool = False) -> Student:
        """Build from :meth:`to_arrays` output, checking keys, dtypes, shapes, version.

        ``take=True``: the arrays are the Student's from now on (no copy of P).
        """
        fmt = arrays.get("format")
        if fmt is None or fmt.shape != () or fmt.dtype.kind != "U" or str(fmt) != FORMAT:
            raise ValueError("not a faultbed Student file (no 'format' marker)")
        ver = arrays.get("version")
        if ver is None or ver.dtype != np.int64 or ver.shape != () or int(ver) != VERSION:
            raise ValueError(f"unsupported Student file version {ver!r}, expected {VERSION}")
        params = MiniRocketParams.from_arrays(arrays, "minirocket.")
        expected = set(params.to_arrays("minirocket.")) | {
            "format",
            "version",
            "config",
            "scaler.mean",
            "scaler.scale",
            "answer_scale",
            "rls.w",
            "rls.P",
            "rls.scalars",
        }
        if set(arrays) != expected:
            extra, missing = sorted(set(arrays) - expected), sorted(expected - set(arrays))
            raise ValueError(f"unexpected arrays {extra} / missing arrays {missing}")
        raw = arrays["config"]
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError("array 'config' must be 1-D uint8 (JSON text)")
        try:
            d = json.loads(raw.tobytes().decode())
            if isinstance(d, dict):
                d.setdefault("level_features", False)  # files from before level features
            cfg = StudentConfig.from_dict(d)
        except (UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"config is not valid: {exc}") from None
        C = len(cfg.channels)
        if cfg.window != params.window or C != params.n_channels:
            raise ValueError("config and MiniRocket parameters disagree on window or channels")
        for name in ("scaler.mean", "scaler.scale"):
            a = arrays[name]
            if a.dtype != np.float64 or a.shape != (C,) or not np.all(np.isfinite(a)):
                raise ValueError(f"array {name!r} must be ({C},) finite float64")
        if np.any(arrays["scaler.scale"] <= 0):
            raise ValueError("array 'scaler.scale' must be > 0")
        ans = arrays["answer_scale"]
        if ans.dtype != np.float64 or ans.shape != (2,) or not np.all(np.isfinite(ans)):
            raise ValueError("array 'answer_scale' must be (2,) finite float64")
        head = RLSHead.from_arrays(arrays, "rls.", take=take)
        scaler = ChannelScaler(arrays["scaler.mean"], arrays["scaler.scale"])
        return cls(cfg, scaler, params, head, ans)


# ----------------------------------------------------------------------------- helpers
def _check_training(
    series: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    weights: Sequence[np.ndarray],
    cfg: StudentConfig,
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    if len(series) == 0:
        raise ValueError("Student.fit: no training series")
    if not len(series) == len(targets) == len(weights):
        raise ValueError(
            f"Student.fit: {len(series)} series, {len(targets)} targets, {len(weights)} weights"
        )
    xs, ys, gs = [], [], []
    C = None
    for i, (x, y, g) in enumerate(zip(series, targets, weights, strict=True)):
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2:
            raise ValueError(f"series {i}: expected a (T, C) array, got shape {x.shape}")
        C = x.shape[1] if C is None else C
        if x.shape[1] != C:
            raise ValueError(f"series {i}: {x.shape[1]} channels, series 0 has {C}")
        if cfg.channels and len(cfg.channels) != C:
            raise ValueError(f"series {i}: {C} channels, config names {len(cfg.channels)}")
        if x.shape[0] < cfg.window:
            raise ValueError(
                f"series {i}: {x.shape[0]} steps, shorter than the window {cfg.window}"
            )
        y = np.asarray(y, dtype=np.float64)
        g = np.asarray(g, dtype=np.float64)
        if y.shape != (x.shape[0],) or g.shape != (x.shape[0],):
            raise ValueError(f"series {i}: targets and weights must have shape ({x.shape[0]},)")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"series {i}: targets contain non-finite values")
        if not (np.all(np.isfinite(g)) and np.all(g > 0)):
            raise ValueError(f"series {i}: weights must be finite and > 0")
        xs.append(x)
        ys.append(y)
        gs.append(g)
    return xs, ys, gs


def _with_constant(f32: np.ndarray) -> np.ndarray:
    X = np.empty((f32.shape[0], f32.shape[1] + 1))
    X[:, :-1] = f32
    X[:, -1] = 1.0
    return X


def _gram(feats, ys, gs, ends, masks, k) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Gram ``X^T G X`` and ``X^T G y`` over the masked windows, in chunks."""
    A = np.zeros((k, k))
    b = np.zeros(k)
    for f, y, g, e, m in zip(feats, ys, gs, ends, masks, strict=True):
        idx = np.flatnonzero(m)
        for s in range(0, idx.size, _CHUNK):
            j = idx[s : s + _CHUNK]
            X = _with_constant(f[j])
            Xg = X * g[e[j]][:, None]
            A += Xg.T @ X
            b += Xg.T @ y[e[j]]
    return A, b


def _alpha_grid(A: np.ndarray) -> list[float]:
    """Ridge penalties to try: 1e-3 .. 1e2 times the mean diagonal of the Gram matrix."""
    scale = float(np.trace(A)) / A.shape[0]
    return [scale * 10.0**e for e in range(-3, 3)]


def _ridge(A: np.ndarray, b: np.ndarray, alpha: float, want_inverse: bool):
    """Solve ``(A + alpha I) w = b``; with ``want_inverse`` also ``(A + alpha I)^{-1}``."""
    M = A + alpha * np.eye(A.shape[0])
    M = 0.5 * (M + M.T)
    try:
        cho = scipy.linalg.cho_factor(M, lower=False, check_finite=True)
    except np.linalg.LinAlgError:
        raise ValueError("ridge system is not positive definite (increase alpha)") from None
    w = scipy.linalg.cho_solve(cho, b)
    if not want_inverse:
        return w, None
    P = scipy.linalg.cho_solve(cho, np.eye(A.shape[0]))
    return w, 0.5 * (P + P.T)


def _predict(f32: np.ndarray, w: np.ndarray) -> np.ndarray:
    if f32.shape[0] == 0:
        return np.zeros(0)
    return np.concatenate(
        [_with_constant(f32[s : s + _CHUNK]) @ w for s in range(0, f32.shape[0], _CHUNK)]
    )


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)
