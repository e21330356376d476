"""The head's uncertainty along a stream, without reading all of P at every step.

The online detector reports ``sigma2 * x^T P x`` for every window. One dense
evaluation reads the whole k x k P (33 MB at k = 2,027; about 0.7 ms here, memory
bound). Consecutive windows share all but one sample, so only some features change
from one step to the next (a PPV count moves when a bias lies between the leaving
and the entering convolution value; about 40 % of them per step at L = 100). This
module turns that into a smaller read, exactly up to float32 rounding of a factor:

- **Factor.** ``P_f = R^T R`` (Cholesky, R upper triangular) with the features in an
  order where those that change most often come first. R's columns are packed and
  stored in float32: column j holds only rows 0..j.
- **Track.** ``z = R x`` (float64). When x moves by d, nonzero on a set J,
  ``z += R[:, J] d`` reads only the short leading columns of the frequent changers;
  then ``x^T P_f x = ||z||^2``. Measured at L = 100, k = 2,027: about 13-15 % of
  ``k^2`` entries per step instead of all of them.
- **Updates.** An RLS update moves P to ``f (P - h h^T / den) + b I``
  (:class:`faultbed.models.rls.RankOneChange`), so after any number of them, exactly::

      P = alpha P_f + gamma I + sum_i beta_i h_i h_i^T

  and ``x^T P x = alpha ||z||^2 + gamma ||x||^2 + sum_i beta_i (h_i^T x)^2``. Up to
  ``max_pending`` terms are kept; then P is factored again (a blocked Cholesky whose
  float64 work space starts at 9/16 of P and shrinks; O(k^3 / 3), about 0.1 s at
  k = 2,027), at most once every ``min_gap`` steps. If more
  updates arrive in between, the exact dense formula (float64, the head's own
  :meth:`~models.rls.RLSHead.uncertainty`) is used until the next factorisation.
- **Order.** The first factorisation uses the order given (the detector puts the
  level block, which moves every step, first and the constant last); each later one
  orders the features by the changes counted so far. After ``adapt_after`` steps in
  the first order, one factorisation adopts the counted order.
- **Rounding.** ``z`` is rebuilt from scratch at each factorisation and every
  ``resync_every`` steps, so rounding never accumulates for long. Each step's
  increment ``R[:, J] d`` is summed in float32 (R's precision; half the work of
  float64). The value differs from the dense float64 one by this float32 rounding:
  relative 2e-7 measured at k = 2,027, below 1e-5 tested along streams with updates.

The state (factor, order, pending terms, counters) is saved by :meth:`get_state`
and restored by :meth:`set_state`, so a resumed run continues bit for bit.

Examples
--------
>>> import numpy as np
>>> from faultbed.models.rls import RLSHead
>>> rng = np.random.default_rng(0)
>>> head = RLSHead.from_prior(6, lam=0.99)
>>> track = StreamingUncertainty(head)
>>> x = rng.normal(size=6)
>>> bool(np.isclose(track(x), head.uncertainty(x), rtol=1e-5))
True
>>> track.on_update(head.update(x, 1.0))
>>> x[2] += 0.5  # the next window: one feature moved
>>> bool(np.isclose(track(x), head.uncertainty(x), rtol=1e-5))
True
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit
from scipy.linalg import blas, lapack

__all__ = ["StreamingUncertainty"]

_FAST, _DENSE = 0, 1
_N_INTS = 10  # length of the integer state array (see get_state)


class StreamingUncertainty:
    """``sigma2 * x^T P x`` of an RLS head for consecutive feature vectors.

    Parameters
    ----------
    head : models.rls.RLSHead
        The head; every update applied to it must be passed to :meth:`on_update`
        (a head updated behind the tracker's back is noticed through its
        ``n_updates`` and factored again).
    order : (k,) int array, optional
        Feature indices, those expected to change most often first (default: as
        they come).
    max_pending : int
        Updates kept as rank-one terms before P is factored again.
    min_gap : int
        Fewest steps between two factorisations (dense formula in between).
    adapt_after : int
        Steps after which one factorisation adopts the counted order (0: never).
    resync_every : int
        Steps between rebuilds of ``z`` from scratch.
    spill : bool
        Keep the factorisation's float64 work space (about 9/16 of P, 18 MB at
        k = 2,027) in an unlinked temporary file instead of memory, one block row in
        memory at a time: the same factor, bit for bit, for a process with a memory
        budget (``faultbed online``), at the cost of about 90 MB of file I/O (page
        cache) per factorisation.
    """

    def __init__(
        self,
        head: Any,
        order: np.ndarray | None = None,
        *,
        max_pending: int = 32,
        min_gap: int = 256,
        adapt_after: int = 512,
        resync_every: int = 8192,
        spill: bool = False,
        _factor: bool = True,
    ):
        for name, v, lo in (
            ("max_pending", max_pending, 1),
            ("min_gap", min_gap, 0),
            ("adapt_after", adapt_after, 0),
            ("resync_every", resync_every, 1),
        ):
            if int(v) != v or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        k = int(head.k)
        self.k = k
        if order is None:
            order = np.arange(k)
        order = np.asarray(order, dtype=np.int64)
        if order.shape != (k,) or not np.array_equal(np.sort(order), np.arange(k)):
            raise ValueError(f"order must be a permutation of 0..{k - 1}")
        self.max_pending = int(max_pending)
        self.min_gap = int(min_gap)
        self.adapt_after = int(adapt_after)
        self.resync_every = int(resync_every)
        self.spill = bool(spill)
        self._offs = np.concatenate([[0], np.cumsum(np.arange(1, k + 1, dtype=np.int64))])
        self._perm = order.copy()
        self._R = np.zeros(int(self._offs[-1]), dtype=np.float32)
        self._z = np.zeros(k)
        self._xprev = np.zeros(k)
        self._counts = np.zeros(k, dtype=np.int64)
        self._H = np.zeros((self.max_pending, k))
        self._beta = np.zeros(self.max_pending)
        self._nzbuf = np.zeros(k, dtype=np.int64)
        self._dbuf = np.zeros(k, dtype=np.float32)
        self._dz = np.zeros(k, dtype=np.float32)
        self._no_w = np.zeros(k)
        self.stats = {"factorisations": 0, "dense_steps": 0}
        self.head = head
        self._seen = int(head.n_updates)
        if _factor:
            self._factor()

    @classmethod
    def from_state(
        cls,
        head: Any,
        arrays: Mapping[str, np.ndarray],
        prefix: str = "unc.",
        *,
        spill: bool = False,
    ) -> StreamingUncertainty:
        """A tracker for ``head`` restored from :meth:`get_state` output (no factorisation)."""
        ints = np.asarray(arrays.get(prefix + "ints", ()))
        if ints.shape != (_N_INTS,) or prefix + "perm" not in arrays:
            raise ValueError(f"arrays {prefix + 'ints'!r} / {prefix + 'perm'!r} are missing or bad")
        new = cls(
            head,
            np.asarray(arrays[prefix + "perm"], dtype=np.int64),
            max_pending=int(ints[6]),
            min_gap=int(ints[7]),
            adapt_after=int(ints[8]),
            resync_every=int(ints[9]),
            spill=spill,
            _factor=False,
        )
        new.set_state(arrays, head, prefix)
        return new

    # ------------------------------------------------------------------ state
    def _factor(self) -> None:
        """Factor the head's current P in the counted (or given) order."""
        if self._counts.any():
            self._perm = np.argsort(-self._counts, kind="stable").astype(np.int64)
        _cholesky_packed(
            self.head.scaled_parts(), self._perm, self._offs, self._R, spill=self.spill
        )
        self._alpha, self._gamma, self._r = 1.0, 0.0, 0
        self._mode = _FAST
        self._since_factor = 0
        self._since_sync = 0
        self._z[:] = 0.0
        self._xprev[:] = 0.0
        self._seen = int(self.head.n_updates)
        self.stats["factorisations"] += 1

    def on_update(self, change: Any) -> None:
        """Take in one update of the head (:meth:`faultbed.models.rls.RLSHead.update`'s return)."""
        if change.h.shape != (self.k,):
            raise ValueError(f"update of {change.h.shape[0]} features, expected {self.k}")
        self._seen += 1
        if self._mode == _DENSE:
            return
        f = float(change.f)
        if self._r == self.max_pending:
            if self._since_factor >= self.min_gap:
                self._factor()
                return
            self._mode = _DENSE  # until min_gap steps since the last factorisation
            return
        self._alpha *= f
        self._gamma = f * self._gamma + float(change.b)
        self._beta[: self._r] *= f
        self._H[self._r] = change.h
        self._beta[self._r] = -f / float(change.den)
        self._r += 1

    # ------------------------------------------------------------------ the step
    def __call__(self, x: np.ndarray) -> float:
        """The uncertainty of ``x``, the stream's next (finite, (k,)) feature vector."""
        return self.evaluate(x)[1]

    def evaluate(self, x: np.ndarray, w: np.ndarray | None = None) -> tuple[float, float]:
        """``(x^T w, sigma2 x^T P x)`` of the stream's next feature vector in one pass.

        Without ``w`` the score is NaN. A vector with a non-finite value gives
        ``(nan, nan)`` and leaves the tracker as it was.
        """
        head = self.head
        v = np.asarray(x, dtype=np.float64)
        if v.shape != (self.k,):
            raise ValueError(f"expected {self.k} features, got shape {v.shape}")
        ww = self._no_w if w is None else w
        if int(head.n_updates) != self._seen:
            self._factor()  # updated behind our back (a replay, a restored head)
        if self._mode == _DENSE and self._since_factor + 1 >= self.min_gap:
            self._factor()
        elif (
            self._mode == _FAST
            and self.adapt_after
            and self.stats["factorisations"] == 1
            and self._since_factor >= self.adapt_after
        ):
            self._factor()
        if self._mode == _DENSE:
            score, ok = _score(v, ww)
            if not ok:
                return float("nan"), float("nan")
            self._since_factor += 1
            self.stats["dense_steps"] += 1
            return (score if w is not None else float("nan")), float(head.uncertainty(v))
        if self._since_sync >= self.resync_every:
            self._z[:] = 0.0
            self._xprev[:] = 0.0
            self._since_sync = 0
        zz, xx, score, ok = _advance(
            self._R, self._offs, self._perm, v, ww, self._xprev, self._z, self._counts,
            self._nzbuf, self._dbuf, self._dz,
        )  # fmt: skip
        if not ok:
            return float("nan"), float("nan")
        self._since_factor += 1
        self._since_sync += 1
        q = self._alpha * zz + self._gamma * xx
        if self._r:
            a = self._H[: self._r] @ v
            q += float(self._beta[: self._r] @ (a * a))
        return (score if w is not None else float("nan")), float(head.sigma2) * q

    def get_state(self, prefix: str = "unc.", *, copy: bool = True) -> dict[str, np.ndarray]:
        """Arrays that let :meth:`set_state` continue exactly from here (with
        ``copy=False`` the factor is the tracker's own, valid until the next step)."""
        r = self._r
        return {
            prefix + "R": self._R.copy() if copy else self._R,
            prefix + "perm": self._perm.copy(),
            prefix + "z": self._z.copy(),
            prefix + "xprev": self._xprev.copy(),
            prefix + "counts": self._counts.copy(),
            prefix + "H": self._H[:r].copy(),
            prefix + "beta": self._beta[:r].copy(),
            prefix + "scalars": np.array([self._alpha, self._gamma]),
            prefix + "ints": np.array(
                [
                    self._mode,
                    self._since_factor,
                    self._since_sync,
                    self._seen,
                    self.stats["factorisations"],
                    self.stats["dense_steps"],
                    self.max_pending,
                    self.min_gap,
                    self.adapt_after,
                    self.resync_every,
                ],
                dtype=np.int64,
            ),
        }

    def set_state(self, arrays: Mapping[str, np.ndarray], head: Any, prefix: str = "unc.") -> None:
        """Restore :meth:`get_state` output for ``head`` (the head restored with it)."""
        k = self.k
        shapes = {
            "R": (self._R.size,),
            "perm": (k,),
            "z": (k,),
            "xprev": (k,),
            "counts": (k,),
            "scalars": (2,),
            "ints": (_N_INTS,),
        }
        for name, shape in shapes.items():
            if prefix + name not in arrays:
                raise ValueError(f"missing array {prefix + name!r}")
            if np.shape(arrays[prefix + name]) != shape:
                raise ValueError(f"array {prefix + name!r} must have shape {shape}")
        H = np.asarray(arrays.get(prefix + "H", np.zeros((0, k))), dtype=np.float64)
        beta = np.asarray(arrays.get(prefix + "beta", np.zeros(0)), dtype=np.float64)
        r = H.shape[0]
        if H.shape != (r, k) or beta.shape != (r,) or r > self.max_pending:
            raise ValueError(f"arrays {prefix + 'H'!r} / {prefix + 'beta'!r} do not match")
        perm = np.asarray(arrays[prefix + "perm"], dtype=np.int64)
        if not np.array_equal(np.sort(perm), np.arange(k)):
            raise ValueError(f"array {prefix + 'perm'!r} is not a permutation")
        self._R[:] = arrays[prefix + "R"]
        self._perm = perm.copy()
        self._z[:] = arrays[prefix + "z"]
        self._xprev[:] = arrays[prefix + "xprev"]
        self._counts[:] = arrays[prefix + "counts"]
        self._H[:r], self._beta[:r], self._r = H, beta, r
        self._alpha, self._gamma = (float(v) for v in arrays[prefix + "scalars"])
        ints = [int(v) for v in arrays[prefix + "ints"]]
        self._mode, self._since_factor, self._since_sync, seen = ints[:4]
        self.stats = {"factorisations": ints[4], "dense_steps": ints[5]}
        self.head = head
        self._seen = seen


