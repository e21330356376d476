"""The windowed-PCA reference Teacher: quality on injected faults, artifacts, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faultbed.models.augment import augment
from faultbed.models.teacher import load_teacher, make_teacher
from faultbed.models.teacher.pca import PCATeacher

CHANNELS = tuple(f"ch{i}" for i in range(6))


def correlated(n: int, seed: int) -> np.ndarray:
    """Six channels driven by two smooth latent signals plus noise (robot-like)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    latent = np.stack(
        [np.sin(2 * np.pi * 0.2 * t + rng.uniform(0, 6)), np.cos(2 * np.pi * 0.07 * t)], axis=1
    )
    mix = np.array([[1.0, 0.0], [0.8, 0.3], [0.0, 1.0], [0.5, -0.5], [2.0, 1.0], [-1.0, 0.2]])
    x = latent @ mix.T + 0.05 * rng.normal(size=(n, 6))
    return x * [1.0, 10.0, 0.1, 1.0, 100.0, 3.0] + [0.0, 5.0, -2.0, 0.0, 300.0, 1.0]


@pytest.fixture(scope="module")
def fitted() -> PCATeacher:
    train = [correlated(3000, s) for s in range(3)]
    return make_teacher("pca", CHANNELS, window=8).fit(train, seed=0)


def test_scores_finite_one_per_step(fitted):
    x = correlated(1234, 10)
    x[300:400, 2] = np.nan  # missing values follow the hold-last rule
    s = fitted.score(x)
    assert s.shape == (1234,) and s.dtype == np.float64 and np.isfinite(s).all()
    assert fitted.last_score_stats["throughput"] > 0


def test_higher_on_an_injected_fault_than_around(fitted):
    x = correlated(2000, 11)
    x[1000:1060, 1] += 3 * x[:, 1].std()  # a level shift on one channel
    s = fitted.score(x)
    assert s[1000:1060].mean() > 5 * np.median(np.r_[s[700:950], s[1110:1400]])


def test_vus_pr_on_the_augmentations_own_faults_far_above_constant(fitted):
    from TSB_AD.evaluation.basic_metrics import generate_curve

    held = correlated(3000, 12)
    scores, labels = [], []
    for a in augment(held, 2, seed=3):
        scores.append(fitted.score(a.data))
        labels.append(a.label())
    s, lab = np.concatenate(scores), np.concatenate(labels).astype(int)
    vus = generate_curve(lab, s, 25, version="opt", thre=250)[-1]
    const = generate_curve(lab, np.zeros_like(s), 25, version="opt", thre=250)[-1]
    # A constant score's VUS-PR is about the anomaly ratio.
    assert const < 0.3
    assert vus > max(0.6, 2.5 * const)


@pytest.mark.exact
def test_save_load_round_trip_identical(fitted, tmp_path):
    fitted.save(tmp_path / "t")
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["faultbed.json", "pca.npz"]
    back = load_teacher(tmp_path / "t")
    assert isinstance(back, PCATeacher) and back.channels == CHANNELS
    x = correlated(900, 13)
    assert back.score(x).tobytes() == fitted.score(x).tobytes()


@pytest.mark.exact
def test_same_seed_same_teacher():
    data = [correlated(1500, s) for s in range(2)]
    a = make_teacher("pca", CHANNELS, window=8, max_train_windows=300).fit(data, seed=5)
    b = make_teacher("pca", CHANNELS, window=8, max_train_windows=300).fit(data, seed=5)
    x = correlated(500, 3)
    assert a.score(x).tobytes() == b.score(x).tobytes()


def test_channel_mismatch_and_short_series(fitted):
    with pytest.raises(ValueError, match="has 5 channels, the Teacher was built for 6"):
        fitted.score(np.zeros((100, 5)))
    with pytest.raises(ValueError, match="shorter than the Teacher's window of 8"):
        fitted.score(np.zeros((7, 6)))
    with pytest.raises(ValueError, match="too short to hold out"):
        make_teacher("pca", CHANNELS, window=8).fit([correlated(40, 0)], seed=0)


def test_load_refuses_missing_foreign_and_tampered(fitted, tmp_path):
    with pytest.raises(OSError, match="no such Teacher directory"):
        load_teacher(tmp_path / "absent")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "config.json").write_text("{}")
    with pytest.raises(OSError, match="not a faultbed Teacher directory"):
        load_teacher(tmp_path / "foreign")
    (tmp_path / "foreign" / "faultbed.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="not a faultbed Teacher"):
        load_teacher(tmp_path / "foreign")
    d = tmp_path / "t"
    fitted.save(d)
    with pytest.raises(ValueError, match="expected 'tspulse'"):
        from faultbed.models.teacher.artifact import read_manifest

        read_manifest(d, "tspulse")
    arrays = dict(np.load(d / "pca.npz"))
    arrays["pca_mean"] = arrays["pca_mean"][:-1]
    np.savez(d / "pca.npz", **arrays)
    with pytest.raises(ValueError, match="pca_mean"):
        load_teacher(d)
    np.savez(d / "pca.npz", obj=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"pca\.npz"):
        load_teacher(d)


def test_unknown_teacher_and_bad_config():
    with pytest.raises(ValueError, match="unknown Teacher 'lstm'"):
        make_teacher("lstm", CHANNELS)
    with pytest.raises(ValueError, match="duplicate channel"):
        make_teacher("pca", ("a", "a"))
    with pytest.raises(ValueError, match="channel reduction"):
        make_teacher("pca", CHANNELS, window=8, reduce="median").fit([correlated(900, 0)], seed=0)
