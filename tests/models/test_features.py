"""Level features: the numpy reference, stream = batch, old files, a level-shift fault."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from faultbed.models.features import FeatureLayout, level_block
from faultbed.models.minirocket import fit_minirocket, stack_windows, transform_at_ends
from faultbed.models.student import Student, StudentConfig

L = 30


def _shifted(seed: int, T: int = 1500, C: int = 3, shift: float = 0.5):
    """Fast sines + noise; the fault is a pure level shift of channel 1 (150 steps).

    Returns the series and the per-step label (1 inside the shift).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None]
    x = np.sin(t / rng.uniform(2, 5, C)) + 0.5 * rng.normal(size=(T, C))
    y = np.zeros(T)
    for s in range(150, T - 200, 300):
        s += int(rng.integers(0, 50))
        x[s : s + 150, 1] += shift
        y[s : s + 150] = 1.0
    return x, y


def _auc(score: np.ndarray, positive: np.ndarray) -> float:
    from scipy.stats import mannwhitneyu

    a, b = score[positive], score[~positive]
    return float(mannwhitneyu(a, b).statistic / (a.size * b.size))


@pytest.fixture(scope="module")
def small():
    x, _ = _shifted(3, T=400)
    y = np.tanh(x[:, 1])
    x[np.random.default_rng(4).random(x.shape) < 0.03] = np.nan
    x[:5, 2] = np.nan  # leading NaN: the training mean (0 scaled)
    cfg = StudentConfig(window=L, n_kernels=84, stride=3, alpha=1.0, channels=("a", "b", "c"))
    return Student.fit([x], [y], [np.ones(400)], cfg), x, y


def test_level_block_is_numpy_mean_and_std_of_the_scaled_held_window(small):
    student, x, _ = small
    x = x.copy()
    x[200:260, 0] += 40.0  # far outside training (~50 sigma): the clip must act
    lay = student.layout
    assert (lay.n_rocket, lay.level_start, lay.n_features) == (84, 84, 91)
    assert lay.names(student.channels)[84:] == [
        *("mean[a]", "mean[b]", "mean[c]", "std[a]", "std[b]", "std[c]", "const")
    ]
    # Independent reference: scale by hand, hold NaN with a loop, float32 as MiniRocket.
    z = (x - student.scaler.mean) / student.scaler.scale
    last = np.zeros(3)
    for t in range(z.shape[0]):
        bad = ~np.isfinite(z[t])
        z[t, bad] = last[bad]
        last = z[t].copy()
    z = z.astype(np.float32).astype(np.float64)
    feats = student.stream_features(x)
    got = feats[L - 1 :, 84:90].astype(np.float64)
    win = np.lib.stride_tricks.sliding_window_view(z, L, axis=0)  # (n, C, L)
    ref = np.concatenate([np.clip(win.mean(-1), -10, 10), np.minimum(win.std(-1), 10)], 1) / 10
    np.testing.assert_allclose(got, ref, rtol=2e-6, atol=2e-6)
    assert got[:, 0].max() == 1.0 and (got[:, 3] == 1.0).any()  # the clip acted
    assert np.ptp(got[:, 4]) > 0.01  # a real, varying level block, not zeros