# ----------------------------------------------------------------------------- kernels
_BLOCKS = 8


class _Blocks:
    """The blocks of the factorisation's work matrix, by (block row, block column):
    in a dict, or (``spill``) in an unlinked temporary file, read back into fresh
    column-major arrays with the same bytes."""

    def __init__(self, spill: bool):
        self._mem: dict[tuple[int, int], np.ndarray] = {}
        self._file = tempfile.TemporaryFile(prefix="faultbed-factor-") if spill else None
        self._where: dict[tuple[int, int], tuple[int, tuple[int, int]]] = {}
        self._end = 0

    def put(self, key: tuple[int, int], blk: np.ndarray) -> None:
        if self._file is None:
            self._mem[key] = blk
            return
        if key not in self._where:
            self._where[key] = (self._end, blk.shape)
            self._end += blk.nbytes
        raw = np.asfortranarray(blk).T.reshape(-1).view(np.uint8)  # column-major bytes
        if os.pwrite(self._file.fileno(), raw, self._where[key][0]) != raw.size:
            raise OSError("short write to the factorisation's scratch file")

    def get(self, key: tuple[int, int]) -> np.ndarray:
        if self._file is None:
            return self._mem.pop(key)
        offset, shape = self._where[key]
        blk = np.empty(shape, order="F")
        raw = blk.T.reshape(-1).view(np.uint8)  # a view: the read fills blk
        if os.preadv(self._file.fileno(), [raw], offset) != raw.size:
            raise OSError("short read from the factorisation's scratch file")
        return blk

    def close(self) -> None:
        self._mem.clear()
        if self._file is not None:
            self._file.close()


