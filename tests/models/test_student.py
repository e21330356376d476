"""Student: ridge initialisation, streaming features, the safe file."""

from __future__ import annotations

import dataclasses
import zipfile

import numpy as np
import pytest
from faultbed.models.student import Student, StudentConfig
from faultbed.models.windows import window_ends

L = 30


def _data(seed: int, n: int = 2, T: int = 900, C: int = 3):
    rng = np.random.default_rng(seed)
    xs, ys, gs = [], [], []
    for _ in range(n):
        t = np.arange(T)[:, None]
        x = np.sin(t / rng.uniform(5, 40, C)) + 0.2 * rng.normal(size=(T, C))
        y = np.zeros(T)
        for s in np.arange(60, T - 60, 120) + rng.integers(0, 30, len(range(60, T - 60, 120))):
            x[s : s + 40, rng.integers(C)] += 2.5
            y[s : s + 40] = 2.0
        x[rng.random((T, C)) < 0.02] = np.nan  # missing values, held by the fill rule
        y = np.convolve(y, np.ones(10) / 10)[:T] + 0.05 * rng.normal(size=T)
        xs.append(x)
        ys.append(y)
        gs.append(np.exp(y - y.min()))
    return xs, ys, gs


CFG = StudentConfig(window=L, n_kernels=168, stride=2, channels=("a", "b", "c"))


@pytest.fixture(scope="module")
def fitted():
    xs, ys, gs = _data(0)
    return Student.fit(xs, ys, gs, CFG, holdout=0.2), (xs, ys, gs)


def _training_matrix(student, xs, ys, gs):
    stride = student.fit_info["stride"]
    X, y, g = [], [], []
    for x, t, w in zip(xs, ys, gs, strict=True):
        e = window_ends(x.shape[0], L, stride)
        X.append(student.stream_features(x)[e].astype(np.float64))
        y.append(t[e])
        g.append(w[e])
    return np.concatenate(X), np.concatenate(y), np.concatenate(g)