@pytest.mark.exact
def test_stream_with_layout_equals_the_batch_over_a_long_stream():
    rng = np.random.default_rng(0)
    T, C, Lw = 1200, 4, 50
    x = np.cumsum(rng.normal(size=(T, C)), axis=0) * 0.1 + rng.normal(size=(T, C))
    x[: T // 2, 0] = 0.25  # frozen channel: std exactly 0
    p = fit_minirocket(stack_windows(x, np.arange(Lw - 1, T, 37), Lw), 168, seed=0)
    lay = FeatureLayout(p.n_features, C, levels=True, clip=3.0)
    s = p.stream_with(np.zeros(C), np.ones(C), layout=lay)
    got = []
    for row in x:
        f = s.push(row)
        got.append(None if f is None else f.copy())
    stream = np.stack(got[Lw - 1 :])
    assert stream.shape == (T - Lw + 1, lay.n_features) and np.all(stream[:, -1] == 1.0)
    for stride in (1, 3, 20):  # the streaming and from-scratch MiniRocket paths
        np.testing.assert_array_equal(stream[::stride, :-1], lay.series(p, x, stride))
    ends = np.arange(Lw - 1, T, 101)
    np.testing.assert_array_equal(
        stream[ends - Lw + 1, : p.n_features], transform_at_ends(p, x, ends)
    )
    assert np.all(stream[: T // 2 - Lw, lay.level_start + C] == 0.0)
    assert np.abs(stream[:, lay.level_start : -1]).max() == 1.0  # clipped at 3 / 3
    with pytest.raises(ValueError, match="layout does not match"):
        p.stream_with(np.zeros(C), np.ones(C), layout=FeatureLayout(p.n_features, C + 1))
    with pytest.raises(ValueError, match="window ends"):
        level_block(x, np.array([3]), Lw, 10.0)


@pytest.mark.exact
def test_old_file_without_the_field_loads_with_level_features_off(small, tmp_path):
    student, x, y = small
    cfg = dataclasses.replace(student.config, level_features=False)
    old = Student.fit([x], [y], [np.ones(400)], cfg)
    assert old.n_features == 85
    arrays = old.to_arrays()
    cfg = json.loads(arrays["config"].tobytes().decode())
    del cfg["level_features"], cfg["level_clip"]
    arrays["config"] = np.frombuffer(json.dumps(cfg).encode(), dtype=np.uint8)
    with open(tmp_path / "old.npz", "wb") as f:
        np.savez(f, **arrays)
    loaded = Student.load(tmp_path / "old.npz")
    assert loaded.config.level_features is False and loaded.n_features == 85
    np.testing.assert_array_equal(loaded.score(x[:100]), old.score(x[:100]))
    # A new file whose head does not fit its layout is refused, naming the mismatch.
    arrays = student.to_arrays()
    cfg = json.loads(arrays["config"].tobytes().decode())
    cfg["level_features"] = False
    arrays["config"] = np.frombuffer(json.dumps(cfg).encode(), dtype=np.uint8)
    with open(tmp_path / "bad.npz", "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz: head has 91 inputs, expected 85"):
        Student.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"StudentConfig\.level_features"):
        StudentConfig(level_features="yes")
    with pytest.raises(ValueError, match=r"StudentConfig\.level_clip"):
        StudentConfig(level_clip=0.0)


def test_a_pure_level_shift_is_detected_with_level_features_only():
    train = [_shifted(s) for s in (0, 1)]
    # Target: the fraction of the window inside the fault.
    ys = [np.convolve(y, np.ones(L) / L)[: y.size] for _, y in train]
    x_test, y_test = _shifted(7)
    frac = np.convolve(y_test, np.ones(L) / L)[: y_test.size]
    inside, outside = frac > 1 - 1e-9, frac < 1e-9  # windows wholly in or out
    aucs, gaps = {}, {}
    for levels in (True, False):
        cfg = StudentConfig(
            window=L, n_kernels=168, stride=2, channels=("a", "b", "c"), level_features=levels
        )
        s = Student.fit([x for x, _ in train], ys, [np.ones(y.size) for y in ys], cfg)
        sc = s.score(x_test)
        ok = np.isfinite(sc)
        m = ok & (inside | outside)
        aucs[levels] = _auc(sc[m], inside[m])
        gaps[levels] = sc[ok & inside].mean() - sc[ok & outside].mean()
    # Measured: AUC 0.957 with level features, 0.610 without (score gap 0.51 vs 0.003).
    assert aucs[True] > 0.93 and gaps[True] > 0.35, (aucs, gaps)
    assert aucs[False] < aucs[True] - 0.15 and gaps[False] < 0.5 * gaps[True], (aucs, gaps)
