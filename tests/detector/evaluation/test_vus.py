"""faultbed.detector.evaluation.vus against TSB-AD 1.5 itself (installed with --no-deps,
test-only)."""

from __future__ import annotations

import importlib
import sys
import types

import numpy as np
import pytest
from faultbed.detector.evaluation.vus import (
    _acf,
    _next_regular,
    cumulative_vus_pr,
    find_window,
    vus_pr,
    vus_pr_reference,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp


def _random_label(rng: np.random.Generator, n: int) -> np.ndarray:
    """Labels with segments: a few long ones, or many short, touching ones."""
    lab = np.zeros(n, dtype=np.int64)
    style = rng.integers(0, 3)
    if style == 0:
        for _ in range(rng.integers(1, 6)):
            s = rng.integers(0, n)
            lab[s : s + rng.integers(1, max(2, n // 5))] = 1
    elif style == 1:
        lab = (rng.random(n) < rng.choice([0.1, 0.4, 0.7])).astype(np.int64)
    else:
        # runs of 2-3 separated by gaps of 1-3: buffers overlap, ranges merge
        pos = int(rng.integers(0, 4))
        while pos < n:
            run = int(rng.integers(1, 4))
            lab[pos : pos + run] = 1
            pos += run + int(rng.integers(1, 4))
    return lab


def _random_score(rng: np.random.Generator, lab: np.ndarray) -> np.ndarray:
    n = lab.size
    kind = rng.integers(0, 4)
    if kind == 0:
        return rng.random(n)
    if kind == 1:  # heavy ties
        return rng.integers(0, 4, n).astype(np.float64)
    if kind == 2:  # informative
        return lab + rng.normal(0.0, 0.7, n)
    return np.full(n, 0.3)  # constant


def test_matches_tsb_ad_on_random_inputs() -> None:
    rng = np.random.default_rng(20240601)
    checked = 0
    for _ in range(70):
        n = int(rng.integers(2, 260))
        lab = _random_label(rng, n)
        if lab.sum() == 0 or lab.all():
            continue
        score = _random_score(rng, lab)
        window = int(rng.choice([0, 1, 2, 3, int(rng.integers(4, 90))]))
        thre = int(rng.choice([250, 250, 1, 7, 400]))
        ours = vus_pr(lab, score, window, thre=thre)
        ref = vus_pr_reference(lab, score, window, thre=thre)
        assert abs(ours - ref) <= 1e-9, (n, window, thre, ours, ref)
        checked += 1
    assert checked >= 50


def test_matches_tsb_ad_on_a_longer_series_with_default_thresholds() -> None:
    rng = np.random.default_rng(7)
    n = 3000
    lab = np.zeros(n, dtype=np.int64)
    for s in (200, 900, 960, 2400, 2990):
        lab[s : s + 45] = 1
    score = np.convolve(lab, np.ones(30) / 30, "same") + rng.normal(0, 0.2, n)
    window = 60
    ours = vus_pr(lab, score, window)
    assert abs(ours - vus_pr_reference(lab, score, window)) <= 1e-9
    # and the metric is informative here: far above the anomaly ratio, below 1
    assert lab.mean() + 0.2 < ours < 1.0


def test_perfect_and_constant_scores() -> None:
    lab = np.r_[np.zeros(300), np.ones(50), np.zeros(150)]
    assert vus_pr(lab, lab.copy(), 20) == pytest.approx(1.0, abs=1e-12)
    const = vus_pr(lab, np.zeros(lab.size), 0)
    # with width 0, a constant score predicts everything: precision = anomaly ratio
    assert const == pytest.approx(lab.mean(), abs=1e-12)
    assert vus_pr(lab, np.zeros(lab.size), 20) == pytest.approx(
        vus_pr_reference(lab, np.zeros(lab.size), 20), abs=1e-9
    )


def test_input_types_accepted() -> None:
    lab = np.r_[np.zeros(30), np.ones(5), np.zeros(30)]
    score = np.linspace(0, 1, lab.size)
    ref = vus_pr(lab.astype(np.int64), score, 6)
    assert vus_pr(lab.astype(bool), score, 6) == ref
    assert vus_pr(lab.astype(np.float32), score.astype(np.float32), np.int64(6)) == pytest.approx(
        ref, abs=1e-6
    )
    assert vus_pr(list(lab), list(score), 6) == ref


@pytest.mark.parametrize(
    ("label", "score", "window", "match"),
    [
        ([], [], 3, "empty"),
        ([0, 1, 0], [0.1, 0.2], 3, "3 samples but score has 2"),
        ([0, 2, 0], [0.1, 0.2, 0.3], 3, "only 0 and 1"),
        ([0, 1, 0], [0.1, np.nan, 0.3], 3, "not finite.*index 1"),
        ([0, 1, 0], [0.1, np.inf, 0.3], 3, "not finite"),
        ([0, 0, 0], [0.1, 0.2, 0.3], 3, "no anomaly"),
        ([1, 1, 1], [0.1, 0.2, 0.3], 3, "only anomalies"),
        ([0, 1, 0], [0.1, 0.2, 0.3], -1, "window must be >= 0"),
        ([0, 1, 0], [0.1, 0.2, 0.3], 2.5, "window must be an integer"),
        ([[0, 1, 0]], [[0.1, 0.2, 0.3]], 3, "1-D"),
    ],
)
def test_bad_inputs_raise_clear_errors(label, score, window, match) -> None:
    with pytest.raises(ValueError, match=match):
        vus_pr(np.asarray(label), np.asarray(score, dtype=float), window)


def test_undefined_can_be_nan_and_window_needs_data() -> None:
    assert np.isnan(vus_pr(np.zeros(5), np.ones(5), 2, undefined="nan"))
    assert np.isnan(vus_pr(np.ones(5), np.ones(5), 2, undefined="nan"))
    with pytest.raises(ValueError, match="give a window or the data"):
        vus_pr(np.r_[0, 1, 0], np.r_[0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="thre"):
        vus_pr(np.r_[0, 1, 0], np.r_[0.0, 1.0, 0.0], 1, thre=0)


def test_window_from_data_is_find_window_of_first_channel() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(1500)
    data = np.c_[np.sin(2 * np.pi * t / 37), rng.normal(size=t.size)]
    lab = np.zeros(t.size, dtype=np.int64)
    lab[700:760] = 1
    score = rng.random(t.size) + lab
    assert find_window(data) == 37
    assert vus_pr(lab, score, data=data) == vus_pr(lab, score, 37)


def test_cumulative_equals_prefixes() -> None:
    rng = np.random.default_rng(5)
    n = 1240
    lab = np.zeros(n, dtype=np.int64)
    lab[600:640] = 1
    lab[1100:1150] = 1
    score = rng.random(n) + 0.5 * lab
    ends, values = cumulative_vus_pr(lab, score, 10, every=500)
    assert ends.tolist() == [500, 1000, 1240]
    assert np.isnan(values[0])
    for e, v in zip(ends[1:], values[1:], strict=True):
        assert v == vus_pr(lab[:e], score[:e], 10)
    with pytest.raises(ValueError, match="every"):
        cumulative_vus_pr(lab, score, 10, every=0)


# ------------------------------------------------------------------- the window


def test_next_regular_is_5_smooth_ceiling() -> None:
    def smooth(m: int) -> bool:
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        return m == 1

    for target in range(1, 3000):
        got = _next_regular(target)
        assert got >= target and smooth(got)
        assert all(not smooth(m) for m in range(target, got))


def test_acf_equals_direct_correlation() -> None:
    rng = np.random.default_rng(11)
    for n in (5, 64, 1001):
        x = np.cumsum(rng.normal(size=n))
        xo = x - x.mean()
        direct = np.correlate(xo, xo, "full")[n - 1 :] / n
        direct = direct / direct[0]
        assert np.allclose(_acf(x, 400), direct[:401], atol=1e-12, rtol=0)


@pytest.fixture
def tsb_find_length_rank(monkeypatch):
    """TSB-AD's own find_length_rank, with statsmodels' acf (not installed here) given
    by a transcription of statsmodels 0.14's FFT estimator."""

    def acf(x, nlags=None, fft=True):
        x = np.asarray(x, dtype=np.float64)
        nobs = x.shape[0]
        xo = x - x.mean()
        d = nobs * np.ones(2 * nobs - 1)
        n = _next_regular(2 * nobs + 1)
        frf = np.fft.fft(xo, n=n)
        acov = np.fft.ifft(frf * np.conjugate(frf))[:nobs] / d[nobs - 1 :]
        acov = acov.real
        return acov[: nlags + 1] / acov[0]

    stattools = types.ModuleType("statsmodels.tsa.stattools")
    stattools.acf = acf
    tsaplots = types.ModuleType("statsmodels.graphics.tsaplots")
    tsaplots.plot_acf = lambda *a, **k: None
    for name, mod in {
        "statsmodels": types.ModuleType("statsmodels"),
        "statsmodels.tsa": types.ModuleType("statsmodels.tsa"),
        "statsmodels.tsa.stattools": stattools,
        "statsmodels.graphics": types.ModuleType("statsmodels.graphics"),
        "statsmodels.graphics.tsaplots": tsaplots,
    }.items():
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.delitem(sys.modules, "TSB_AD.utils.slidingWindows", raising=False)
    module = importlib.import_module("TSB_AD.utils.slidingWindows")
    yield module.find_length_rank
    sys.modules.pop("TSB_AD.utils.slidingWindows", None)


def test_find_window_matches_tsb_ad(tsb_find_length_rank) -> None:
    rng = np.random.default_rng(13)
    cases = []
    for period in (4, 9, 25, 50, 99, 180, 299, 350, 600):
        t = np.arange(int(rng.integers(800, 5000)))
        cases.append(np.sin(2 * np.pi * t / period) + rng.normal(0, 0.3, t.size))
    cases += [rng.normal(size=int(rng.integers(10, 3000))) for _ in range(6)]
    cases += [np.cumsum(rng.normal(size=2000)), np.ones(500), np.arange(3.0), np.ones(1000)]
    cases.append(np.r_[rng.normal(size=1000), np.nan, rng.normal(size=1000)])
    cases.append(np.sin(np.arange(30000) / 7.0))  # longer than the 20,000 cut
    seen = set()
    with np.errstate(all="ignore"):
        for x in cases:
            data = np.c_[x, rng.normal(size=x.size)]  # second channel must be ignored
            ref = int(tsb_find_length_rank(data[:, 0].reshape(-1, 1), rank=1))
            assert find_window(data) == ref
            seen.add(ref)
    assert 125 in seen and len(seen) >= 6  # both the fallback and real periods occurred


def test_find_window_bad_input() -> None:
    with pytest.raises(ValueError, match="at least 2 samples"):
        find_window(np.array([1.0]))
    with pytest.raises(ValueError, match="shape"):
        find_window(np.zeros((4, 3, 2)))
    with pytest.raises(ValueError, match="shape"):
        find_window(np.zeros((4, 0)))


def test_local_maxima_equal_scipy_argrelextrema() -> None:
    from faultbed.detector.evaluation.vus import _strict_local_maxima
    from scipy.signal import argrelextrema

    rng = np.random.default_rng(17)
    for n in (0, 1, 2, 3, 4, 50, 398):
        for kind in range(3):
            a = rng.integers(0, 3, n).astype(float) if kind == 0 else rng.normal(size=n)
            if kind == 2 and n:
                a[rng.integers(0, n, max(1, n // 10))] = np.nan
            with np.errstate(invalid="ignore"):
                ref = argrelextrema(a, np.greater)[0]
            assert np.array_equal(_strict_local_maxima(a), ref)


def test_chunked_passes_give_the_same_bits_at_every_chunk_boundary(monkeypatch) -> None:
    # the per-sample passes run in chunks of _CHUNK_SAMPLES (bounded memory on a
    # 10-hour stream), and past _PARTITION_MAX samples the thresholds come from the
    # radix selection; tiny chunks put boundaries inside segments and their buffers
    import faultbed.detector.evaluation.vus as vus

    rng = np.random.default_rng(11)
    cases = []
    for _ in range(60):
        n = int(rng.integers(5, 700))
        lab = _random_label(rng, n)
        if lab.min() == lab.max():
            continue
        score = np.round(rng.normal(size=n) + lab, 1)  # ties across chunks too
        window = int(rng.integers(0, 40))
        cases.append((lab, score, window, vus.vus_pr(lab, score, window)))
    for chunk in (1, 3, 64):
        monkeypatch.setattr(vus, "_CHUNK_SAMPLES", chunk)
        monkeypatch.setattr(vus, "_PARTITION_MAX", chunk)  # thresholds by radix selection
        for lab, score, window, whole in cases:
            assert vus.vus_pr(lab, score, window) == whole


@settings(max_examples=80, deadline=None)
@given(
    values=hnp.arrays(
        np.float64,
        st.integers(1, 300),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    ),
    data=st.data(),
)
def test_radix_order_statistics_equal_sorting(values, data) -> None:
    """The long-stream thresholds (radix selection, no copy of the scores) are the
    sorted scores' order statistics: signs, zeros of both signs, subnormals, ties."""
    import faultbed.detector.evaluation.vus as vus

    ranks = np.sort(
        np.array(data.draw(st.lists(st.integers(0, values.size - 1), min_size=1, max_size=20)))
    )
    got = vus._order_statistics(values, ranks)
    assert np.array_equal(got, np.sort(values)[ranks])  # -0.0 == 0.0 as numbers