def _cholesky_packed(
    parts: tuple, perm: np.ndarray, offs: np.ndarray, out: np.ndarray, *, spill: bool = False
) -> None:
    """Upper Cholesky factor of ``P[perm][:, perm]`` into packed float32, where
    ``P = c (Q + U diag(s) U^T + d I)`` (:meth:`faultbed.models.rls.RLSHead.scaled_parts`).

    Blocked and right-looking, so that each finished block row goes to ``out`` and
    its float64 storage is released: the work space starts at about 9/16 of a full
    k x k float64 matrix and shrinks, while every operation is a level-3 BLAS/LAPACK
    call. With ``spill`` the blocks wait in a temporary file and only the current
    block row and one block are in memory; the operations and their order are the
    same, so is the factor.
    """
    Q, c, U, s, d = parts
    c = float(c)
    Us = np.ascontiguousarray(U[perm])  # waiting terms, rows in the factor's order
    k = perm.shape[0]
    edges = np.linspace(0, k, min(_BLOCKS, k) + 1).astype(np.int64)
    n = edges.size - 1
    S = _Blocks(spill)
    try:
        for i in range(n):
            for j in range(i, n):
                blk = np.empty((edges[i + 1] - edges[i], edges[j + 1] - edges[j]), order="F")
                _gather_block(Q, c, perm, edges[i], edges[j], blk)
                if Us.shape[1]:
                    a, b = Us[edges[i] : edges[i + 1]], Us[edges[j] : edges[j + 1]]
                    blk += c * ((a * s) @ b.T)
                if i == j and d:
                    np.einsum("ii->i", blk)[:] += c * d
                S.put((i, j), blk)
                del blk
        for i in range(n):
            Rii, info = lapack.dpotrf(S.get((i, i)), lower=0, clean=0, overwrite_a=1)
            if info != 0:
                raise ValueError(f"P is not positive definite (leading minor {edges[i] + info})")
            _pack_block(Rii, edges[i], edges[i], offs, out, True)
            row = {}
            for j in range(i + 1, n):
                row[j] = blas.dtrsm(
                    1.0, Rii, S.get((i, j)), side=0, lower=0, trans_a=1, overwrite_b=1
                )
                _pack_block(row[j], edges[i], edges[j], offs, out, False)
            for j in range(i + 1, n):
                S.put(
                    (j, j),
                    blas.dsyrk(
                        -1.0, row[j], beta=1.0, c=S.get((j, j)), trans=1, lower=0, overwrite_c=1
                    ),
                )
                for m in range(j + 1, n):
                    S.put(
                        (j, m),
                        blas.dgemm(
                            -1.0,
                            row[j],
                            row[m],
                            beta=1.0,
                            c=S.get((j, m)),
                            trans_a=1,
                            overwrite_c=1,
                        ),
                    )
            del row, Rii
    finally:
        S.close()


