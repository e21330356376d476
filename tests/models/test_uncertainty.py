"""StreamingUncertainty against the dense closed form sigma2 * x^T P x."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.models.rls import RLSHead
from faultbed.models.uncertainty import StreamingUncertainty

K = 60


def ridge_head(seed: int = 0, k: int = K) -> RLSHead:
    """A head initialised like the Student's: P = (X^T X + alpha I)^-1."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(400, k)) @ rng.normal(size=(k, k)) / np.sqrt(k)
    alpha = 2.0
    P = np.linalg.inv(X.T @ X + alpha * np.eye(k))
    return RLSHead(rng.normal(size=k), P, lam=0.98, sigma2=0.7, beta=0.9, p0=1 / alpha)


def sparse_stream(n: int, seed: int, k: int = K, hot: int = 12):
    """Feature vectors where a few features move at every step, the others rarely."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=k)
    for _ in range(n):
        x[:hot] += 0.1 * rng.normal(size=hot)
        cold = rng.random(k) < 0.05
        x[cold] = rng.normal(size=int(cold.sum()))
        yield x.copy()


def exact(head: RLSHead, x: np.ndarray) -> float:
    P = np.asarray(head.P)
    return float(head.sigma2 * x @ P @ x)


@pytest.mark.parametrize("update_every", [0, 3, 40])
def test_equals_the_dense_closed_form_along_a_stream_with_updates(update_every) -> None:
    head = ridge_head()
    track = StreamingUncertainty(head, max_pending=8, min_gap=50, adapt_after=100)
    rng = np.random.default_rng(5)
    worst = 0.0
    for t, x in enumerate(sparse_stream(1500, seed=1)):
        u = track(x)
        worst = max(worst, abs(u - exact(head, x)) / exact(head, x))
        if update_every and t % update_every == 0:
            track.on_update(head.update(x, float(rng.normal())))
    assert worst < 1e-5
    assert track.stats["factorisations"] >= 2  # the counted order was adopted
    if update_every == 3:  # pending table full faster than min_gap allows
        assert track.stats["dense_steps"] > 0
        assert track.stats["factorisations"] > 10


def test_counted_order_puts_frequent_changers_first() -> None:
    head = ridge_head()
    track = StreamingUncertainty(head, adapt_after=50)
    for x in sparse_stream(60, seed=2, hot=12):
        track(x)
    assert set(track._perm[:12].tolist()) == set(range(12))


def test_head_updated_behind_its_back_is_noticed() -> None:
    head = ridge_head()
    track = StreamingUncertainty(head)
    xs = list(sparse_stream(20, seed=3))
    for x in xs[:10]:
        track(x)
    head.update(xs[10], 1.0)  # not passed to on_update
    for x in xs[10:]:
        assert track(x) == pytest.approx(exact(head, x), rel=1e-5)
    assert track.stats["factorisations"] == 2


def test_state_round_trip_continues_bit_for_bit() -> None:
    head = ridge_head()
    track = StreamingUncertainty(head, max_pending=4, min_gap=20, adapt_after=30)
    xs = list(sparse_stream(400, seed=4))
    for t, x in enumerate(xs[:200]):
        track(x)
        if t % 9 == 0:
            track.on_update(head.update(x, 0.5))
    twin_head = head.copy()
    twin = StreamingUncertainty.from_state(twin_head, track.get_state())
    a, b = [], []
    for t, x in enumerate(xs[200:]):
        a.append(track(x))
        b.append(twin(x))
        if t % 9 == 0:
            track.on_update(head.update(x, 0.5))
            twin.on_update(twin_head.update(x, 0.5))
    assert a == b  # exactly, not approximately
    assert track.stats == twin.stats


def test_rank_one_change_describes_the_update_exactly() -> None:
    head = ridge_head()
    x = np.random.default_rng(6).normal(size=K)
    before = np.array(head.P)
    ch = head.update(x, 2.0)
    np.testing.assert_allclose(ch.h, before @ x, rtol=1e-12)
    assert ch.den == pytest.approx(head.lam + x @ before @ x, rel=1e-12)
    moved = ch.f * (before - np.outer(ch.h, ch.h) / ch.den) + ch.b * np.eye(K)
    np.testing.assert_allclose(head.P, moved, rtol=1e-10, atol=1e-14)


def test_bad_inputs_are_refused() -> None:
    head = ridge_head()
    with pytest.raises(ValueError, match="permutation"):
        StreamingUncertainty(head, order=np.zeros(K, dtype=int))
    with pytest.raises(ValueError, match="max_pending"):
        StreamingUncertainty(head, max_pending=0)
    track = StreamingUncertainty(head)
    other = ridge_head(k=K + 1)
    with pytest.raises(ValueError, match="features"):
        track.on_update(other.update(np.ones(K + 1), 1.0))
    state = track.get_state()
    state["unc.z"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"unc\.z"):
        StreamingUncertainty.from_state(head, state)
    state = track.get_state()
    del state["unc.ints"]
    with pytest.raises(ValueError, match=r"unc\.ints"):
        StreamingUncertainty.from_state(head, state)
    bad = RLSHead(np.zeros(3), np.diag([1.0, -1.0, 1.0]), p0=1.0)  # not positive definite
    with pytest.raises(ValueError, match="positive definite"):
        StreamingUncertainty(bad)


@pytest.mark.exact
def test_a_spilled_factorisation_is_the_same_factor(tmp_path, monkeypatch) -> None:
    """With its work space in a temporary file the tracker computes the same factor,
    bit for bit, as in memory (waiting downdates and a pull included), and gives
    every value the same along a stream with updates."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # TMPDIR is read again
    head = ridge_head(3, k=203)
    rng = np.random.default_rng(5)
    for _ in range(3):
        head.update(rng.normal(size=203), float(rng.normal()))  # U and d wait in the head
    kept = StreamingUncertainty(head)
    spilled = StreamingUncertainty(head, spill=True)
    assert spilled.spill and not kept.spill
    np.testing.assert_array_equal(spilled._R, kept._R)
    assert spilled._R.any()
    for i, x in enumerate(sparse_stream(300, 9, k=203)):
        assert spilled(x) == kept(x)
        if i % 40 == 0:
            change = head.update(x, 1.0)
            kept.on_update(change)
            spilled.on_update(change)
    assert spilled.stats == kept.stats
    assert list(tmp_path.iterdir()) == []  # the scratch file is unlinked
