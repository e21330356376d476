"""The streaming MiniRocket transform: one sample in, the newest window's features out."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from faultbed.models.minirocket.kernels import K, stream_push

if TYPE_CHECKING:  # annotations only: parameters.py imports this module
    from faultbed.models.minirocket.parameters import MiniRocketParams

__all__ = ["LevelLayout", "MiniRocketStream"]


class LevelLayout(Protocol):
    """Where the stream writes its blocks when given a layout.

    :class:`faultbed.models.features.FeatureLayout` is the one in use; the stream
    reads only these attributes (so this package never imports the Student's
    feature module, which imports it).
    """

    n_rocket: int
    n_channels: int
    levels: bool
    clip: float

    @property
    def level_start(self) -> int:
        """Index of the first level feature."""
        ...

    @property
    def constant_index(self) -> int:
        """Index of the constant 1."""
        ...

    @property
    def n_features(self) -> int:
        """Length of the whole vector."""
        ...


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
    >>> from faultbed.models.minirocket import fit_minirocket, stack_windows, transform_series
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
        layout: LevelLayout | None = None,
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
        self._y = np.zeros((n_comb // K, L, K))
        self._v = np.zeros((n_comb // K, L, K))
        self._counts = np.zeros(params.n_features, dtype=np.int64)
        self._buf = np.zeros(31 * K)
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
        # stream_push's arguments after the sample, gathered once: the arrays are updated in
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
        state = stream_push(x, *self._args)
        if state < 0:
            raise ValueError("sample contains non-finite values (scale and fill it first)")
        return self._out if state else None