@njit(cache=True)
def _gather_block(Q, c, perm, r0, c0, out):
    """``out[a, b] = c * P[perm[r0 + a], perm[c0 + b]]``, from Q's upper triangle."""
    for b in range(out.shape[1]):
        pb = perm[c0 + b]
        for a in range(out.shape[0]):
            pa = perm[r0 + a]
            out[a, b] = c * (Q[pa, pb] if pa <= pb else Q[pb, pa])


@njit(cache=True)
def _pack_block(B, r0, c0, offs, out, diagonal):
    """Block ``B`` of R at (r0, c0) into the packed columns (upper part only on the
    diagonal blocks)."""
    for b in range(B.shape[1]):
        o = offs[c0 + b] + r0
        rows = min(B.shape[0], b + 1) if diagonal else B.shape[0]
        for a in range(rows):
            out[o + a] = np.float32(B[a, b])


@njit(cache=True)
def _score(x, w):
    """(x^T w, whether every x is finite)."""
    s = 0.0
    ok = True
    for j in range(x.shape[0]):
        ok &= np.isfinite(x[j])
        s += x[j] * w[j]
    return s, ok


@njit(cache=True)
def _advance(R, offs, perm, x, w, xprev, z, counts, nzbuf, dbuf, dz):
    """Move ``z = R x`` from the previous x to this one.

    Returns ``(||z||^2, ||x||^2, x^T w, ok)``; with a non-finite x nothing changes
    and ``ok`` is False. The step's increment ``R[:, J] d`` is summed in float32
    (R's own precision) and added to ``z``, which stays float64: float32 rounding
    enters through the small increments only (and ``z`` is rebuilt now and then).
    """
    k = perm.shape[0]
    score, ok = _score(x, w)
    if not ok:
        return 0.0, 0.0, score, False
    m = 0
    xx = 0.0
    for j in range(k):
        v = x[perm[j]]
        xx += v * v
        d = v - xprev[j]
        if d != 0.0:
            xprev[j] = v
            nzbuf[m] = j
            dbuf[m] = np.float32(d)
            counts[perm[j]] += 1
            m += 1
    top = nzbuf[m - 1] + 1 if m else 0  # nzbuf is increasing: the longest column
    for i in range(top):
        dz[i] = np.float32(0.0)
    # Four columns per pass over dz: a quarter of its loads and stores.
    q = 0
    while q + 4 <= m:
        j0, j1, j2, j3 = nzbuf[q], nzbuf[q + 1], nzbuf[q + 2], nzbuf[q + 3]
        a0, a1, a2, a3 = dbuf[q], dbuf[q + 1], dbuf[q + 2], dbuf[q + 3]
        s0 = R[offs[j0] : offs[j0] + j0 + 1]
        s1 = R[offs[j1] : offs[j1] + j1 + 1]
        s2 = R[offs[j2] : offs[j2] + j2 + 1]
        s3 = R[offs[j3] : offs[j3] + j3 + 1]
        for i in range(j0 + 1):
            dz[i] += a0 * s0[i] + a1 * s1[i] + a2 * s2[i] + a3 * s3[i]
        for i in range(j0 + 1, j1 + 1):
            dz[i] += a1 * s1[i] + a2 * s2[i] + a3 * s3[i]
        for i in range(j1 + 1, j2 + 1):
            dz[i] += a2 * s2[i] + a3 * s3[i]
        for i in range(j2 + 1, j3 + 1):
            dz[i] += a3 * s3[i]
        q += 4
    while q < m:
        j, a = nzbuf[q], dbuf[q]
        s = R[offs[j] : offs[j] + j + 1]
        for i in range(j + 1):
            dz[i] += a * s[i]
        q += 1
    for i in range(top):
        z[i] += np.float64(dz[i])
    zz = 0.0
    for i in range(k):
        zz += z[i] * z[i]
    return zz, xx, score, True
