"""The naive RLS baseline: raw per-step channels, the Student's RLS head and loop."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.detector.evaluation.baselines import NaiveRLSStudent, raw_features, weighted_ridge
from faultbed.detector.online.detector import OnlineDetector
from faultbed.models.preprocess import ChannelScaler

CH = ("a", "b", "c")


def _data(seed=0, n=2000):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)) * [1.0, 5.0, 0.1] + [0.0, 10.0, -3.0]
    y = 0.5 * x[:, 0] - 0.2 * x[:, 1] + 0.05 * rng.normal(size=n)
    g = np.exp(rng.random(n))
    return x, y, g


def test_raw_features_scale_fill_and_intercept():
    s = ChannelScaler(mean=np.array([1.0, 0.0]), scale=np.array([2.0, 1.0]))
    f = raw_features(s, np.array([[3.0, np.nan], [np.nan, 4.0], [1.0, 5.0]]))
    assert f.tolist() == [[1.0, 0.0, 1.0], [1.0, 4.0, 1.0], [0.0, 5.0, 1.0]]


def test_weighted_ridge_equals_an_independent_solution():
    x, y, g = _data()
    X = np.hstack([x, np.ones((len(x), 1))])
    w, P, _ = weighted_ridge(X, y, g, alpha=0.5)
    # Independent: least squares on the sqrt-weighted system stacked with sqrt(alpha) I.
    A = np.vstack([X * np.sqrt(g)[:, None], np.sqrt(0.5) * np.eye(4)])
    b = np.concatenate([y * np.sqrt(g), np.zeros(4)])
    ref = np.linalg.lstsq(A, b, rcond=None)[0]
    assert np.allclose(w, ref, atol=1e-10)
    assert np.allclose(P @ ((X * g[:, None]).T @ X + 0.5 * np.eye(4)), np.eye(4), atol=1e-8)
    with pytest.raises(ValueError, match="alpha"):
        weighted_ridge(X, y, g, alpha=0.0)


def test_fit_recovers_the_linear_relation_in_raw_units():
    x, y, g = _data()
    b = NaiveRLSStudent.fit([x], [y], [g], channels=CH, answer_to_target=lambda v: 3 * v)
    slope = b.head.w[:3] / b.scaler.scale
    assert np.allclose(slope, [0.5, -0.2, 0.0], atol=0.02)
    assert b.head.k == 4 and b.answer_to_target(1.0) == 3.0
    assert b.head.sigma2 == pytest.approx(0.05**2, rel=0.2)


def test_it_runs_in_the_online_detector_and_replay_equals_the_step_loop():
    x, y, g = _data()
    b = NaiveRLSStudent.fit([x], [y], [g], channels=CH, answer_to_target=lambda v: 3 * v)
    test = x[:300].copy()
    test[100:200, 0] += 4.0  # a fault: a level shift on channel a
    label = np.zeros(300)
    label[100:200] = 1
    from faultbed.detector.evaluation.protocol import with_variant
    from faultbed.detector.online.operators import make_operator
    from faultbed.detector.online.replay import replay, step_with_operator

    def _fresh(student):
        return with_variant(student, student.head.variant)

    d1 = OnlineDetector(_fresh(b), "random", p=0.2, seed=3)
    r1 = replay(d1, b.features(test), label, make_operator("oracle"))
    d2 = OnlineDetector(_fresh(b), "random", p=0.2, seed=3)
    op2 = make_operator("oracle")
    steps = [step_with_operator(d2, row, lab, op2) for row, lab in zip(test, label, strict=True)]
    assert np.allclose(r1.score, [s.score for s in steps], atol=1e-9)
    assert r1.asked.tolist() == [s.ask for s in steps]
    assert 20 < r1.interventions < 100
    assert np.allclose(d1.head.w, d2.head.w)
    # The original baseline is untouched by the replays.
    assert b.head.n_updates == 0


def test_nan_samples_hold_the_last_value_in_the_stream_too():
    x, y, g = _data()
    b = NaiveRLSStudent.fit([x], [y], [g], channels=CH, answer_to_target=float)
    s = b.stream()
    first = s.push(np.array([1.0, 2.0, 3.0])).copy()
    second = s.push(np.array([np.nan, 2.0, 3.0]))
    assert np.array_equal(first, second) and second[-1] == 1.0


def test_bad_training_input_is_a_clear_error():
    x, y, g = _data()
    with pytest.raises(ValueError, match="series 0 has shape"):
        NaiveRLSStudent.fit([x[:, :2]], [y], [g], channels=CH, answer_to_target=float)
    with pytest.raises(ValueError, match="targets/weights 0"):
        NaiveRLSStudent.fit([x], [y[:-1]], [g], channels=CH, answer_to_target=float)
    with pytest.raises(ValueError, match="1 series, 0 targets"):
        NaiveRLSStudent.fit([x], [], [g], channels=CH, answer_to_target=float)
