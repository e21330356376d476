"""Augmentation by injection: copies of a recording with synthetic anomalies.

docs/method.md, step 2. Each copy of a nominal (T, C) recording receives
non-overlapping segments, each of one of four kinds, on a few randomly chosen channels:

``spike``
    a short burst (1 to ``spike_max_length`` steps) offset by +/- 3 to 6 robust
    scales of the channel;
``cutoff``
    the signal drops to a constant for the segment: the channel's robust low end
    (median - 3 robust scales) minus a further 0 to 3 robust scales;
``drift``
    a linear ramp from 0 to +/- 2 to 5 robust scales across the segment;
``noise``
    added Gaussian noise with a standard deviation of 1 to 3 robust scales.

The *robust scale* of a channel is its 5-95 % inter-quantile range over the finite
samples divided by 3.29 (the standard deviation for normal data), falling back to
1.4826 x the median absolute deviation, its standard deviation, then 1 for a constant
channel, so a magnitude means the same on a battery voltage and on a yaw rate. Not the
MAD first: robot channels sit on plateaus (cruise speed, commanded speed), where the
MAD is the sensor noise and anomalies of a few MADs would be invisible next to the
channel's normal range.

Defaults, for 50 Hz recordings: segments cover about ``anomaly_fraction = 0.1`` of
the steps; non-spike segments last ``min_length = 25`` to ``max_length = 250`` steps
(0.5 to 5 s); each touches 1 to ``max_channels = 3`` channels; segments are at least
``gap = 50`` steps apart, so each step belongs to at most one segment. A sample that
is NaN (no value) stays NaN, so the missing-value pattern of the copy is the
original's. Everything outside the segments is bit-identical to the input.

Randomness: copy i draws from the i-th child of ``numpy.random.SeedSequence(seed)``,
so the first copies do not depend on ``n_aug``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

KINDS: tuple[str, ...] = ("spike", "cutoff", "drift", "noise")


@dataclass(frozen=True)
class Segment:
    """One injected anomaly: ``kind`` on ``channels`` (column indices) over
    steps ``start`` (inclusive) to ``end`` (exclusive)."""

    kind: str
    start: int
    end: int
    channels: tuple[int, ...]


@dataclass(frozen=True)
class Augmented:
    """An augmented copy: the modified (T, C) ``data`` and its injected ``segments``."""

    data: np.ndarray
    segments: tuple[Segment, ...]

    def label(self) -> np.ndarray:
        """(T,) int8, 1 inside any injected segment."""
        return segments_label(self.segments, self.data.shape[0])


def segments_label(segments: Sequence[Segment], n_steps: int) -> np.ndarray:
    """(n_steps,) int8 mask, 1 where any segment is.

    Examples
    --------
    >>> segments_label([Segment("spike", 1, 3, (0,))], 5).tolist()
    [0, 1, 1, 0, 0]
    """
    label = np.zeros(n_steps, dtype=np.int8)
    for s in segments:
        label[s.start : s.end] = 1
    return label


def robust_scale(x: np.ndarray) -> np.ndarray:
    """Per-channel robust scale of a (T, C) array (see the module docstring).

    Examples
    --------
    >>> robust_scale(np.array([[0.0, 5.0], [1.0, 5.0], [2.0, 5.0]])).round(4).tolist()
    [0.5471, 1.0]
    """
    x = np.asarray(x, dtype=np.float64)
    # An all-NaN channel warns; it gets the fallback scale below.
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        q05, q95 = np.nanquantile(x, [0.05, 0.95], axis=0)
        med = np.nanmedian(x, axis=0)
        mad = 1.4826 * np.nanmedian(np.abs(x - med), axis=0)
        std = np.nanstd(x, axis=0)
    tiny = 1e-9
    scale = (q95 - q05) / 3.29
    for fallback in (mad, std):
        scale = np.where(np.isfinite(scale) & (scale > tiny), scale, fallback)
    return np.where(np.isfinite(scale) & (scale > tiny), scale, 1.0)


def augment(
    x: np.ndarray,
    n_aug: int,
    seed: int,
    *,
    kinds: Sequence[str] = KINDS,
    anomaly_fraction: float = 0.1,
    min_length: int = 25,
    max_length: int = 250,
    spike_max_length: int = 5,
    max_channels: int = 3,
    gap: int = 50,
) -> list[Augmented]:
    """Make ``n_aug`` copies of ``x`` with injected anomalies.

    Parameters
    ----------
    x : (T, C) array
        A nominal recording (float; NaN allowed where a channel has no value).
    n_aug : int
        Number of copies.
    seed : int
        Seed; same seed, same copies to the byte.
    kinds : sequence of str
        Anomaly kinds to draw from, uniformly (subset of :data:`KINDS`).
    anomaly_fraction : float
        Target fraction of steps inside segments, in (0, 0.5].
    min_length, max_length : int
        Length range of non-spike segments, in steps.
    spike_max_length : int
        Spikes last 1 to this many steps.
    max_channels : int
        Each segment touches 1 to this many channels (capped at C).
    gap : int
        Minimum number of untouched steps between two segments.

    Returns
    -------
    list of Augmented

    Examples
    --------
    >>> x = np.random.default_rng(0).normal(size=(1000, 4))
    >>> out = augment(x, 2, seed=1)
    >>> len(out), out[0].data.shape, out[0].segments[0].kind in KINDS
    (2, (1000, 4), True)
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"augment: expected a (T, C) array, got shape {x.shape}")
    n_steps, n_channels = x.shape
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise ValueError(f"augment: unknown anomaly kind(s) {bad}; choose from {KINDS}")
    if n_aug < 0:
        raise ValueError(f"augment: n_aug must be >= 0, got {n_aug}")
    if not 0.0 < anomaly_fraction <= 0.5:
        raise ValueError(f"augment: anomaly_fraction must be in (0, 0.5], got {anomaly_fraction}")
    if not 1 <= min_length <= max_length:
        raise ValueError(
            f"augment: need 1 <= min_length <= max_length, got {min_length}, {max_length}"
        )
    if n_steps < 2 * min_length or n_channels == 0:
        raise ValueError(
            f"augment: series of shape {x.shape} is too short for segments of {min_length} steps"
        )
    scale = robust_scale(x)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nan_to_num(np.nanmedian(x, axis=0))
    children = np.random.SeedSequence(seed).spawn(n_aug)
    out = []
    for child in children:
        rng = np.random.default_rng(child)
        segments = _draw_segments(
            rng,
            n_steps,
            n_channels,
            tuple(kinds),
            anomaly_fraction,
            min_length,
            max_length,
            spike_max_length,
            max_channels,
            gap,
        )
        data = x.copy()
        for seg in segments:
            _inject(data, seg, rng, scale, median)
        out.append(Augmented(data=data, segments=tuple(segments)))
    return out