def test_ridge_initialised_head_predicts_what_the_ridge_predicts(fitted):
    from sklearn.linear_model import Ridge

    student, (xs, ys, gs) = fitted
    X, y, g = _training_matrix(student, xs, ys, gs)
    # 168 PPV + 3 means + 3 stds + the constant.
    assert np.all(X[:, -1] == 1.0) and X.shape[1] == student.n_features == 175
    ridge = Ridge(alpha=student.config.alpha, fit_intercept=False, solver="cholesky")
    ridge.fit(X, y, sample_weight=g)
    np.testing.assert_allclose(student.head.w, ridge.coef_, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(student.score_features(X), ridge.predict(X), rtol=1e-6, atol=1e-8)
    assert student.fit_info["heldout_pearson"] > 0.5  # it learned the target, held out
    # The chosen alpha is one of the grid and recorded in the config.
    assert student.config.alpha in [a for a, _ in student.fit_info["alpha_search"]]


def test_head_P_is_the_regularised_inverse_gram(fitted):
    # One RLS step with lam = 1 from the ridge state is the ridge with that window
    # added: only true when P = (X^T G X + alpha I)^-1.
    student, (xs, ys, gs) = fitted
    X, y, g = _training_matrix(student, xs, ys, gs)
    a = student.config.alpha
    x_new = X[7] * 0.5 + X[300] * 0.5
    y_new = 1.3
    head = type(student.head).from_arrays(student.head.to_arrays())
    head.lam, head.kappa = 1.0, None
    head.update(x_new, y_new)
    A = (X * g[:, None]).T @ X + a * np.eye(X.shape[1]) + np.outer(x_new, x_new)
    b = (X * g[:, None]).T @ y + x_new * y_new
    np.testing.assert_allclose(head.w, np.linalg.solve(A, b), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(head.P, np.linalg.inv(A), rtol=1e-5, atol=1e-10)


@pytest.mark.exact
def test_stream_gives_stream_features_bit_for_bit(fitted):
    student, (xs, _, _) = fitted
    x = xs[1][:200]
    s = student.stream()
    rows = []
    for r in x:
        f = s.push(r)
        rows.append(np.full(student.n_features, np.nan) if f is None else f.copy())
    batch = student.stream_features(x)
    assert np.isnan(batch[: L - 1]).all() and np.isnan(np.stack(rows[: L - 1])).all()
    np.testing.assert_array_equal(np.stack(rows[L - 1 :]), batch[L - 1 :].astype(np.float64))
    np.testing.assert_array_equal(student.stream_features(x, 90, 150), batch[90:150])
    sc = student.score(x)
    np.testing.assert_allclose(sc[L - 1 :], student.score_features(batch[L - 1 :]))


@pytest.mark.exact
def test_leading_nan_reads_the_training_mean(fitted):
    student, (xs, _, _) = fitted
    x = xs[0][:80].copy()
    x[:10, 0] = np.nan
    y = x.copy()
    y[:10, 0] = student.scaler.mean[0]
    np.testing.assert_array_equal(student.stream_features(x), student.stream_features(y))


@pytest.mark.exact
def test_save_load_is_bit_identical(fitted, tmp_path):
    student, (xs, _, _) = fitted
    path = student.save(tmp_path / "s.npz")
    loaded = Student.load(path)
    a, b = student.to_arrays(), loaded.to_arrays()
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    assert loaded.config == student.config and loaded.channels == ("a", "b", "c")
    f = student.stream_features(xs[0][:100])[-1]
    assert loaded.head.predict(f) == student.head.predict(f)
    assert loaded.head.uncertainty(f) == student.head.uncertainty(f)
    # The same answers lead both to the same state, bit for bit.
    h1 = type(student.head).from_arrays(a, "rls.")
    h2 = loaded.head
    for v in (0.0, 1.0, 0.3):
        h1.update(f, student.answer_to_target(v))
        h2.update(f, loaded.answer_to_target(v))
    assert np.array_equal(h1.w, h2.w) and np.array_equal(h1.P, h2.P)
    assert not (tmp_path / "s.npz.tmp").exists()


def _write(path, arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


@pytest.mark.exact
def test_load_refuses_foreign_truncated_and_mismatched_files(fitted, tmp_path):
    student, _ = fitted
    good = student.to_arrays()
    with pytest.raises(OSError, match="no such Student file"):
        Student.load(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("hello")
    cases = {
        "text.npz": None,
        "foreign.npz": {"x": np.zeros(3)},
        "version.npz": {**good, "version": np.array(99, dtype=np.int64)},
        "extra.npz": {**good, "more": np.zeros(1)},
        "dtype.npz": {**good, "minirocket.biases": good["minirocket.biases"].astype(np.float64)},
        "shape.npz": {**good, "rls.P": good["rls.P"][:-1]},
        "scaler.npz": {**good, "scaler.scale": good["scaler.scale"][:2]},
        "config.npz": {**good, "config": np.frombuffer(b'{"window": 3}', dtype=np.uint8)},
        "json.npz": {**good, "config": np.frombuffer(b"{not json", dtype=np.uint8)},
    }
    for name, arrays in cases.items():
        if arrays is not None:
            _write(tmp_path / name, arrays)
    full = _write(tmp_path / "full.npz", good).read_bytes()
    (tmp_path / "truncated.npz").write_bytes(full[: len(full) // 2])
    # A pickled object array inside an npz must never be loaded.
    with zipfile.ZipFile(tmp_path / "pickle.npz", "w") as z:
        with z.open("format.npy", "w") as f:
            np.lib.format.write_array(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    for name in [*cases, "truncated.npz", "pickle.npz"]:
        with pytest.raises(ValueError) as err:
            Student.load(tmp_path / name)
        msg = str(err.value)
        assert msg.startswith(str(tmp_path / name)) and "\n" not in msg, msg


@pytest.mark.exact
def test_fit_is_deterministic_for_a_seed():
    xs, ys, gs = _data(1, n=1, T=400)
    cfg = dataclasses.replace(CFG, n_kernels=84, alpha=1.0)
    a = Student.fit(xs, ys, gs, cfg, seed=5).to_arrays()
    b = Student.fit(xs, ys, gs, cfg, seed=5).to_arrays()
    c = Student.fit(xs, ys, gs, cfg, seed=6).to_arrays()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["minirocket.biases"], c["minirocket.biases"])


def test_answer_to_target_spans_the_training_targets(fitted):
    student, (xs, ys, gs) = fitted
    _, y, _ = _training_matrix(student, xs, ys, gs)
    assert student.answer_to_target(0.0) == pytest.approx(np.median(y))
    assert student.answer_to_target(1.0) == pytest.approx(np.quantile(y, 0.99))
    assert (
        student.answer_to_target(0.0) < student.answer_to_target(0.5) < student.answer_to_target(1)
    )
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        student.answer_to_target(1.5)


def test_bad_training_input_is_refused():
    xs, ys, gs = _data(2, n=1, T=200)
    with pytest.raises(ValueError, match="series 0: 20 steps, shorter than the window 30"):
        Student.fit([xs[0][:20]], [ys[0][:20]], [gs[0][:20]], CFG)
    with pytest.raises(ValueError, match="1 series, 2 targets"):
        Student.fit(xs, ys * 2, gs, CFG)
    with pytest.raises(ValueError, match="series 0: targets contain non-finite"):
        Student.fit(xs, [np.full(200, np.nan)], gs, CFG)
    with pytest.raises(ValueError, match="weights must be finite and > 0"):
        Student.fit(xs, ys, [np.zeros(200)], CFG)
    with pytest.raises(ValueError, match="config names 2"):
        Student.fit(xs, ys, gs, dataclasses.replace(CFG, channels=("a", "b")))
    with pytest.raises(ValueError, match=r"StudentConfig\.window"):
        StudentConfig(window=5)
    with pytest.raises(ValueError, match=r"StudentConfig: unknown key 'windo'"):
        StudentConfig.from_dict({"windo": 3})
