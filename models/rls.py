"""The Student's head: recursive least squares with forgetting, kept bounded.

docs/method.md, step 6. For features x (k,) and a target y, one update is
exactly::

    e     = y - x^T w                  (a priori error)
    g     = P x / (lam + x^T P x)
    w     = w + g e
    P     = (P - g x^T P) / lam

followed by the two documented additions below. ``predict(x) = x^T w`` and
``uncertainty(x) = sigma2 * x^T P x``.

Noise variance ``sigma2``: after each update, with the a posteriori error
``r = y - x^T w`` (w already updated), ``sigma2 = beta * sigma2 + (1 - beta) * r**2``
(an exponentially weighted mean of squared a posteriori errors, factor ``beta``;
it starts from the ridge's training residual variance, see :mod:`faultbed.models.student`).

Boundedness (the remedy). With lam < 1 and features that do not excite every
direction, ``P`` grows by 1/lam per update in the directions never seen, without
bound. After each update we regularise towards the prior::

    P = (1 - eta) * P + eta * p0 * I,   eta = kappa * (1 - lam) / (kappa - lam)

where ``p0`` is the prior variance (``1 / alpha`` of the ridge, the value the
initial ``P`` has in directions the training data never excited) and ``kappa > 1``
is how far above the prior an unexcited direction may grow. ``eta`` is chosen so
that ``kappa * p0`` is the fixed point of the growth, hence, whenever the initial
``P <= kappa * p0 * I`` (true for a ridge initialisation), for ever after::

    eta * p0 * I  <=  P  <=  kappa * p0 * I

so P stays symmetric positive definite with condition number at most
``(kappa - lam) / (1 - lam)`` (about 900 at the defaults) and trace at most
``k * kappa * p0``. Directions that updates excite keep a small P; the others rise
towards ``kappa * p0``. The price: every update adds ``eta * p0 * I`` to P, so the
uncertainty of a *familiar* window (one the training data made certain) rises with
each answer too, whatever direction the answer was about.

Three variants of the forgetting, one option (``variant``):

``paper``
    plain RLS with forgetting factor lam, exactly the equations above (eta = 0):
    every direction of P grows by 1/lam per update, so P is unbounded over an
    unbounded number of updates.
``bounded``
    the pull towards the prior above (``kappa``).
``directional``
    forgetting only along the direction the update excites (Bittanti, Bolzern and
    Campi, "Convergence and exponential convergence of identification algorithms
    with directional forgetting factor", Automatica 1990). With ``s = x^T P x``::

        eps = lam - (1 - lam) / s
        w   = w + P x e / (lam (1 + s))
        P   = P - P x x^T P / (1 / eps + s)

    P changes only along ``P x``: a window P-orthogonal to every answered one keeps
    its uncertainty exactly, directions the data never excited never grow, and P
    stays positive definite (``1 + eps s = lam (1 + s) > 0``). Along a direction
    answered again and again ``s`` tends to ``(1 - lam) / lam``, from either side,
    which is how it forgets: information along ``x`` beyond that level is
    discounted, and the direction grows back to that level when it had less.

Cost. ``P`` is kept as ``c * (Q + U S U^T + d I)``: only the upper triangle of ``Q``
is stored and read; the update's rank-one downdates wait as columns of ``U``
(weights ``S``) and are applied to ``Q`` eight at a time (one ``dsyrk``), and the
pull towards the prior waits in the scalar ``d``. One update is then one ``dsymv``
(``Q x``, reading half of Q) and O(k) work; every eighth one also writes Q once. At
k = 2,000 that halves the memory traffic of a ``dsymv`` + ``dsyr`` per update (the
update is memory bound). ``c`` (the 1/lam scalings) is folded in when it leaves
[1e-8, 1e8]. The waiting terms are applied at fixed update counts (and on saving),
so two heads given the same updates hold the same bits.

Examples
--------
>>> import numpy as np
>>> h = RLSHead(np.zeros(2), np.eye(2), lam=0.99, sigma2=1.0, beta=0.9)
>>> change = h.update(np.array([1.0, 0.0]), 2.0)  # how P moved, for a tracker
>>> round(h.predict(np.array([1.0, 0.0])), 4), h.is_bounded
(1.005, True)
"""

from __future__ import annotations

import mmap
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import blas, lapack

__all__ = ["VARIANTS", "RLSHead", "RankOneChange", "SymmetricRows", "rls_update_numpy"]

#: the forgetting variants (module notes), in the order of their code in ``rls.scalars``
VARIANTS = ("paper", "bounded", "directional")

