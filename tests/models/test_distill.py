"""Distillation: the Student follows the Teacher on held-out windows."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.models.augment import augment
from faultbed.models.distill import distill
from faultbed.models.student import StudentConfig
from faultbed.models.teacher import make_teacher

CHANNELS = ("wheel.speed", "wheel.current", "battery.voltage", "imu.gyro.z")


def _nominal(seed: int, T: int = 1500) -> np.ndarray:
    """Robot-like nominal data: a speed profile and channels that follow it."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 50.0
    speed = 1.0 + 0.5 * np.sin(t / 3.0) + 0.05 * rng.normal(size=T)
    current = 2.0 * speed + 0.1 * rng.normal(size=T)
    voltage = 24.0 - 0.2 * current + 0.02 * rng.normal(size=T)
    gyro = 0.3 * np.sin(t / 1.3) + 0.05 * rng.normal(size=T)
    return np.stack([speed, current, voltage, gyro], axis=1)


@pytest.fixture(scope="module")
def distilled():
    train = [_nominal(0), _nominal(1)]
    teacher = make_teacher("pca", CHANNELS, window=8).fit(train, seed=0)
    cfg = StudentConfig(window=30, n_kernels=168, stride=2)
    student, report = distill(train, teacher, n_aug=3, config=cfg, seed=0)
    return student, report, teacher, train


def test_student_follows_the_teacher_on_held_out_windows(distilled):
    student, report, _, _ = distilled
    assert student.channels == CHANNELS
    assert report.n_series == 2 * (1 + 3) and report.n_segments > 0
    assert report.n_heldout > 100
    # Measured: Pearson 0.98 here (an unrelated score would give ~0). The rank
    # correlation is ~0: within nominal windows the Teacher's score is noise.
    assert report.heldout_pearson > 0.8, report.summary()
    assert np.isfinite(report.heldout_spearman)
    # On new series with injected anomalies (the augmentation's kinds), the Student
    # scores the anomalous steps higher than the rest, as the Teacher does.
    inside, outside = [], []
    for seed in (7, 8):
        (aug,) = augment(_nominal(seed), 1, seed)
        lab = aug.label().astype(bool)
        s = student.score(aug.data)
        ok = np.isfinite(s)
        inside.append(s[ok & lab])
        outside.append(s[ok & ~lab])
    gap = np.concatenate(inside).mean() - np.concatenate(outside).mean()
    print(f"held-out Pearson {report.heldout_pearson:.3f}; new series: score gap {gap:.3f}")
    assert gap > 0.3


@pytest.mark.exact
def test_distill_is_deterministic(distilled):
    student, report, teacher, train = distilled
    cfg = StudentConfig(window=30, n_kernels=168, stride=2)
    again, rep2 = distill(train, teacher, n_aug=3, config=cfg, seed=0)
    a, b = student.to_arrays(), again.to_arrays()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert rep2.heldout_pearson == report.heldout_pearson


def test_distill_refuses_bad_input(distilled):
    _, _, teacher, train = distilled
    cfg = StudentConfig(window=30, n_kernels=84)
    with pytest.raises(ValueError, match=r"series 1: shape \(1500, 3\), expected \(T, 4\)"):
        distill([train[0], train[1][:, :3]], teacher, n_aug=1, config=cfg)
    with pytest.raises(ValueError, match="series 0: 20 steps, shorter than the window 30"):
        distill([train[0][:20]], teacher, n_aug=1, config=cfg)
    with pytest.raises(ValueError, match="differ from the Teacher's"):
        distill(train, teacher, config=StudentConfig(window=30, channels=("a", "b", "c", "d")))
    with pytest.raises(ValueError, match="n_aug"):
        distill(train, teacher, n_aug=-1, config=cfg)


def test_pseudo_targets_are_what_the_student_learned():
    # The targets a baseline gets from pseudo_targets are the distillation's own.
    from faultbed.models.distill import pseudo_targets
    from faultbed.models.pseudolabels import pseudo_labels_many

    scores = [np.array([0.5, 0.6, 0.7, 80.0, 0.5]), np.array([0.6, 0.5, 9000.0, 0.4, 0.5])]
    (y, g), _ = pseudo_targets(scores, 1, max_weight=3.0)
    logs = [np.log1p((s - 0.4) / (0.55 - 0.4)) for s in scores]
    (y_ref, g_ref), _ = pseudo_labels_many(logs, 1)[0]
    np.testing.assert_allclose(y, y_ref)
    np.testing.assert_allclose(g, np.minimum(g_ref, 3.0))
    assert g.max() == 3.0
    (raw, _), _ = pseudo_targets(scores, 1, score_transform="none", max_weight=None)
    np.testing.assert_allclose(raw, pseudo_labels_many(scores, 1)[0][0][0])


def test_ranking_agreement_splits_fault_and_nominal_steps():
    from faultbed.models.distill import ranking_agreement

    rng = np.random.default_rng(1)
    t = rng.normal(size=2000)
    lab = np.zeros(2000, int)
    lab[1500:] = 1
    t[1500:] += 5.0  # the Teacher scores every fault step above the nominal ones
    # A Student that orders the fault steps like the Teacher, and nominal ones at random.
    s = t.copy()
    s[:1500] = rng.normal(size=1500)
    r = ranking_agreement(s, t, lab)
    assert r["fault"] == pytest.approx(1.0)
    assert abs(r["nominal"]) < 0.1
    assert r["top_auroc"] == pytest.approx(1.0)
    # ... keeps about what the nominal-blind reference keeps, far below 1 over all steps
    assert r["all"] == pytest.approx(r["nominal_blind"], abs=0.05)
    assert r["all"] < 0.8
    # non-finite pairs are left out, not propagated
    s2 = s.copy()
    s2[:10] = np.nan
    assert np.isfinite(ranking_agreement(s2, t, lab)["all"])
    # a reversed Student reads negative on fault steps
    assert ranking_agreement(-t, t, lab)["fault"] == pytest.approx(-1.0)


def test_ranking_agreement_refuses_bad_input():
    from faultbed.models.distill import ranking_agreement

    with pytest.raises(ValueError, match="shapes"):
        ranking_agreement(np.zeros(3), np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="top"):
        ranking_agreement(np.zeros(3), np.zeros(3), np.zeros(3), top=1.5)
    # no fault step: the fault-only Spearman is NaN, the rest is defined
    r = ranking_agreement(np.arange(5.0), np.arange(5.0), np.zeros(5))
    assert np.isnan(r["fault"]) and r["nominal"] == pytest.approx(1.0)