def _draw_segments(
    rng: np.random.Generator,
    n_steps: int,
    n_channels: int,
    kinds: tuple[str, ...],
    fraction: float,
    min_length: int,
    max_length: int,
    spike_max_length: int,
    max_channels: int,
    gap: int,
) -> list[Segment]:
    target = fraction * n_steps
    covered = 0
    taken: list[tuple[int, int]] = []
    segments = []
    # Rejection sampling of positions; bounded so a crowded series cannot loop forever.
    for _ in range(200):
        if covered >= target:
            break
        kind = kinds[rng.integers(len(kinds))]
        if kind == "spike":
            length = int(rng.integers(1, spike_max_length + 1))
        else:
            length = int(rng.integers(min_length, min(max_length, n_steps // 2) + 1))
        start = int(rng.integers(0, n_steps - length + 1))
        end = start + length
        if any(start < e + gap and end + gap > s for s, e in taken):
            continue
        k = int(rng.integers(1, min(max_channels, n_channels) + 1))
        channels = tuple(sorted(int(c) for c in rng.choice(n_channels, size=k, replace=False)))
        taken.append((start, end))
        segments.append(Segment(kind, start, end, channels))
        # A spike counts for more than its length so that spikes do not crowd out the rest.
        covered += max(length, min_length) if kind == "spike" else length
    segments.sort(key=lambda s: s.start)
    return segments


def _inject(
    data: np.ndarray,
    seg: Segment,
    rng: np.random.Generator,
    scale: np.ndarray,
    median: np.ndarray,
) -> None:
    cols = list(seg.channels)
    block = data[seg.start : seg.end, cols]
    n = seg.end - seg.start
    s = scale[cols]
    if seg.kind == "spike":
        sign = rng.choice([-1.0, 1.0], size=len(cols))
        new = block + sign * rng.uniform(3.0, 6.0, size=len(cols)) * s
    elif seg.kind == "cutoff":
        level = median[cols] - (3.0 + rng.uniform(0.0, 3.0, size=len(cols))) * s
        new = np.broadcast_to(level, block.shape).copy()
    elif seg.kind == "drift":
        sign = rng.choice([-1.0, 1.0], size=len(cols))
        peak = sign * rng.uniform(2.0, 5.0, size=len(cols)) * s
        ramp = np.linspace(0.0, 1.0, n + 1)[1:, None]
        new = block + ramp * peak
    else:  # noise
        sd = rng.uniform(1.0, 3.0, size=len(cols)) * s
        new = block + rng.normal(size=block.shape) * sd
    # A missing sample stays missing.
    data[seg.start : seg.end, cols] = np.where(np.isnan(block), np.nan, new)