_FOLD_LO, _FOLD_HI = 1e-8, 1e8
_DEFER = 8  # rank-one downdates kept aside before one rank-8 update of Q


class RankOneChange(NamedTuple):
    """How one update moved P: ``P_new = f * (P - h h^T / den) + b * I``.

    ``h = P x`` with the P before the update, ``den = lam + x^T P x``,
    ``f = (1 - eta) / lam`` and ``b = eta * p0`` (the pull towards the prior).
    """

    h: np.ndarray
    den: float
    f: float
    b: float


class _hybridmethod:
    """A method that receives the instance when called on one, else the class."""

    def __init__(self, func):
        self.func = func
        self.__doc__ = func.__doc__

    def __get__(self, obj, objtype=None):
        owner = objtype if obj is None else obj
        return lambda *args, **kwargs: self.func(owner, *args, **kwargs)


class RLSHead:
    """Linear head with an RLS update (see the module notes for the equations).

    Parameters
    ----------
    w : (k,) array
        Initial weights.
    P : (k, k) array
        Initial inverse information matrix, symmetric positive definite.
    lam : float
        Forgetting factor in (0, 1].
    sigma2 : float
        Initial noise variance (>= 0).
    beta : float
        EWMA factor of ``sigma2`` in [0, 1).
    p0 : float, optional
        Prior variance for the remedy; default the largest diagonal entry of ``P``.
    kappa : float or None
        Growth bound of the ``bounded`` remedy (> 1); None disables it.
    variant : str, optional
        ``paper``, ``bounded`` or ``directional`` (module notes); by default
        ``bounded`` when ``kappa`` is given, else ``paper``. ``kappa`` is ignored
        (set to None) unless the variant is ``bounded``.
    """

    def __init__(
        self,
        w: np.ndarray,
        P: np.ndarray,
        lam: float = 0.99,
        sigma2: float = 1.0,
        beta: float = 0.99,
        *,
        p0: float | None = None,
        kappa: float | None = 10.0,
        variant: str | None = None,
        _take: bool = False,
    ):
        w = np.array(w, dtype=np.float64).reshape(-1)
        P = np.asarray(P, dtype=np.float64)
        k = w.shape[0]
        if P.shape != (k, k):
            raise ValueError(f"P must have shape ({k}, {k}) to match w, got {P.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(P))):
            raise ValueError("w and P must be finite")
        if not 0.0 < lam <= 1.0:
            raise ValueError(f"lam must lie in (0, 1], got {lam}")
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"beta must lie in [0, 1), got {beta}")
        if not (np.isfinite(sigma2) and sigma2 >= 0.0):
            raise ValueError(f"sigma2 must be finite and >= 0, got {sigma2}")
        if variant is None:
            variant = "paper" if kappa is None else "bounded"
        if variant not in VARIANTS:
            raise ValueError(f"unknown RLS variant {variant!r} (expected one of {VARIANTS})")
        if variant != "bounded":
            kappa = None
        elif kappa is None:
            raise ValueError("the bounded RLS variant needs kappa > 1")
        if kappa is not None and not (np.isfinite(kappa) and kappa > 1.0):
            raise ValueError(f"kappa must be finite and > 1 (or None), got {kappa}")
        p0 = float(np.max(np.diag(P))) if p0 is None else float(p0)
        if not (np.isfinite(p0) and p0 > 0.0):
            raise ValueError(f"p0 must be finite and > 0, got {p0}")
        self.w = w
        # Upper triangle in column-major order: what dsymv/dsyr read in place. A C-order
        # array handed over (``_take``) is read as its transpose, as it always was.
        self._Q = _upper_triangle(P.T if _take and P.flags.c_contiguous else P)
        self._c = 1.0
        self._U = np.zeros((k, _DEFER), order="F")  # waiting downdates, columns
        self._s = np.zeros(_DEFER)  # their weights (in Q units)
        self._r = 0  # how many wait
        self._d = 0.0  # waiting pull towards the prior (in Q units)
        self.lam = float(lam)
        self.beta = float(beta)
        self.sigma2 = float(sigma2)
        self.p0 = p0
        self.kappa = None if kappa is None else float(kappa)
        self.variant = variant
        self.n_updates = 0
        self._P_full: np.ndarray | None = None

    @classmethod
    def from_prior(
        cls,
        k: int,
        lam: float = 0.99,
        *,
        p0: float = 1.0,
        sigma2: float = 1.0,
        beta: float = 0.99,
        kappa: float | None = 10.0,
        variant: str | None = None,
    ) -> RLSHead:
        """A head knowing nothing yet: ``w = 0``, ``P = p0 * I``."""
        if int(k) != k or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k}")
        return cls(
            np.zeros(int(k)),
            p0 * np.eye(int(k)),
            lam,
            sigma2,
            beta,
            p0=p0,
            kappa=kappa,
            variant=variant,
        )

    def with_variant(self, variant: str, kappa: float = 10.0) -> RLSHead:
        """An independent copy of this head that forgets by ``variant`` from now on.

        Same w, P, sigma2 and counters; ``kappa`` is used by ``bounded`` only.
        """
        self._fold()
        new = RLSHead(
            self.w,
            _symmetric_copy(self._Q),
            self.lam,
            self.sigma2,
            self.beta,
            p0=self.p0,
            kappa=kappa if variant == "bounded" else None,
            variant=variant,
        )
        new.n_updates = self.n_updates
        return new

    # ------------------------------------------------------------------ properties
    @property
    def k(self) -> int:
        """Number of features."""
        return self.w.shape[0]

    @property
    def eta(self) -> float:
        """Weight of the pull towards the prior per update (0 when disabled)."""
        if self.kappa is None:
            return 0.0
        return self.kappa * (1.0 - self.lam) / (self.kappa - self.lam)

    @property
    def P(self) -> np.ndarray:
        """The current P, full and symmetric (k, k), read-only.

        Built once after each update (O(k^2)) and cached, so batch evaluation of
        frozen steps may read it as often as it likes.
        """
        if self._P_full is None:
            P = _symmetric_copy(self._Q)
            if self._r:
                # In place on the column-major view (the term is symmetric): no k x k
                # temporary.
                U = self._U[:, : self._r]
                blas.dgemm(
                    1.0, U * self._s[: self._r], U, beta=1.0, c=P.T, trans_b=1, overwrite_c=1
                )
            if self._d:
                np.einsum("ii->i", P)[:] += self._d
            if self._c != 1.0:
                P *= self._c
            P.flags.writeable = False
            self._P_full = P
        return self._P_full

    def scaled_parts(self) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, float]:
        """``(Q, c, U, s, d)`` with ``P = c (Q + U diag(s) U^T + d I)``.

        Only Q's upper triangle is meaningful. Q and U are the head's own storage:
        read them, never write them.
        """
        r = self._r
        return self._Q, self._c, self._U[:, :r], self._s[:r], self._d

    @property
    def trace(self) -> float:
        """trace(P), in O(k)."""
        r = self._r
        low = float(np.sum(self._s[:r] * np.einsum("ij,ij->j", self._U[:, :r], self._U[:, :r])))
        return float(self._c * (np.trace(self._Q) + low + self.k * self._d))

    @property
    def bounds(self) -> tuple[float, float] | None:
        """(lower, upper) eigenvalue bounds the remedy guarantees, or None if disabled."""
        if self.kappa is None:
            return None
        return self.eta * self.p0, self.kappa * self.p0

    @property
    def is_bounded(self) -> bool:
        """Whether P stays bounded however many updates come (``bounded`` and
        ``directional``; plain ``paper`` RLS grows without bound)."""
        return self.variant != "paper"

    # ------------------------------------------------------------------ inference
    def _vec(self, x: np.ndarray) -> np.ndarray:
        v = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
        if v.shape[0] != self.k:
            raise ValueError(f"expected {self.k} features, got {v.shape[0]}")
        return v

    def predict(self, x: np.ndarray) -> float:
        """Score ``x^T w`` of one feature vector."""
        return float(self._vec(x) @ self.w)

    def _qx(self, v: np.ndarray) -> np.ndarray:
        """``(Q + U S U^T + d I) v``: one dsymv and O(k) for the waiting terms."""
        u = blas.dsymv(1.0, self._Q, v, lower=0)
        if self._r:
            U = self._U[:, : self._r]
            u += U @ (self._s[: self._r] * (v @ U))
        if self._d:
            u += self._d * v
        return u

    def times(self, x: np.ndarray) -> np.ndarray:
        """``P x`` of one feature vector with the current state (one dsymv, no copy of P)."""
        return self._c * self._qx(self._vec(x))

    def uncertainty(self, x: np.ndarray) -> float:
        """``sigma2 * x^T P x`` of one feature vector (one dsymv)."""
        v = self._vec(x)
        return float(self.sigma2 * self._c * (v @ self._qx(v)))

    def predict_many(self, X: np.ndarray) -> np.ndarray:
        """Scores of a (n, k) batch."""
        return np.asarray(X, dtype=np.float64) @ self.w

    def uncertainty_many(self, X: np.ndarray) -> np.ndarray:
        """Uncertainties of a (n, k) batch with the current state.

        One ``dsymm`` on the stored upper triangle (no full copy of P is built).
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.k:
            raise ValueError(f"expected a (n, {self.k}) batch, got {X.shape}")
        if X.shape[0] == 0:
            return np.zeros(0)
        Xt = np.asfortranarray(X.T)  # a view when X is C-ordered
        QXt = blas.dsymm(1.0, self._Q, Xt, side=0, lower=0)  # (k, n) = Q X^T
        if self._r:
            U = self._U[:, : self._r]
            QXt += U @ (self._s[: self._r, None] * (U.T @ Xt))
        if self._d:
            QXt += self._d * Xt
        return (self.sigma2 * self._c) * np.einsum("ij,ij->j", QXt, Xt)

    def __deepcopy__(self, memo: dict) -> RLSHead:
        """An independent head; Q stays column-major, as BLAS updates it in place."""
        new = object.__new__(RLSHead)
        memo[id(self)] = new
        for name, value in self.__dict__.items():
            if name == "_Q":
                value = _upper_triangle(value)
            elif name == "_U":  # column-major, as BLAS reads it
                value = np.array(value, order="F")
            elif name == "_P_full":
                value = None
            elif isinstance(value, np.ndarray):
                value = value.copy()
            new.__dict__[name] = value
        return new

    def copy(self) -> RLSHead:
        """An independent copy (same as ``copy.deepcopy``)."""
        import copy

        return copy.deepcopy(self)

    # ------------------------------------------------------------------ update
    def update(self, x: np.ndarray, y: float) -> RankOneChange:
        """One RLS step towards target ``y`` for features ``x`` (module notes).

        Returns how P moved (:class:`RankOneChange`), for whoever tracks P.
        """
        v = self._vec(x)
        y = float(y)
        if not (np.isfinite(y) and np.all(np.isfinite(v))):
            raise ValueError("update needs finite features and target")
        c, lam = self._c, self.lam
        self._P_full = None
        u = self._qx(v)  # P x = c u
        sx = c * float(v @ u)  # x^T P x
        e = y - float(v @ self.w)
        c_before = c  # P x = c u with the c before this update
        if self.variant == "directional":
            eps = lam - (1.0 - lam) / sx if sx > 0.0 else lam
            self.w += (c * e / (lam * (1.0 + sx))) * u
            # P - eps P x x^T P / (1 + eps s); 1 + eps s = lam (1 + s) > 0.
            den = (1.0 + eps * sx) / eps if eps != 0.0 else np.inf
            f, b = 1.0, 0.0
        else:
            den = lam + sx
            self.w += (c * e / den) * u
            eta = self.eta
            f, b = (1.0 - eta) / lam, eta * self.p0
        if np.isfinite(den):
            # P - P x x^T P / den = c (Q - (c / den) u u^T): the rank-one term waits in U.
            self._U[:, self._r] = u
            self._s[self._r] = -c / den
            self._r += 1
        c *= f
        if b:
            self._d += b / c  # the pull: P += eta p0 I
        self._c = c
        if self._r == _DEFER:
            self._apply_waiting()
        if not _FOLD_LO <= c <= _FOLD_HI:
            self._fold()
        r = y - float(v @ self.w)
        self.sigma2 = self.beta * self.sigma2 + (1.0 - self.beta) * r * r
        self.n_updates += 1
        return RankOneChange(c_before * u, den, f, b)

    def _apply_waiting(self) -> None:
        """Apply the waiting downdates and pull to Q (one dsyrk, one diagonal pass)."""
        r = self._r
        if r:
            # Weights -c / den: negative for the paper and bounded variants (den =
            # lam + x^T P x > 0), either sign for the directional one. Q += sign V V^T.
            sv = self._s[:r]
            for sign, m in ((-1.0, sv < 0), (1.0, sv > 0)):
                if m.any():
                    V = np.asfortranarray(self._U[:, :r][:, m] * np.sqrt(np.abs(sv[m])))
                    blas.dsyrk(sign, V, beta=1.0, c=self._Q, trans=0, lower=0, overwrite_c=1)
            self._r = 0
        if self._d:
            # A fresh diagonal view each time (a stored one would not survive a copy).
            np.einsum("ii->i", self._Q)[:] += self._d
            self._d = 0.0

    def _fold(self) -> None:
        """Apply what waits and multiply c into Q (rare: when c leaves [1e-8, 1e8],
        or before saving)."""
        self._apply_waiting()
        if self._c != 1.0:
            _scale_upper(self._Q, self._c)
            self._c = 1.0

    def settle(self) -> None:
        """Apply the deferred updates and fold the internal scale now, as
        :meth:`to_arrays` does first.

        When that happens moves the head's last bits, so a caller that may checkpoint
        at chosen points (an evaluation's mission seams) settles at every such point,
        whether it checkpoints there or not: a run with checkpoints and one without
        then carry the same bits.
        """
        self._fold()

    # ------------------------------------------------------------------ storage
    def to_arrays(self, prefix: str = "rls.", *, copy: bool = True) -> dict[str, Any]:
        """Arrays that restore this head exactly (P full and symmetric, float64).

        The internal scale is folded first, so the saved head and this one carry the
        same state bit for bit from here on. ``copy=False`` gives P as
        :class:`SymmetricRows`, a view that makes its rows a block at a time (valid
        until the head changes; ``np.asarray`` of it is the full copy): what a
        checkpoint writes without holding a second k x k array.
        """
        self._fold()
        return {
            prefix + "w": self.w.copy(),
            prefix + "P": _symmetric_copy(self._Q) if copy else SymmetricRows(self._Q),
            prefix + "scalars": np.array(
                [
                    self.lam,
                    self.sigma2,
                    self.beta,
                    self.p0,
                    np.nan if self.kappa is None else self.kappa,
                    float(self.n_updates),
                    float(VARIANTS.index(self.variant)),
                ],
                dtype=np.float64,
            ),
        }

    @_hybridmethod
    def from_arrays(
        owner, arrays: dict[str, np.ndarray], prefix: str = "rls.", *, take: bool = False
    ) -> RLSHead:
        """Restore from :meth:`to_arrays` output; raises ValueError on bad content.

        ``RLSHead.from_arrays(d)`` returns a new head; ``head.from_arrays(d)`` restores
        ``head`` itself in place (and returns it), which is how a checkpoint is
        resumed while other objects hold the head. ``take=True`` lets the head use the
        given P array as its own storage (no copy; the caller must not use it again).
        """
        for name, ndim in (("w", 1), ("P", 2), ("scalars", 1)):
            key = prefix + name
            if key not in arrays:
                raise ValueError(f"missing array {key!r}")
            a = np.asarray(arrays[key])
            if a.dtype != np.float64 or a.ndim != ndim:
                raise ValueError(f"array {key!r} must be {ndim}-D float64")
        w = np.asarray(arrays[prefix + "w"])
        P = np.asarray(arrays[prefix + "P"])
        s = np.asarray(arrays[prefix + "scalars"])
        if s.shape not in ((6,), (7,)):
            raise ValueError(f"array {prefix + 'scalars'!r} must hold 7 values")
        if P.shape != (w.shape[0], w.shape[0]):
            raise ValueError(
                f"array {prefix + 'P'!r} has shape {P.shape}, expected {(w.shape[0],) * 2}"
            )
        for name, a in (("w", w), ("P", P)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"array {prefix + name!r} holds non-finite values")
        _check_spd(P, prefix + "P")
        lam, sigma2, beta, p0, kappa, n = (float(v) for v in s[:6])
        if not (np.isfinite(n) and n >= 0 and n == int(n)):
            raise ValueError(f"array {prefix + 'scalars'!r}: n_updates must be an integer >= 0")
        kappa_ = None if np.isnan(kappa) else kappa
        # Six values: a head saved before the variants existed (kappa decides).
        code = s[6] if s.shape == (7,) else (0.0 if kappa_ is None else 1.0)
        if code not in (0.0, 1.0, 2.0):
            raise ValueError(f"array {prefix + 'scalars'!r}: unknown RLS variant code {code}")
        try:
            head = RLSHead(
                w,
                P,
                lam,
                sigma2,
                beta,
                p0=p0,
                kappa=kappa_,
                variant=VARIANTS[int(code)],
                _take=take,
            )
        except ValueError as exc:
            raise ValueError(f"array {prefix + 'scalars'!r}: {exc}") from None
        head.n_updates = int(n)
        if isinstance(owner, RLSHead):
            owner.__dict__.update(head.__dict__)
            return owner
        return head


def _check_spd(P: np.ndarray, name: str) -> None:
    """Refuse a P that is not symmetric positive definite (a stored head always is).

    One packed Cholesky factorisation (LAPACK ``dpptrf``) of the upper triangle, paid
    once per load, never per update. Packed and checked row block by row block, it
    needs k (k + 1) / 2 floats of work space (16 MB at k = 2,000) instead of the two
    or three full k x k temporaries a dense check would allocate: the online process
    loads its Student within the same memory budget as it runs.
    """
    k = P.shape[0]
    if k == 0:
        raise ValueError(f"array {name!r} is empty")
    scale = float(np.max(np.abs(np.diag(P)))) if k else 0.0
    for a in range(0, k, 256):  # symmetry, a block of rows at a time
        blk = P[a : a + 256]
        off = float(np.max(np.abs(blk - P[:, a : a + 256].T)))
        scale = max(scale, float(np.max(np.abs(blk))))
        if off > 1e-12 * scale and off > 0.0:
            raise ValueError(f"array {name!r} is not symmetric")
    # Upper triangle, column-major packed: column j holds rows 0..j.
    ap = np.empty(k * (k + 1) // 2)
    pos = 0
    for j in range(k):
        ap[pos : pos + j + 1] = P[: j + 1, j]
        pos += j + 1
    _, info = lapack.dpptrf(k, ap, lower=0, overwrite_ap=1)
    if info != 0:
        raise ValueError(f"array {name!r} is not positive definite")


def _upper_triangle(P: np.ndarray) -> np.ndarray:
    """A column-major k x k array holding the upper triangle of ``P``.

    Its storage is a fresh anonymous mapping whose lower triangle is never written:
    every BLAS and LAPACK call on Q is told ``uplo = 'U'``, and nothing else reads
    below the diagonal, so the pages wholly below it are never made resident (about
    10 MB of the 33 MB of a 2,000-feature head; the online process has a memory
    budget). They read as zero.
    """
    k = P.shape[0]
    if k == 0:
        return np.zeros((0, 0), order="F")
    # Private: a read of an untouched page maps the kernel's zero page (a shared
    # anonymous mapping would allocate it).
    buf = mmap.mmap(-1, 8 * k * k, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    Q = np.frombuffer(buf, dtype=np.float64).reshape((k, k), order="F")
    for j in range(k):
        Q[: j + 1, j] = P[: j + 1, j]
    return Q


def _scale_upper(Q: np.ndarray, c: float) -> None:
    """``Q *= c`` on the upper triangle only (see :func:`_upper_triangle`)."""
    for j in range(Q.shape[0]):
        Q[: j + 1, j] *= c


class SymmetricRows:
    """The full symmetric P of an upper triangle ``Q``, row block by row block.

    ``row_blocks()`` yields C-order blocks of rows, so P can be written out in 8 k
    ``rows`` bytes of work space instead of a k x k copy; the bytes are those of
    ``np.asarray(self)``, the full copy. A view: valid while ``Q`` is unchanged.
    """

    def __init__(self, Q: np.ndarray):
        self._Q = Q
        self.shape: tuple[int, ...] = Q.shape
        self.dtype: np.dtype = Q.dtype

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        P = _symmetric_copy(self._Q)
        return P if dtype is None else P.astype(dtype, copy=False)

    def row_blocks(self, rows: int = 256) -> Iterator[np.ndarray]:
        """Rows ``a`` to ``a + rows - 1`` of P, for a = 0, rows, 2 rows, ..."""
        Q, k = self._Q, self.shape[0]
        for a in range(0, k, rows):
            b = min(k, a + rows)
            block = np.array(Q[a:b], order="C")
            for i in range(a, b):  # left of the diagonal, from the column above it
                block[i - a, :i] = Q[:i, i]
            yield block


def _symmetric_copy(Q: np.ndarray) -> np.ndarray:
    """A full symmetric C-order copy of Q's upper triangle (one k x k allocation)."""
    k = Q.shape[0]
    P = np.array(Q, order="C")
    for i in range(1, k):  # row i, left of the diagonal, from column i above it
        P[i, :i] = P[:i, i]
    return P


def rls_update_numpy(w: np.ndarray, P: np.ndarray, x: np.ndarray, y: float, lam: float) -> None:
    """The plain update on a full P, in place: the reference and the speed baseline.

    Exactly the equations of docs/method.md (step 6), ``P -= outer(g, P x); P /= lam``, no remedy.
    """
    Px = P @ x
    g = Px / (lam + float(x @ Px))
    w += g * (float(y) - float(x @ w))
    P -= np.outer(g, Px)
    P /= lam
