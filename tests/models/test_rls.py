"""RLS head: exact against closed-form weighted least squares, fast against plain
numpy, and bounded over a million steps."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.models.rls import VARIANTS, RLSHead, rls_update_numpy


def _ewls(X, y, lam, w0, P0):
    """Closed form: argmin sum_i lam^(n-1-i) (y_i - x_i w)^2 + lam^n (w - w0) P0^-1 (w - w0)."""
    n = X.shape[0]
    a = lam ** (n - 1 - np.arange(n))
    R0 = np.linalg.inv(P0)
    A = lam**n * R0 + (X * a[:, None]).T @ X
    b = lam**n * R0 @ w0 + (X * a[:, None]).T @ y
    return np.linalg.solve(A, b), np.linalg.inv(A)


@pytest.mark.parametrize("lam", [1.0, 0.99, 0.9])
def test_plain_update_is_exponentially_weighted_least_squares(lam):
    rng = np.random.default_rng(0)
    k, n = 15, 1500
    X = rng.normal(size=(n, k))
    y = X @ rng.normal(size=k) + 0.3 * rng.normal(size=n)
    w0, P0 = rng.normal(size=k), 3.0 * np.eye(k)
    h = RLSHead(w0, P0, lam, sigma2=1.0, beta=0.9, kappa=None)
    for x, t in zip(X, y, strict=True):
        h.update(x, t)
    w, P = _ewls(X, y, lam, w0, P0)
    np.testing.assert_allclose(h.w, w, rtol=0, atol=1e-8)
    np.testing.assert_allclose(h.P, P, rtol=1e-7, atol=1e-12)
    assert h.n_updates == n


def test_fast_update_is_exact_through_folds_where_plain_numpy_drifts():
    # lam = 0.9 makes the internal scale c grow by 1/0.9 per step: it is folded into
    # Q (when it passes 1e8, every ~175 steps) twice along the way.
    rng = np.random.default_rng(1)
    k = 8
    M = rng.normal(size=(k, k))
    P0 = M @ M.T / k + np.eye(k)
    w0 = rng.normal(size=k)
    h = RLSHead(w0, P0, 0.9, sigma2=0.5, beta=0.8, kappa=None)
    w, P = w0.copy(), P0.copy()
    X, y = rng.normal(size=(400, k)), rng.normal(size=400)
    scales = []
    for i, (x, t) in enumerate(zip(X, y, strict=True)):
        h.update(x, t)
        rls_update_numpy(w, P, x, t, 0.9)
        scales.append(h._c)
        if i == 99:  # same equations: equal while the plain form is still accurate
            np.testing.assert_allclose(h.w, w, rtol=0, atol=1e-9)
            np.testing.assert_allclose(h.P, P, rtol=1e-8)
    assert max(scales) <= 1e8 and scales.count(1.0) >= 2
    w_ref, P_ref = _ewls(X, y, 0.9, w0, P0)
    np.testing.assert_allclose(h.w, w_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.P, P_ref, rtol=1e-8)
    # The plain form loses P's symmetry and its error grows by 1/lam per step.
    assert np.abs(w - w_ref).max() > 1e3 * np.abs(h.w - w_ref).max()


def test_sigma2_is_an_ewma_of_the_a_posteriori_error():
    h = RLSHead(np.zeros(2), np.eye(2), lam=0.9, sigma2=2.0, beta=0.7)
    x = np.array([1.0, 2.0])
    h.update(x, 3.0)
    r = 3.0 - x @ h.w
    assert h.sigma2 == pytest.approx(0.7 * 2.0 + 0.3 * r * r, rel=1e-12)
    v = np.array([0.5, -1.0])
    assert h.uncertainty(v) == pytest.approx(h.sigma2 * v @ h.P @ v, rel=1e-12)
    X = np.stack([x, v])
    np.testing.assert_allclose(h.uncertainty_many(X), [h.uncertainty(x), h.uncertainty(v)])
    np.testing.assert_allclose(h.predict_many(X), [h.predict(x), h.predict(v)])


def test_remedy_keeps_the_spectrum_within_its_bounds():
    rng = np.random.default_rng(2)
    k = 30
    h = RLSHead.from_prior(k, lam=0.95, p0=2.0, kappa=5.0)
    lo, hi = h.bounds
    # Features exciting only 3 directions: plain RLS would grow P by 1/0.95 per step.
    B = rng.normal(size=(3, k))
    for _ in range(3000):
        h.update(rng.normal(size=3) @ B, rng.normal())
    ev = np.linalg.eigvalsh(h.P)
    assert ev.min() >= lo * (1 - 1e-9) and ev.max() <= hi * (1 + 1e-9)
    assert ev.max() > 0.9 * hi  # the unexcited directions did rise to the bound
    plain = RLSHead.from_prior(k, lam=0.95, p0=2.0, kappa=None)
    for _ in range(600):
        plain.update(rng.normal(size=3) @ B, rng.normal())
    assert plain.trace > 1e12  # the failure the remedy exists for


def _soak(k: int, n_steps: int, every: int, seed: int) -> None:
    """A stream of MiniRocket-like features (values in [0, 1], many constant) with
    periodic faults; the head is updated every ``every`` steps (frozen between, as
    online), and checked along the way."""
    rng = np.random.default_rng(seed)
    const = (rng.random(k) < 0.3).astype(float)  # features that never move
    moving = rng.random(k) < 0.5
    B = rng.normal(size=(4, k)) * moving * 0.15
    faults = rng.normal(size=(3, k)) * moving * 0.3
    novel = np.zeros(k)
    novel[~moving] = 0.3 * rng.choice([-1.0, 1.0], size=int((~moving).sum()))
    head = RLSHead.from_prior(k, lam=0.99, p0=1.0, kappa=10.0)
    lo, hi = head.bounds
    n_upd = n_steps // every
    block = 10_000
    familiar = None
    for start in range(0, n_upd, block):
        m = min(block, n_upd - start)
        idx = start + np.arange(m)
        z = rng.normal(size=(m, 4))
        X = np.where(moving, 0.5, const) + z @ B
        # Faults: 5% of the stream, in episodes of 500 updates, one of three kinds.
        in_fault = (idx // 500) % 20 == 7
        kind = (idx // 10_000) % 3
        X[in_fault] += faults[kind[in_fault]]
        X = np.clip(X, 0.0, 1.0)
        y = in_fault.astype(float) * 3.0 + 0.1 * rng.normal(size=m)
        for x, t in zip(X, y, strict=True):
            head.update(x, t)
        P = head.P
        assert np.all(np.isfinite(P)) and np.all(np.isfinite(head.w))
        np.linalg.cholesky(P)  # symmetric (by construction) and positive definite
        assert head.trace <= k * hi * (1 + 1e-9)
        assert np.linalg.eigvalsh(P).min() >= lo * (1 - 1e-6)
        familiar = X[~in_fault][:100]
    fam = head.uncertainty_many(familiar).mean()
    nov = head.uncertainty_many(np.clip(familiar + novel, 0, 1)).mean()
    assert np.isfinite(head.sigma2) and head.sigma2 > 0
    assert nov > 10 * fam
    assert head.n_updates == n_upd


def test_bounded_over_a_million_steps():
    # 1,000,000 steps, an update every 10th (100,000 updates), k = 84.
    _soak(k=84, n_steps=1_000_000, every=10, seed=3)


@pytest.mark.slow
def test_bounded_over_a_million_steps_full_size():
    _soak(k=1933, n_steps=1_000_000, every=50, seed=4)


@pytest.mark.exact
def test_arrays_round_trip_bit_identical_and_in_place():
    rng = np.random.default_rng(5)
    h = RLSHead.from_prior(12, lam=0.97, p0=0.5)
    for _ in range(50):
        h.update(rng.random(12), rng.normal())
    a = h.to_arrays()
    g = RLSHead.from_arrays(a)
    b = g.to_arrays()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    x, t = rng.random(12), 0.7
    h.update(x, t)
    g.update(x, t)
    assert np.array_equal(h.w, g.w) and np.array_equal(h.P, g.P) and h.sigma2 == g.sigma2
    other = RLSHead.from_prior(12)
    assert other.from_arrays(a) is other  # restores in place
    np.testing.assert_array_equal(other.P, RLSHead.from_arrays(a).P)
    with pytest.raises(ValueError, match=r"rls\.P"):
        RLSHead.from_arrays({**a, "rls.P": a["rls.P"][:5]})
    with pytest.raises(ValueError, match=r"missing array 'rls\.w'"):
        RLSHead.from_arrays({k: v for k, v in a.items() if k != "rls.w"})


@pytest.mark.exact
def test_deepcopy_is_independent_and_updates_like_the_original():
    import copy

    rng = np.random.default_rng(8)
    k = 10
    h = RLSHead.from_prior(k, lam=0.95, p0=0.5, kappa=5.0)
    for _ in range(30):
        h.update(rng.random(k), rng.normal())
    ref = RLSHead.from_arrays(h.to_arrays())  # an independent rebuild (folds c first)
    h.P  # noqa: B018 (fills the cache, which the copy must not share)
    g = copy.deepcopy(h)
    X = rng.random((40, k))
    for i in range(40):
        g.update(X[i], float(i % 3))
        ref.update(X[i], float(i % 3))
    # The copy's prior pull reaches its own Q (a stale view would leave P unbounded).
    np.testing.assert_array_equal(g.P, ref.P)
    np.testing.assert_array_equal(g.w, ref.w)
    assert np.linalg.eigvalsh(g.P).min() >= 0.999 * h.bounds[0]
    assert not np.array_equal(h.P, g.P) and h.n_updates == 30
    # Batch uncertainty (no copy of P) equals the per-row one, for an old and new state.
    for head in (h, g):
        np.testing.assert_allclose(
            head.uncertainty_many(X), [head.uncertainty(v) for v in X], rtol=1e-12
        )
        np.testing.assert_allclose(
            head.uncertainty_many(X), head.sigma2 * np.einsum("ij,jk,ik->i", X, head.P, X)
        )
    assert head.uncertainty_many(X[:0]).shape == (0,)


def test_bad_arguments():
    with pytest.raises(ValueError, match="P must have shape"):
        RLSHead(np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match="lam"):
        RLSHead(np.zeros(2), np.eye(2), lam=1.5)
    with pytest.raises(ValueError, match="kappa"):
        RLSHead(np.zeros(2), np.eye(2), kappa=0.5)
    h = RLSHead.from_prior(2)
    with pytest.raises(ValueError, match="expected 2 features"):
        h.predict(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        h.update(np.array([np.nan, 0.0]), 1.0)
    assert h.n_updates == 0


@pytest.mark.exact
def test_waiting_downdates_are_read_exactly_and_reading_changes_nothing():
    # Downdates wait in U and are applied to Q every eighth update (module notes):
    # every read must include them, and reading must not change what follows.
    rng = np.random.default_rng(7)
    k = 12
    a = RLSHead.from_prior(k, lam=0.97, p0=2.0, kappa=10.0)
    b = a.copy()
    X = rng.normal(size=(21, k))
    for i, x in enumerate(X):
        a.update(x, 0.3 * i)
        b.update(x, 0.3 * i)
        P = np.asarray(a.P)  # only a is read
        assert a.uncertainty(x) == pytest.approx(a.sigma2 * x @ P @ x, rel=1e-12)
        want = a.sigma2 * np.einsum("ij,jk,ik->i", X, P, X)
        np.testing.assert_allclose(a.uncertainty_many(X), want, rtol=1e-12)
        assert a.trace == pytest.approx(np.trace(P), rel=1e-12)
    assert a._r == 21 % 8  # five downdates still wait at the end
    assert a.w.tobytes() == b.w.tobytes()
    assert np.asarray(a.P).tobytes() == np.asarray(b.P).tobytes()


def _dense_directional(w, P, x, y, lam):
    """Bittanti-Bolzern-Campi directional forgetting on a full P (the reference)."""
    s = float(x @ P @ x)
    eps = lam - (1.0 - lam) / s
    Px = P @ x
    w = w + Px * (y - float(x @ w)) / (lam * (1.0 + s))
    P = P - eps * np.outer(Px, Px) / (1.0 + eps * s)
    return w, P


def test_directional_variant_matches_the_dense_equations():
    rng = np.random.default_rng(3)
    k, lam = 10, 0.97
    A = rng.normal(size=(k, k))
    P0 = A @ A.T / k + 0.1 * np.eye(k)
    h = RLSHead(np.zeros(k), P0, lam, 1.0, 0.9, variant="directional")
    w, P = np.zeros(k), P0.copy()
    for _ in range(60):  # more than _DEFER: waiting terms of both signs are applied
        x = rng.normal(size=k) * (rng.random(k) < 0.4)
        x[0] += 1.0
        y = float(rng.normal())
        w, P = _dense_directional(w, P, x, y, lam)
        h.update(x, y)
    assert np.allclose(h.P, P, rtol=1e-10, atol=1e-12)
    assert np.allclose(h.w, w, rtol=1e-10, atol=1e-12)
    assert np.linalg.eigvalsh(h.P).min() > 0


def test_directional_variant_leaves_p_orthogonal_windows_alone_the_others_raise_them():
    rng = np.random.default_rng(4)
    k = 8
    # directions 5..7 were made certain by training (small P), the rest sit at the prior
    P0 = np.diag([1.0] * 5 + [1e-3] * 3)
    base = {v: RLSHead(np.zeros(k), P0, 0.99, 1.0, 0.9, p0=1.0, variant=v) for v in VARIANTS}
    x = np.zeros(k)
    x[:3] = rng.normal(size=3)  # the answered window
    familiar = np.zeros(k)
    familiar[5:] = rng.normal(size=3)  # P-orthogonal to it (P is diagonal)
    before = {v: float(familiar @ h.P @ familiar) for v, h in base.items()}
    for h in base.values():
        for _ in range(20):
            h.update(x, 1.0)
    after = {v: float(familiar @ h.P @ familiar) for v, h in base.items()}
    assert after["directional"] == pytest.approx(before["directional"], rel=1e-12)
    assert after["bounded"] > 1.5 * before["bounded"]  # the pull adds to every direction
    assert after["paper"] > 1.15 * before["paper"]  # 1 / lam per update everywhere
    # along the answered direction it settles at (1 - lam) / lam, whichever side
    for _ in range(2000):
        base["directional"].update(x, 1.0)
    s = float(x @ base["directional"].P @ x)
    assert s == pytest.approx(0.01 / 0.99, rel=1e-6)


def test_directional_variant_stays_bounded_without_excitation():
    rng = np.random.default_rng(5)
    k = 20
    h = RLSHead.from_prior(k, lam=0.95, p0=1.0, variant="directional")
    # features that only ever excite 3 of 20 directions: plain RLS would grow 1/lam^n
    for _ in range(3000):
        x = np.zeros(k)
        x[:3] = rng.normal(size=3)
        h.update(x, float(rng.normal()))
    ev = np.linalg.eigvalsh(h.P)
    assert ev.min() > 0 and ev.max() <= 1.0 + 1e-9  # unexcited directions never grow
    paper = RLSHead.from_prior(k, lam=0.95, p0=1.0, variant="paper")
    for _ in range(300):
        x = np.zeros(k)
        x[:3] = rng.normal(size=3)
        paper.update(x, 0.0)
    assert np.linalg.eigvalsh(paper.P).max() > 1e5  # what the bounded variants prevent


def test_variants_round_trip_and_refuse_unknown():
    for v in VARIANTS:
        h = RLSHead.from_prior(4, variant=v)
        h.update(np.ones(4), 1.0)
        g = RLSHead.from_arrays(h.to_arrays())
        assert g.variant == v and np.array_equal(g.P, h.P)
        assert g.is_bounded == (v != "paper")
    old = RLSHead.from_prior(4, kappa=None).to_arrays()
    old["rls.scalars"] = old["rls.scalars"][:6]  # a head saved before the variants
    assert RLSHead.from_arrays(old).variant == "paper"
    with pytest.raises(ValueError, match="unknown RLS variant"):
        RLSHead.from_prior(4, variant="magic")
    bad = RLSHead.from_prior(4).to_arrays()
    bad["rls.scalars"][6] = 7.0
    with pytest.raises(ValueError, match="variant code"):
        RLSHead.from_arrays(bad)


@pytest.mark.exact
def test_nothing_writes_below_the_diagonal_and_views_match_the_copy():
    """Q's lower triangle is never written (so its pages never become resident):
    after updates with waiting downdates, pulls and a fold it still reads zero, and
    the row-block view of P gives the full symmetric copy's bytes."""
    from faultbed.models.rls import SymmetricRows

    rng = np.random.default_rng(3)
    k = 40
    A = rng.normal(size=(k, k))
    P0 = A @ A.T / k + np.eye(k)
    for variant in VARIANTS:
        head = RLSHead(np.zeros(k), P0, lam=0.9, variant=variant, kappa=5.0)
        for _ in range(30):
            head.update(rng.normal(size=k), float(rng.normal()))
        head._c *= 3.0  # forces the fold to scale Q
        full = head.to_arrays(prefix="")["P"]
        lower = np.tril(head._Q, -1)
        assert not lower.any(), variant
        view = head.to_arrays(prefix="", copy=False)["P"]
        assert isinstance(view, SymmetricRows) and view.shape == (k, k)
        np.testing.assert_array_equal(np.asarray(view), full)
        for rows in (1, 7, 64):
            np.testing.assert_array_equal(np.vstack(list(view.row_blocks(rows))), full)
        np.testing.assert_array_equal(full, full.T)
        copy = __import__("copy").deepcopy(head)
        assert not np.tril(copy._Q, -1).any()
        np.testing.assert_array_equal(copy.to_arrays(prefix="")["P"], full)


@pytest.mark.exact
def test_settle_is_what_taking_the_state_does_and_nothing_more():
    """Settled at the same step, a head whose state was taken there and one whose was
    not go on bit for bit alike; not settled, they part (what settle is for)."""
    rng = np.random.default_rng(11)
    k = 9
    X, y = rng.random((90, k)), rng.normal(size=90)
    a, b, c = (RLSHead.from_prior(k, lam=0.97, p0=0.5) for _ in range(3))
    for i in range(45):
        for h in (a, b, c):
            h.update(X[i], y[i])
    w_before = a.w.copy()
    a.to_arrays()  # takes the state: applies what waits, folds the scale
    b.settle()
    np.testing.assert_allclose(b.P, c.P, rtol=1e-12, atol=1e-15)
    assert np.array_equal(b.w, w_before)  # w is exact; only P's waiting terms move
    for i in range(45, 90):
        for h in (a, b, c):
            h.update(X[i], y[i])
    assert np.array_equal(a.w, b.w) and np.array_equal(a.P, b.P)
    assert not np.array_equal(a.P, c.P)
