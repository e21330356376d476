"""The numba kernels of MiniRocket: pure functions of arrays, compiled once, cached.

Three entry points serve the package's transforms (see the package notes for the
maths and why every path gives the same bits):

- :func:`features_at_ends`: windows from scratch (combination-major rings), what
  :func:`~faultbed.models.minirocket.transform.transform_at_ends` calls;
- :func:`features_series`: the streaming recursion over a whole series (lane state);
- :func:`stream_push`: one step of :class:`~faultbed.models.minirocket.stream.MiniRocketStream`,
  with the sample's scaling, the missing-value hold and the level block
  (:func:`level_window`) in the same compiled call.

:data:`WEIGHTS` are the 84 kernels' weights; :data:`K` (84) is the number of lanes of
one dilation. Nothing here imports the rest of the project.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from numba import njit

__all__ = [
    "WEIGHTS",
    "K",
    "denoms",
    "features_at_ends",
    "features_series",
    "level_window",
    "stream_push",
]

# The 84 kernels: positions (of 9) that carry the weight +2; the other six carry -1.
_INDICES = np.array(list(combinations(range(9), 3)), dtype=np.int64)
WEIGHTS = np.full((84, 9), -1.0)
for _k, _idx in enumerate(_INDICES):
    WEIGHTS[_k, _idx] = 2.0

# Kernels per dilation: the lanes that the stream's kernels update together.
K = 84


# ----------------------------------------------------------------------------- kernels
# Every convolution value, in every kernel, is the float64 sum of its in-window taps
# ``w_m * y``, added in increasing m starting from 0.0, so that all entry points
# produce the same bits. The kernels below (combination-major) serve windows from
# scratch; they keep sums in a doubled ring (step tau at tau % L and tau % L + L) so
# that a window is a contiguous slice ``base .. base + L`` with ``base = start % L``:
# no modulo per tap. The lane kernels further down serve the stream and series.


@njit(cache=True, inline="always")
def _combo_sum(row, chans, c0, c1):
    s = 0.0
    for q in range(c0, c1):
        s += np.float64(row[chans[q]])
    return s


@njit(cache=True)
def _window_from_scratch(x, start, L, plan, chans, weights, biases, ybuf, vbuf, counts):
    """Rings and counts (combination-major) of the window ``x[start : start + L]``."""
    counts[:] = 0
    base = start % L
    for c in range(plan.shape[0]):
        c0, c1, d, k, f0, nf, interior = (
            plan[c, 0],
            plan[c, 1],
            plan[c, 2],
            plan[c, 3],
            plan[c, 4],
            plan[c, 5],
            plan[c, 6],
        )
        yrow = ybuf[c]
        for i in range(L):
            s = _combo_sum(x[start + i], chans, c0, c1)
            j = base + i
            yrow[j] = s
            yrow[j - L if j >= L else j + L] = s
        _window_values(yrow, base, vbuf[c], d, weights[k], L, interior, counts, biases, f0, nf)


@njit(cache=True, inline="always")
def _window_values(yrow, base, vrow, d, w, L, interior, counts, biases, f0, nf):
    """All L values of one combination's window into ``vrow`` (by step mod L), counted.

    Loops run tap-outer, position-inner (vectorisable); each position still adds its
    taps in increasing order from 0.0.
    """
    split = L - base  # window positions i < split sit at vrow[base + i], the rest wrap
    for i in range(L):
        vrow[i] = 0.0
    for m in range(9):
        off = (m - 4) * d
        lo = -off if off < 0 else 0
        hi = L - off if off > 0 else L
        wm = w[m]
        for i in range(lo, min(hi, split)):
            vrow[base + i] += wm * yrow[base + i + off]
        for i in range(max(lo, split), hi):
            vrow[base + i - L] += wm * yrow[base + i + off]
    lo = 4 * d if interior else 0
    hi = L - 4 * d if interior else L
    for f in range(f0, f0 + nf):
        b = biases[f]
        n = 0
        for i in range(lo, min(hi, split)):
            n += np.int64(vrow[base + i] > b)
        for i in range(max(lo, split), hi):
            n += np.int64(vrow[base + i - L] > b)
        counts[f] += n


@njit(cache=True)
def denoms(plan, L, nfeat):
    den = np.zeros(nfeat)
    for c in range(plan.shape[0]):
        for f in range(plan[c, 4], plan[c, 4] + plan[c, 5]):
            den[f] = L - 8 * plan[c, 2] if plan[c, 6] else L
    return den


@njit(cache=True)
def features_at_ends(x, ends, L, plan, chans, weights, biases):
    n_comb = plan.shape[0]
    nfeat = biases.shape[0]
    out = np.zeros((ends.shape[0], nfeat), dtype=np.float32)
    ybuf = np.zeros((n_comb, 2 * L))
    vbuf = np.zeros((n_comb, L))
    counts = np.zeros(nfeat, dtype=np.int64)
    den = denoms(plan, L, nfeat)
    for n in range(ends.shape[0]):
        _window_from_scratch(
            x, ends[n] - L + 1, L, plan, chans, weights, biases, ybuf, vbuf, counts
        )
        for f in range(nfeat):
            out[n, f] = counts[f] / den[f]
    return out


# ----------------------------------------------------------------------- lane kernels
# The stream and the series pass keep their state per dilation g, time-major, one
# lane per combination: ``y[g, slot, lane]`` (combination sums) and ``v[g, slot,
# lane]`` (values), slot = step mod L. The 84 combinations of one dilation share
# every tap index, so they are updated by loops over contiguous lanes, which LLVM
# vectorises; the next step's rows sit next to this step's. Lanes are each
# dilation's combinations reordered (all-position ones first, see _make_lanes).


@njit(cache=True)
def _lane_sums(x, groups, chans, y, slot):
    """Combination sums of the sample ``x`` into ring slot ``slot``.

    Channel by channel over the lanes that have one more (a prefix of each part), so
    that each sum still adds its channels in aeon's order from 0.0.
    """
    u = np.uint64
    Q = chans.shape[1]
    for g in range(y.shape[0]):
        n0 = groups[g, 1]
        for r in range(K):
            y[u(g), u(slot), u(r)] = 0.0
        for q in range(Q):
            for r in range(groups[g, 5 + q]):
                y[u(g), u(slot), u(r)] += np.float64(x[chans[u(g), u(q), u(r)]])
            for r in range(n0, n0 + groups[g, 5 + Q + q]):
                y[u(g), u(slot), u(r)] += np.float64(x[chans[u(g), u(q), u(r)]])


@njit(cache=True, inline="always")
def _lane_add(acc, w, yr):
    for r in range(acc.shape[0]):
        acc[r] += w[r] * yr[r]


@njit(cache=True, inline="always")
def _lane_count(counts, biases, q0, nf, lo, hi, val, sign):
    """``counts += sign * (val > bias)`` on lanes lo..hi of each of the nf biases."""
    vv = val[lo:hi]
    for f in range(nf):
        o = q0 + f * K
        c = counts[o + lo : o + hi]
        b = biases[o + lo : o + hi]
        for r in range(hi - lo):
            c[r] += sign * np.int64(vv[r] > b[r])


@njit(cache=True)
def _lane_window(base, L, groups, weights, biases, y, v, counts):
    """All values and counts of the window starting at ring slot ``base``.

    Each value adds its in-window taps in increasing order from 0.0.
    """
    counts[:] = 0
    for g in range(groups.shape[0]):
        n0, d, nf, q0 = groups[g, 1], groups[g, 2], groups[g, 3], groups[g, 4]
        for i in range(L):
            row = base + i - L if base + i >= L else base + i
            vr = v[g, row]
            vr[:] = 0.0
            for m in range(9):
                jj = i + (m - 4) * d
                if 0 <= jj < L:
                    w = weights[(9 * g + m) * K : (9 * g + m + 1) * K]
                    _lane_add(vr, w, y[g, (base + jj) % L])
            hi = K if 4 * d <= i < L - 4 * d else n0
            _lane_count(counts, biases, q0, nf, 0, hi, vr, 1)


@njit(cache=True, inline="always")
def _lane_gt(buf, k, r, b):
    return np.int64(buf[np.uint64(k * K + r)] > b)


@njit(cache=True)
def _lane_step(x_new, t, L, groups, weights, chans, biases, y, v, counts, buf):
    """Advance lane state from the window ending at t - 1 to the one at t.

    Per dilation and lane: the leaving value is replaced by the new last one (taps
    0..4); the 4 positions losing their first tap are recomputed; the 4 gaining a
    last tap are the old value plus that tap (the same sum in the same order).

    The rows involved are first copied into ``buf`` (31 x 84 scratch), so that the
    loops that compute and count read one or two arrays at fixed offsets: LLVM
    vectorises those, not a loop over many runtime-offset rows (too many alias checks).
    """
    u = np.uint64  # unsigned indices: no negative-index fix-up, so loops vectorise
    base = (t - L + 1) % L  # new window start
    slot = t % L  # the leaving step and the new step share this slot
    _lane_sums(x_new, groups, chans, y, slot)
    for g in range(groups.shape[0]):
        n0, d, nf, q0 = groups[g, 1], groups[g, 2], groups[g, 3], groups[g, 4]
        # buf rows 0..7: y of window samples k*d - 1 (k = 1..8); 8..11: y of samples
        # L - 1 - k*d (k = 1..4); 12: the new sample's sums.
        for k in range(8):
            _lane_copy(buf, k, y, g, (base + (k + 1) * d - 1) % L)
        for k in range(4):
            _lane_copy(buf, 8 + k, y, g, (base + L - 1 - (k + 1) * d) % L)
        _lane_copy(buf, 12, y, g, slot)
        # 13..21: old values at the positions that change, by step mod L: the slot,
        # then j*d - 1 (j = 1..4), then L - 1 - j*d; 22..30 get their new values.
        _lane_copy(buf, 13, v, g, slot)
        for j in range(1, 5):
            _lane_copy(buf, 13 + j, v, g, (base + j * d - 1) % L)
            _lane_copy(buf, 17 + j, v, g, (base + L - 1 - j * d) % L)
        w = weights[9 * K * g : 9 * K * (g + 1)]
        for r in range(K):
            w0, w1, w2, w3, w4 = w[r], w[K + r], w[2 * K + r], w[3 * K + r], w[4 * K + r]
            w5, w6, w7, w8 = w[5 * K + r], w[6 * K + r], w[7 * K + r], w[8 * K + r]
            y1, y2, y3, y4 = buf[r], buf[K + r], buf[2 * K + r], buf[3 * K + r]
            y5, y6, y7, y8 = buf[4 * K + r], buf[5 * K + r], buf[6 * K + r], buf[7 * K + r]
            yn = buf[12 * K + r]
            # New last position L - 1: taps 0..4.
            z = 0.0
            z += w0 * buf[11 * K + r]
            z += w1 * buf[10 * K + r]
            z += w2 * buf[9 * K + r]
            z += w3 * buf[8 * K + r]
            z += w4 * yn
            buf[22 * K + r] = z
            # Position j*d - 1 holds taps 5 - j .. 8 (samples d - 1, 2d - 1, ...).
            z = 0.0
            z += w4 * y1
            z += w5 * y2
            z += w6 * y3
            z += w7 * y4
            z += w8 * y5
            buf[23 * K + r] = z
            z = 0.0
            z += w3 * y1
            z += w4 * y2
            z += w5 * y3
            z += w6 * y4
            z += w7 * y5
            z += w8 * y6
            buf[24 * K + r] = z
            z = 0.0
            z += w2 * y1
            z += w3 * y2
            z += w4 * y3
            z += w5 * y4
            z += w6 * y5
            z += w7 * y6
            z += w8 * y7
            buf[25 * K + r] = z
            z = 0.0
            z += w1 * y1
            z += w2 * y2
            z += w3 * y3
            z += w4 * y4
            z += w5 * y5
            z += w6 * y6
            z += w7 * y7
            z += w8 * y8
            buf[26 * K + r] = z
            # Position L - 1 - j*d gains tap 4 + j, the new sample.
            buf[27 * K + r] = buf[18 * K + r] + w5 * yn
            buf[28 * K + r] = buf[19 * K + r] + w6 * yn
            buf[29 * K + r] = buf[20 * K + r] + w7 * yn
            buf[30 * K + r] = buf[21 * K + r] + w8 * yn
        _lane_store(v, g, slot, buf, 22)
        for j in range(1, 5):
            _lane_store(v, g, (base + j * d - 1) % L, buf, 22 + j)
            _lane_store(v, g, (base + L - 1 - j * d) % L, buf, 26 + j)
        for f in range(nf):
            o = q0 + f * K
            # Lanes counting all positions see every change (new minus old, 9 values).
            for r in range(n0):
                b = biases[u(o + r)]
                n = _lane_gt(buf, 22, r, b) - _lane_gt(buf, 13, r, b)
                for j in range(1, 5):
                    n += _lane_gt(buf, 22 + j, r, b) - _lane_gt(buf, 13 + j, r, b)
                    n += _lane_gt(buf, 26 + j, r, b) - _lane_gt(buf, 17 + j, r, b)
                counts[u(o + r)] += n
            # Interior lanes count [4d, L - 4d): the old value at 4d - 1 leaves it and
            # the new one at L - 1 - 4d enters.
            for r in range(n0, K):
                b = biases[u(o + r)]
                counts[u(o + r)] += _lane_gt(buf, 30, r, b) - _lane_gt(buf, 17, r, b)


@njit(cache=True, inline="always")
def _lane_copy(buf, k, src, g, row):
    """``buf`` row k = ``src[g, row]``."""
    u = np.uint64
    for r in range(K):
        buf[u(k * K + r)] = src[u(g), u(row), u(r)]


@njit(cache=True, inline="always")
def _lane_store(dst, g, row, buf, k):
    """``dst[g, row]`` = ``buf`` row k."""
    u = np.uint64
    for r in range(K):
        dst[u(g), u(row), u(r)] = buf[u(k * K + r)]


@njit(cache=True, inline="always")
def _lane_out(counts, den, fmap, out):
    for q in range(counts.shape[0]):
        # The float32 value of the batch kernels, held in float64.
        out[fmap[q]] = np.float32(counts[q] / den[q])


@njit(cache=True)
def stream_push(x_in, mean, scale, last, fill, x32, L, groups, weights, chans, biases, fmap,
          den, y, v, counts, buf, tstate, out, levels, ring, acc, lev0, clip):  # fmt: skip
    """One stream step; returns -1 (non-finite input, nothing changed), 0 or 1 (ready).

    With ``levels`` the scaled sample also enters ``ring`` (slot t % L) and the level
    block of the window is written at ``out[lev0:]`` by the batch path's own kernel.
    """
    for j in range(x_in.shape[0]):
        z = (x_in[j] - mean[j]) / scale[j]
        if not np.isfinite(z):
            if not fill:
                return -1
            z = last[j]  # hold the last valid value (0 before any)
        last[j] = z
        x32[j] = np.float32(z)
    t = tstate[0] + 1
    tstate[0] = t
    if levels:
        for j in range(x32.shape[0]):
            ring[t % L, j] = x32[j]
    if t < L:
        # Until the first full window only the sums are kept (window start 0).
        _lane_sums(x32, groups, chans, y, t)
        if t < L - 1:
            return 0
        _lane_window(0, L, groups, weights, biases, y, v, counts)
    else:
        _lane_step(x32, t, L, groups, weights, chans, biases, y, v, counts, buf)
    _lane_out(counts, den, fmap, out)
    if levels:
        # The window's oldest sample (step t - L + 1) sits in slot (t + 1) % L.
        level_window(ring, (t + 1) % L, L, clip, acc, out, lev0)
    return 1


@njit(cache=True)
def features_series(x, first, stride, L, groups, weights, chans, biases, fmap, den):
    n_comb = weights.shape[0] // 9
    T = x.shape[0]
    n_out = (T - 1 - first) // stride + 1
    out = np.zeros((n_out, biases.shape[0]), dtype=np.float32)
    y = np.zeros((n_comb // K, L, K))
    v = np.zeros((n_comb // K, L, K))
    counts = np.zeros(biases.shape[0], dtype=np.int64)
    buf = np.zeros(31 * K)
    start = first - L + 1
    for t in range(start, first + 1):
        _lane_sums(x[t], groups, chans, y, t % L)
    _lane_window(start % L, L, groups, weights, biases, y, v, counts)
    n = 0
    for t in range(first, T):
        if t > first:
            _lane_step(x[t], t, L, groups, weights, chans, biases, y, v, counts, buf)
        if (t - first) % stride == 0:
            _lane_out(counts, den, fmap, out[n])
            n += 1
    return out


# ------------------------------------------------------------------------ level block
@njit(cache=True)
def level_window(buf, base, L, clip, acc, out, col0):
    """Level block of the window whose oldest row is ``buf[base]`` into ``out[col0:]``.

    Rows run ``base, base + 1, ...`` wrapping at ``buf.shape[0]`` (a ring of L rows
    in the stream, the whole series in the batch path, where it never wraps).
    ``acc`` is (C,) float64 scratch. Values are clipped, divided by ``clip`` and
    float32-rounded, held in ``out``.
    """
    n_rows, C = buf.shape
    for c in range(C):
        acc[c] = 0.0
    r = base
    for _ in range(L):
        for c in range(C):
            acc[c] += np.float64(buf[r, c])
        r += 1
        if r >= n_rows:
            r = 0
    for c in range(C):
        m = acc[c] / L
        out[col0 + c] = np.float32(min(max(m, -clip), clip) / clip)
        acc[c] = m
    # Second pass: mean of squared deviations from the unclipped mean.
    sq = out[col0 + C : col0 + 2 * C]
    for c in range(C):
        sq[c] = 0.0
    r = base
    for _ in range(L):
        for c in range(C):
            d = np.float64(buf[r, c]) - acc[c]
            sq[c] += d * d
        r += 1
        if r >= n_rows:
            r = 0
    for c in range(C):
        out[col0 + C + c] = np.float32(min(np.sqrt(sq[c] / L), clip) / clip)
