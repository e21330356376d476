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
# Soft-label matrix elements computed at once (widths x nearby samples).
_CHUNK_ELEMENTS = 1 << 21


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
    d = np.diff(lab.astype(np.int64))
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


def _range_min_table(values: np.ndarray) -> list[np.ndarray]:
    """Sparse table: level k holds min(values[i : i + 2**k])."""
    table = [values]
    span = 1
    while 2 * span <= values.size:
        prev = table[-1]
        table.append(np.minimum(prev[:-span], prev[span:]))
        span *= 2
    return table


def _range_min(table: list[np.ndarray], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """min(values[lo[i] : hi[i] + 1]) for each i (inclusive bounds, lo <= hi)."""
    length = hi - lo + 1
    level = np.floor(np.log2(length)).astype(np.int64)
    # log2 of an exact power of two is exact; guard the float rounding anyway.
    level = np.where((1 << (level + 1)) <= length, level + 1, level)
    level = np.where((1 << level) > length, level - 1, level)
    out = np.empty(lo.size, dtype=table[0].dtype)
    for k in np.unique(level):
        sel = level == k
        t = table[k]
        out[sel] = np.minimum(t[lo[sel]], t[hi[sel] - (1 << k) + 1])
    return out


def _vus_pr_core(
    lab: np.ndarray,
    score: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    window: int,
    thre: int,
) -> float:
    n = lab.size
    anomalous = lab.astype(bool)
    n_pos = int(anomalous.sum())

    # First threshold index at which each sample is predicted: the number of
    # thresholds strictly above its score (thresholds are non-increasing).
    score_sorted = -np.sort(-score)
    thresholds = score_sorted[np.linspace(0, n - 1, thre).astype(int)]
    first = (thre - np.searchsorted(thresholds[::-1], score, side="right")).astype(np.int64)

    n_pred = np.cumsum(np.bincount(first, minlength=thre)[:thre]).astype(np.float64)
    pos_pred = np.cumsum(np.bincount(first[anomalous], minlength=thre)[:thre]).astype(np.float64)

    # Nominal samples close enough to an anomaly to get a soft label for some width:
    # distances to the nearest and second-nearest segment end before them and start
    # after them (a missing neighbour is "infinitely" far).
    half_max = window // 2
    far = np.int64(n + window + 2)
    nominal = np.flatnonzero(~anomalous)
    k_end = np.searchsorted(ends, nominal)  # ends before x: ends[:k_end]
    k_start = np.searchsorted(starts, nominal)  # starts after x: starts[k_start:]
    nseg = starts.size

    def dist(idx_ok: np.ndarray, seg_pos: np.ndarray, arr: np.ndarray, sign: int) -> np.ndarray:
        out = np.full(nominal.size, far, dtype=np.int64)
        out[idx_ok] = sign * (nominal[idx_ok] - arr[seg_pos[idx_ok]])
        return out

    d_after1 = dist(k_end >= 1, k_end - 1, ends, 1)
    d_after2 = dist(k_end >= 2, k_end - 2, ends, 1)
    d_before1 = dist(k_start < nseg, k_start, starts, -1)
    d_before2 = dist(k_start + 1 < nseg, k_start + 1, starts, -1)
    near = np.minimum(d_after1, d_before1) <= half_max
    d_after1, d_after2 = d_after1[near], d_after2[near]
    d_before1, d_before2 = d_before1[near], d_before2[near]
    first_near = first[nominal[near]]

    table = _range_min_table(first.astype(np.int16 if thre < 32767 else np.int32))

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

    # Buffered ranges [start - h, end + h], merged where they overlap (TSB-AD's
    # new_sequence: a break where end_k + h < start_{k+1} - h), for every width.
    h_all = (widths // 2)[:, None]
    brk = ends[None, :-1] + h_all < starts[None, 1:] - h_all  # (W + 1, nseg - 1)
    opens = np.concatenate([np.ones((window + 1, 1), dtype=bool), brk], axis=1)
    closes = np.concatenate([brk, np.ones((window + 1, 1), dtype=bool)], axis=1)
    w_lo, seg_lo = np.nonzero(opens)
    _, seg_hi = np.nonzero(closes)  # row-major: pairs up with the opens
    half = widths[w_lo] // 2
    lo = np.maximum(starts[seg_lo] - half, 0)
    hi = np.minimum(ends[seg_hi] + half, n - 1)
    range_first = _range_min(table, lo, hi).astype(np.int64)
    existence = np.cumsum(
        np.bincount(range_first + (thre + 1) * w_lo, minlength=(window + 1) * (thre + 1)).reshape(
            window + 1, thre + 1
        )[:, :thre],
        axis=1,
    )
    n_ranges = opens.sum(axis=1)[:, None]

    tp = pos_pred[None, :] + soft_pred
    n_labels = n_pos + soft_pred
    p_new = (n_pos + n_labels) / 2
    recall = np.minimum(tp / p_new, 1)
    tpr = recall * (existence / n_ranges)
    precision = tp / n_pred[None, :]
    width = np.diff(tpr, prepend=0.0, axis=1)
    ap = np.einsum("ij,ij->i", width, precision).tolist()
    return sum(ap) / (window + 1)
