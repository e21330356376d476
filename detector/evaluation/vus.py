"""VUS-PR, the paper's metric, computed exactly as TSB-AD 1.5 does, but fast.

TSB-AD 1.5 reports as ``VUS-PR`` the last element of
``generate_curve(label, score, window, version='opt', thre=250)``: the range-based
average precision of Paparrizos et al. (2022), averaged over the buffer widths
``w = 0, 1, ..., window``. Its loop costs O(window x thre x n); here each width costs
O(n_near + thre + n_segments) after one O(n log n) pass, where ``n_near`` is the
number of nominal samples within ``window // 2`` of an anomaly. The value is the same
to rounding (tested against TSB-AD to 1e-9 on random inputs).

How the reference computes it, and why the shortcut is exact
-----------------------------------------------------------
With thresholds ``thr_j = sorted(score, descending)[linspace(0, n-1, thre)]`` and
``pred_j = score >= thr_j`` (nested sets, so each sample has a first threshold index
``j*``), and for a width ``w`` (``h = w // 2``):

- the soft label of a nominal sample at distance ``d <= h`` after an anomaly's end or
  before its start is ``sqrt(1 - d / w)`` (always >= sqrt(1/2)); two or more such
  contributions add to more than 1 and are clipped to exactly 1;
- ``E_j`` = sum of the soft labels of predicted nominal samples,
  ``TP_j = (#predicted anomalous samples) + E_j``, ``N_labels = P + E_j``,
  ``recall = min(TP / ((P + N_labels) / 2), 1)``;
- ``existence_j`` = number of buffered, merged anomaly ranges with a predicted sample;
  ``TPR_j = recall * existence_j / n_ranges`` and ``precision_j = TP_j / N_pred_j``;
- ``AP_w = sum_j (TPR_j - TPR_{j-1}) precision_j`` and VUS-PR is the mean of ``AP_w``.

All of these are cumulative sums over ``j*``, which is what makes it fast.

Edge cases (TSB-AD itself crashes or returns NaN on some of them)
-----------------------------------------------------------------
- empty input, length mismatch, labels not 0/1, non-finite score: ``ValueError``;
- no anomaly, or every sample anomalous (TSB-AD raises ``IndexError`` on both: its
  segment finder sees no segment): VUS-PR is undefined, ``ValueError`` by default, or
  NaN with ``undefined="nan"``;
- a constant score is valid: every threshold predicts everything, and VUS-PR is
  close to the (buffered) anomaly ratio, as the paper's constant-score reference
  expects;
- the window is chosen, unless given, as TSB-AD's ``find_length_rank(x, rank=1)`` does
  on the first channel of the data (:func:`find_window`); a first channel with NaN
  gives TSB-AD's fallback of 125, as there.

TSB-AD is never imported here at run time; :func:`vus_pr_reference` calls it only
when it is installed (a test dependency), for tests and benchmarks.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = [
    "cumulative_vus_pr",
    "find_window",
    "vus_pr",
    "vus_pr_reference",
]

DEFAULT_THRESHOLDS = 250
# find_length_rank's constants: ACF up to lag 400 on the first 20,000 samples, lags
# below 3 skipped, periods outside [3, 300] replaced by 125.
_ACF_LAGS = 400
_ACF_MAX_SAMPLES = 20_000
_ACF_BASE = 3
_FALLBACK_WINDOW = 125
# Soft-label matrix elements computed at once (widths x nearby samples): ~10 MB of
# temporaries (1 << 21 cost ~80 MB at 1.8M steps; each width's row is computed alone, so
# the chunk size does not change a bit of the result).
_CHUNK_ELEMENTS = 1 << 18
# Samples per chunk of the per-sample passes, so that a 10-hour stream (1.8 million
# steps) costs about 13 bytes per step beyond its inputs, not a hundred (each pass
# holds a few int64 arrays of a chunk: ~4 MB at 1 << 16).
_CHUNK_SAMPLES = 1 << 16
# Up to this many samples the thresholds come from np.partition of a copy of the
# scores (2 MB at most); above it, from the radix selection, which needs no copy.
_PARTITION_MAX = 1 << 18


def vus_pr(
    label: np.ndarray,
    score: np.ndarray,
    window: int | None = None,
    *,
    data: np.ndarray | None = None,
    thre: int = DEFAULT_THRESHOLDS,
    undefined: Literal["raise", "nan"] = "raise",
) -> float:
    """VUS-PR of ``score`` against the binary ``label``, as TSB-AD 1.5 computes it.

    Parameters
    ----------
    label : (n,) array of 0/1 (bool, int or float)
        Ground truth, 1 where a fault is active.
    score : (n,) float array
        Anomaly score, higher = more anomalous; must be finite.
    window : int, optional
        TSB-AD's ``slidingWindow`` (the largest buffer width). When ``None``,
        ``data`` must be given and the window is :func:`find_window` of it.
    data : (n,) or (n, C) array, optional
        The recording's channels; only the first channel is used, and only when
        ``window`` is ``None``.
    thre : int
        Number of thresholds (TSB-AD's ``thre``, 250 in its ``get_metrics``).
    undefined : {"raise", "nan"}
        What to do when VUS-PR is undefined (no anomaly, or all anomaly).

    Returns
    -------
    float
        VUS-PR in [0, 1].

    Raises
    ------
    ValueError
        On empty input, a length mismatch, labels other than 0/1, a non-finite
        score, a negative window, or (by default) an undefined VUS-PR.

    Examples
    --------
    >>> import numpy as np
    >>> label = np.r_[np.zeros(40), np.ones(10), np.zeros(50)]
    >>> round(vus_pr(label, label.copy(), window=4), 6)
    1.0
    >>> round(vus_pr(label, np.zeros(100), window=0), 6)
    0.1
    """
    lab, sc = _check_inputs(label, score)
    if window is None:
        if data is None:
            raise ValueError("vus_pr: give a window or the data to choose it from")
        window = find_window(data)
    window = _check_window(window)
    if not isinstance(thre, (int, np.integer)) or thre < 1:
        raise ValueError(f"vus_pr: thre must be a positive integer, got {thre!r}")
    starts, ends = _segments(lab)
    if starts.size == 0:  # no anomaly, or (no edge either) only anomalies
        what = "only anomalies" if lab[0] == 1 else "no anomaly"
        if undefined == "nan":
            return float("nan")
        raise ValueError(f"vus_pr: label has {what}; VUS-PR is undefined")
    return _vus_pr_core(lab, sc, starts, ends, int(window), int(thre))


def cumulative_vus_pr(
    label: np.ndarray,
    score: np.ndarray,
    window: int,
    every: int = 500,
    *,
    thre: int = DEFAULT_THRESHOLDS,
) -> tuple[np.ndarray, np.ndarray]:
    """VUS-PR of every prefix ``[:every]``, ``[:2 every]``, ..., and of the whole series.

    The paper's replay protocol: the window is fixed (chosen once on the whole
    stream); a prefix where VUS-PR is undefined (no anomaly yet) gives NaN.

    Returns
    -------
    ends : (m,) int array
        Prefix lengths (the last is ``n``).
    values : (m,) float array
        VUS-PR of each prefix.

    Examples
    --------
    >>> import numpy as np
    >>> label = np.r_[np.zeros(600), np.ones(100), np.zeros(300)]
    >>> ends, v = cumulative_vus_pr(label, label.copy(), window=10, every=500)
    >>> ends.tolist(), np.isnan(v[0]), round(float(v[-1]), 6)
    ([500, 1000], np.True_, 1.0)
    """
    lab, sc = _check_inputs(label, score)
    window = _check_window(window)
    if not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"cumulative_vus_pr: every must be a positive integer, got {every!r}")
    ends = np.arange(every, lab.size + 1, every, dtype=np.int64)
    if ends.size == 0 or ends[-1] != lab.size:
        ends = np.append(ends, lab.size)
    values = np.array([vus_pr(lab[:e], sc[:e], window, thre=thre, undefined="nan") for e in ends])
    return ends, values


def find_window(data: np.ndarray) -> int:
    """TSB-AD's ``find_length_rank(first_channel, rank=1)``: the dominant period.

    The highest local maximum of the autocorrelation (lags 3..400, first 20,000
    samples, statsmodels' FFT estimator) gives the period; outside [3, 300], or with
    no local maximum (constant or NaN data), the window is 125.

    Parameters
    ----------
    data : (n,) or (n, C) array
        Only the first channel (column 0) is used.

    Examples
    --------
    >>> import numpy as np
    >>> find_window(np.sin(2 * np.pi * np.arange(2000) / 50.0))
    50
    >>> find_window(np.ones((300, 2)))
    125
    """
    x = np.asarray(data, dtype=np.float64)
    if x.ndim == 2 and x.shape[1] >= 1:
        x = x[:, 0]
    elif x.ndim != 1:
        raise ValueError(f"find_window: expected (n,) or (n, C) data, got shape {x.shape}")
    if x.size < 2:
        raise ValueError(f"find_window: need at least 2 samples, got {x.size}")
    x = x[: min(_ACF_MAX_SAMPLES, x.size)]
    with np.errstate(all="ignore"):
        auto_corr = _acf(x, _ACF_LAGS)[_ACF_BASE:]
    local_max = _strict_local_maxima(auto_corr)
    if local_max.size == 0:
        return _FALLBACK_WINDOW
    # Same sort as find_length_rank (numpy's default argsort, reversed), so ties
    # between equal peaks resolve the same way.
    best = local_max[np.argsort(auto_corr[local_max])[::-1][0]]
    if best < 3 or best > 300:
        return _FALLBACK_WINDOW
    return int(best + _ACF_BASE)


def vus_pr_reference(
    label: np.ndarray, score: np.ndarray, window: int, thre: int = DEFAULT_THRESHOLDS
) -> float:
    """VUS-PR from TSB-AD 1.5 itself (slow; for tests and benchmarks only).

    Raises
    ------
    ImportError
        When TSB-AD (or scikit-learn, which its module imports) is not installed.
    """
    from TSB_AD.evaluation.basic_metrics import generate_curve

    with np.errstate(all="ignore"):
        out = generate_curve(
            np.asarray(label).astype(int),
            np.asarray(score, dtype=np.float64),
            int(window),
            "opt",
            int(thre),
        )
    return float(out[-1])


# --------------------------------------------------------------------------- helpers


def _check_inputs(label: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lab = np.asarray(label)
    sc = np.asarray(score, dtype=np.float64)
    if lab.ndim != 1 or sc.ndim != 1:
        raise ValueError(
            f"vus_pr: label and score must be 1-D, got shapes {lab.shape} and {sc.shape}"
        )
    if lab.size != sc.size:
        raise ValueError(f"vus_pr: label has {lab.size} samples but score has {sc.size}")
    if lab.size == 0:
        raise ValueError("vus_pr: empty label and score")
    if lab.dtype == bool:
        lab = lab.astype(np.int8)
    elif not np.all((lab == 0) | (lab == 1)):
        raise ValueError("vus_pr: label must contain only 0 and 1")
    if not np.all(np.isfinite(sc)):
        bad = int(np.flatnonzero(~np.isfinite(sc))[0])
        raise ValueError(f"vus_pr: score is not finite (first at index {bad})")
    return lab.astype(np.int8), sc


def _check_window(window: int) -> int:
    if isinstance(window, (bool, np.bool_)) or not isinstance(window, (int, np.integer)):
        raise ValueError(f"vus_pr: window must be an integer, got {window!r}")
    if window < 0:
        raise ValueError(f"vus_pr: window must be >= 0, got {window}")
    return int(window)


def _segments(lab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive (start, end) of each run of ones, as TSB-AD's range_convers_new.

    Like TSB-AD, a label that is 1 everywhere has no segment (no 0 -> 1 or 1 -> 0 edge).
    """
    d = np.diff(lab.astype(np.int8, copy=False))  # 0/1 labels: -1, 0 or 1 (1 byte a sample)
    starts = np.flatnonzero(d == 1) + 1
    ends = np.flatnonzero(d == -1)
    if ends.size and (starts.size == 0 or ends[0] < starts[0]):
        starts = np.concatenate([[0], starts])
    if starts.size and (ends.size == 0 or ends[-1] < starts[-1]):
        ends = np.concatenate([ends, [lab.size - 1]])
    return starts.astype(np.int64), ends.astype(np.int64)


def _next_regular(target: int) -> int:
    """Smallest 5-smooth number >= target (statsmodels' FFT length)."""
    if target <= 6:
        return target
    if not (target & (target - 1)):
        return target
    match = float("inf")
    p5 = 1
    while p5 < target:
        p35 = p5
        while p35 < target:
            quotient = -(-target // p35)
            p2 = 2 ** ((quotient - 1).bit_length())
            n = p2 * p35
            if n == target:
                return n
            if n < match:
                match = n
            p35 *= 3
            if p35 == target:
                return p35
        if p35 < match:
            match = p35
        p5 *= 5
        if p5 == target:
            return p5
    if p5 < match:
        match = p5
    return int(match)


def _acf(x: np.ndarray, nlags: int) -> np.ndarray:
    """statsmodels' ``acf(x, nlags, fft=True)`` (biased, demeaned), step for step."""
    nobs = x.size
    xo = x - x.mean()
    d = nobs * np.ones(2 * nobs - 1)
    frf = np.fft.fft(xo, n=_next_regular(2 * nobs + 1))
    acov = (np.fft.ifft(frf * np.conjugate(frf))[:nobs] / d[nobs - 1 :]).real
    return acov[: nlags + 1] / acov[0]


def _strict_local_maxima(a: np.ndarray) -> np.ndarray:
    """Indices i with a[i] > a[i - 1] and a[i] > a[i + 1]: scipy's
    ``argrelextrema(a, np.greater)`` (order 1; the ends never qualify, NaN never does),
    without importing scipy.signal (a second of start-up)."""
    if a.size < 3:
        return np.zeros(0, dtype=np.int64)
    mid = a[1:-1]
    return np.flatnonzero((mid > a[:-2]) & (mid > a[2:])) + 1


def _first_thresholds(score: np.ndarray, thre: int) -> np.ndarray:
    """First threshold index at which each sample is predicted (int16 for thre < 32767).

    TSB-AD's thresholds are ``sorted(score, descending)[linspace(0, n - 1, thre)]``;
    ``np.partition`` finds exactly those order statistics without sorting, and the
    index of a sample is the number of thresholds strictly above its score.
    """
    n = score.size
    idx = np.linspace(0, n - 1, thre).astype(int)
    if n <= _PARTITION_MAX:
        part = np.partition(score, np.unique(n - 1 - idx))  # descending i = ascending n-1-i
        thresholds = part[n - 1 - idx]
        del part
    else:  # a long stream: no 8-bytes-a-sample copy
        thresholds = _order_statistics(score, n - 1 - idx)
    ascending = thresholds[::-1]
    first = np.empty(n, dtype=np.int16 if thre < 32767 else np.int32)
    for a in range(0, n, _CHUNK_SAMPLES):
        b = min(n, a + _CHUNK_SAMPLES)
        first[a:b] = thre - np.searchsorted(ascending, score[a:b], side="right")
    return first


_SIGN = np.uint64(1 << 63)


def _order_statistics(score: np.ndarray, ranks: np.ndarray) -> np.ndarray:
    """``np.sort(score)[ranks]`` (equal as numbers) in memory bounded by a chunk.

    A radix selection: finite float64 values map to unsigned keys in the same order
    (sign bit flipped for positives, all bits for negatives), and eight passes over
    the scores, a chunk at a time, count the next 8 bits of the keys that share each
    wanted rank's prefix found so far. ``np.partition`` would need a copy of the
    scores (14 MB at 1.8 million steps).
    """
    ranks = np.asarray(ranks, dtype=np.int64)
    prefix = np.zeros(ranks.size, dtype=np.uint64)
    rest = ranks.copy()  # rank of the wanted value among the keys with its prefix
    for shift in range(56, -8, -8):
        groups, of_rank = np.unique(prefix, return_inverse=True)
        counts = np.zeros(groups.size * 256, dtype=np.int64)
        for a in range(0, score.size, _CHUNK_SAMPLES):
            key = _sort_keys(score[a : a + _CHUNK_SAMPLES])
            high = key >> np.uint64(shift + 8) if shift < 56 else np.zeros_like(key)
            g = np.minimum(np.searchsorted(groups, high), groups.size - 1)
            hit = groups[g] == high
            digit = (key[hit] >> np.uint64(shift)) & np.uint64(255)
            counts += np.bincount(g[hit] * 256 + digit.astype(np.int64), minlength=counts.size)
        below = np.cumsum(counts.reshape(groups.size, 256), axis=1)[of_rank]  # (R, 256)
        digit = (below <= rest[:, None]).sum(axis=1)  # first digit whose count passes rest
        rest -= np.where(digit > 0, below[np.arange(ranks.size), digit - 1], 0)
        prefix = (prefix << np.uint64(8)) | digit.astype(np.uint64)
    bits = np.where(prefix & _SIGN, prefix ^ _SIGN, ~prefix)
    return bits.view(np.float64)


def _sort_keys(x: np.ndarray) -> np.ndarray:
    """Unsigned keys ordered as the finite float64 values ``x`` (-0.0 before 0.0)."""
    bits = np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)
    return np.where(bits & _SIGN, ~bits, bits | _SIGN)


def _cumulative_counts(first: np.ndarray, mask: np.ndarray | None, thre: int) -> np.ndarray:
    """Number of (masked) samples predicted at each threshold index, as float64."""
    counts = np.zeros(thre + 1, dtype=np.int64)
    for a in range(0, first.size, _CHUNK_SAMPLES):
        f = first[a : a + _CHUNK_SAMPLES]
        if mask is not None:
            f = f[mask[a : a + _CHUNK_SAMPLES]]
        counts += np.bincount(f.astype(np.intp), minlength=thre + 1)[: thre + 1]
    return np.cumsum(counts[:thre]).astype(np.float64)


def _near_nominal(
    anomalous: np.ndarray, starts: np.ndarray, ends: np.ndarray, half_max: int, window: int
) -> tuple[np.ndarray, ...]:
    """Nominal samples within ``half_max`` of a segment, ascending, with their distances.

    Returns the samples and, for each, the distance to the nearest and second-nearest
    segment end before it and segment start after it (a missing neighbour is
    "infinitely" far). Computed chunk by chunk: only the near samples are kept.
    """
    n = anomalous.size
    far = np.int64(n + window + 2)
    nseg = starts.size
    parts: list[list[np.ndarray]] = [[], [], [], [], []]
    for a in range(0, n, _CHUNK_SAMPLES):
        nominal = np.flatnonzero(~anomalous[a : a + _CHUNK_SAMPLES]) + a
        k_end = np.searchsorted(ends, nominal)  # ends before x: ends[:k_end]
        k_start = np.searchsorted(starts, nominal)  # starts after x: starts[k_start:]

        def dist(ok: np.ndarray, pos: np.ndarray, arr: np.ndarray, sign: int, x=nominal):
            out = np.full(x.size, far, dtype=np.int64)
            out[ok] = sign * (x[ok] - arr[pos[ok]])
            return out

        after1 = dist(k_end >= 1, k_end - 1, ends, 1)
        before1 = dist(k_start < nseg, k_start, starts, -1)
        near = np.minimum(after1, before1) <= half_max
        if not near.any():
            continue
        after2 = dist(k_end >= 2, k_end - 2, ends, 1)[near]
        before2 = dist(k_start + 1 < nseg, k_start + 1, starts, -1)[near]
        found = (nominal[near], after1[near], after2, before1[near], before2)
        for kept, v in zip(parts, found, strict=True):
            kept.append(v)
    return tuple(np.concatenate(p) if p else np.zeros(0, np.int64) for p in parts)


def _existence(
    first: np.ndarray, starts: np.ndarray, ends: np.ndarray, window: int, thre: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per width: number of merged buffered ranges predicted by each threshold index.

    A merged range is a union of overlapping buffered segments ``[start - h, end + h]``,
    so its first prediction is the minimum over its segments of ``min(core, left
    buffer, right buffer)``; the buffers' minima grow one sample per unit of ``h``.
    Memory is O(segments), not O(samples).
    """
    n = first.size
    nseg = starts.size
    bounds = np.column_stack([starts, ends + 1]).ravel()
    if bounds[-1] >= n:
        bounds = bounds[:-1]
    core = np.minimum.reduceat(first, bounds)[::2]
    big = np.iinfo(first.dtype).max
    left = np.full(nseg, big, dtype=first.dtype)
    right = np.full(nseg, big, dtype=first.dtype)
    existence = np.zeros((window + 1, thre), dtype=np.int64)
    n_ranges = np.zeros((window + 1, 1), dtype=np.int64)
    for h in range(window // 2 + 1):
        if h:
            li, ri = starts - h, ends + h
            ok = li >= 0
            left[ok] = np.minimum(left[ok], first[li[ok]])
            ok = ri < n
            right[ok] = np.minimum(right[ok], first[ri[ok]])
        seg_first = np.minimum(core, np.minimum(left, right))
        # TSB-AD's new_sequence: a break where end_k + h < start_{k+1} - h
        group = np.concatenate([[0], np.flatnonzero(ends[:-1] + h < starts[1:] - h) + 1])
        range_first = np.minimum.reduceat(seg_first, group).astype(np.int64)
        row = np.cumsum(np.bincount(range_first, minlength=thre + 1)[:thre])
        for w in (2 * h, 2 * h + 1):  # the widths with w // 2 == h
            if w <= window:
                existence[w] = row
                n_ranges[w] = group.size
    return existence, n_ranges


def _vus_pr_core(
    lab: np.ndarray,
    score: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    window: int,
    thre: int,
) -> float:
    anomalous = lab.astype(bool)
    n_pos = int(anomalous.sum())
    first = _first_thresholds(score, thre)
    n_pred = _cumulative_counts(first, None, thre)
    pos_pred = _cumulative_counts(first, anomalous, thre)

    # Nominal samples close enough to an anomaly to get a soft label for some width.
    near, d_after1, d_after2, d_before1, d_before2 = _near_nominal(
        anomalous, starts, ends, window // 2, window
    )
    first_near = first[near].astype(np.int64)

    # All widths at once, in chunks of rows to bound memory: row r is width w = w0 + r.
    widths = np.arange(window + 1, dtype=np.int64)
    soft_pred = np.zeros((window + 1, thre))
    if first_near.size:
        chunk = max(1, _CHUNK_ELEMENTS // first_near.size)
        for w0 in range(1, window + 1, chunk):
            w = widths[w0 : w0 + chunk, None]
            h = w // 2
            after, before = d_after1 <= h, d_before1 <= h
            full = (d_after2 <= h) | (d_before2 <= h) | (after & before)
            with np.errstate(invalid="ignore"):
                # sqrt(1 - d / w): the soft label of a sample d steps outside a segment
                soft = np.where(
                    full,
                    1.0,
                    np.where(
                        after,
                        np.sqrt(1 - d_after1 / w),
                        np.where(before, np.sqrt(1 - d_before1 / w), 0.0),
                    ),
                )
            # index thre (thre + 1 bins per row) = never predicted (only when thre == 1)
            m = w.shape[0]
            idx = first_near[None, :] + (thre + 1) * np.arange(m)[:, None]
            counts = np.bincount(idx.ravel(), weights=soft.ravel(), minlength=m * (thre + 1))
            soft_pred[w0 : w0 + m] = np.cumsum(counts.reshape(m, thre + 1)[:, :thre], axis=1)

    existence, n_ranges = _existence(first, starts, ends, window, thre)

    tp = pos_pred[None, :] + soft_pred
    n_labels = n_pos + soft_pred
    p_new = (n_pos + n_labels) / 2
    recall = np.minimum(tp / p_new, 1)
    tpr = recall * (existence / n_ranges)
    precision = tp / n_pred[None, :]
    width = np.diff(tpr, prepend=0.0, axis=1)
    ap = np.einsum("ij,ij->i", width, precision).tolist()
    return sum(ap) / (window + 1)
