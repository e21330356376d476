"""The TSPulse Teacher on a tiny model built from a TSPulseConfig (no downloads)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faultbed.models.augment import augment
from faultbed.models.teacher import load_teacher, make_teacher
from faultbed.models.teacher.tspulse import TSPulseTeacher

pytest.importorskip("tsfm_public")

CHANNELS = tuple(f"ch{i}" for i in range(6))


def correlated(n: int, seed: int) -> np.ndarray:
    """Six channels driven by two smooth latent signals plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    latent = np.stack(
        [np.sin(2 * np.pi * 0.5 * t + rng.uniform(0, 6)), np.cos(2 * np.pi * 0.2 * t)], axis=1
    )
    mix = np.array([[1.0, 0.0], [0.8, 0.3], [0.0, 1.0], [0.5, -0.5], [2.0, 1.0], [-1.0, 0.2]])
    x = latent @ mix.T + 0.05 * rng.normal(size=(n, 6))
    return x * [1.0, 10.0, 0.1, 1.0, 100.0, 3.0] + [0.0, 5.0, -2.0, 0.0, 300.0, 1.0]


def tiny_config(**kw):
    from tsfm_public.models.tspulse import TSPulseConfig

    fields = dict(
        context_length=64,
        patch_length=8,
        patch_stride=8,
        d_model=8,
        decoder_d_model=8,
        num_layers=1,
        decoder_num_layers=1,
        patch_register_tokens=2,
        fuse_fft=True,
        scaling=None,
        fft_applied_on="raw_ts",
    )
    fields.update(kw)
    return TSPulseConfig(**fields)


def tiny_teacher(channels=CHANNELS, **kw) -> TSPulseTeacher:
    opts = dict(max_steps=60, batch_size=64, eval_every=20, lr=5e-3, device="cpu")
    opts.update(kw)
    return make_teacher("tspulse", channels, model_config=tiny_config(), **opts)


@pytest.fixture(scope="module")
def train():
    return [correlated(2000, s) for s in range(3)]


@pytest.fixture(scope="module")
def fitted(train) -> TSPulseTeacher:
    return tiny_teacher().fit(train, seed=0)


def test_fit_summary_and_eval_mode(fitted):
    assert fitted.context_length == 64 and fitted.fold
    assert fitted.fit_summary["steps"] > 0
    assert fitted.fit_summary["stopped"] in ("max_steps", "early")
    assert not fitted.model.training


def test_user_mask_reaches_every_sub_module(fitted):
    from transformers import PretrainedConfig

    configs = [
        v
        for m in fitted.model.modules()
        for v in vars(m).values()
        if isinstance(v, PretrainedConfig) and hasattr(v, "mask_type")
    ]
    assert len(configs) >= 3 and all(c.mask_type == "user" for c in configs)
    # The reconstruction of a masked patch cannot depend on the patch's own values:
    # with random training masks left on, or our mask ignored, it would.
    z = fitted.scaler.transform(correlated(64, 9))[:, [2]].astype(np.float32)[None]
    other = z.copy()
    other[0, 24:32, 0] += 5.0
    a = fitted.stitched_reconstruction(z)
    b = fitted.stitched_reconstruction(other)
    for head in ("time", "fft"):
        np.testing.assert_allclose(a[head][0, 24:32], b[head][0, 24:32], atol=1e-5)
        assert not np.allclose(a[head][0, 40:48], b[head][0, 40:48], atol=1e-5)


def test_scores_finite_one_per_step(fitted):
    x = correlated(1000, 10)
    x[100:150, 3] = np.nan
    s = fitted.score(x)
    assert s.shape == (1000,) and s.dtype == np.float64 and np.isfinite(s).all()
    stats = fitted.last_score_stats
    assert stats["computed_channel_steps"] > 0 and stats["throughput"] > 0


def test_higher_on_an_injected_fault_than_around(fitted):
    x = correlated(1500, 11)
    rng = np.random.default_rng(0)
    x[700:760, 1] += 3 * x[:, 1].std() * rng.normal(size=60)  # a noise burst
    s = fitted.score(x)
    assert s[700:760].mean() > 3 * np.median(np.r_[s[400:650], s[810:1100]])


def test_vus_pr_on_injected_faults_above_constant(fitted):
    from TSB_AD.evaluation.basic_metrics import generate_curve

    scores, labels = [], []
    for a in augment(correlated(2000, 12), 2, seed=3):
        scores.append(fitted.score(a.data))
        labels.append(a.label())
    s, lab = np.concatenate(scores), np.concatenate(labels).astype(int)
    vus = generate_curve(lab, s, 25, version="opt", thre=250)[-1]
    const = generate_curve(lab, np.zeros_like(s), 25, version="opt", thre=250)[-1]
    assert vus > 2 * const


@pytest.mark.exact
def test_cache_serves_unchanged_units_identically(fitted):
    x = correlated(640, 13)
    first = fitted.score(x)
    assert fitted.last_score_stats["cached_units"] == 0
    y = x.copy()
    y[100:110, 0] += 50.0  # touches one window of one channel
    fitted.score(y)
    stats = fitted.last_score_stats
    assert stats["computed_channel_steps"] == 64  # one (window, channel) unit
    assert fitted.score(x).tobytes() == first.tobytes()


@pytest.mark.exact
def test_save_load_round_trip_identical(fitted, tmp_path):
    fitted.save(tmp_path / "t")
    names = sorted(p.name for p in (tmp_path / "t").iterdir())
    assert names == ["config.json", "faultbed.json", "model.safetensors"]
    doc = json.loads((tmp_path / "t" / "faultbed.json").read_text())
    assert doc["kind"] == "tspulse" and doc["channels"] == list(CHANNELS)
    back = load_teacher(tmp_path / "t")
    x = correlated(700, 14)
    assert back.score(x).tobytes() == fitted.score(x).tobytes()


def test_pretrained_weights_directory_any_channel_count(fitted, train, tmp_path):
    # A plain Hugging Face directory, as pretrained weights come.
    fitted.model.save_pretrained(str(tmp_path / "hf"))
    t = TSPulseTeacher(CHANNELS, weights=tmp_path / "hf", device="cpu").fit(train, seed=0)
    assert t.fit_summary["stopped"] == "pretrained" and t.fit_summary["steps"] == 0
    x = correlated(700, 15)
    # Same weights, same scaling and calibration data: the same scores.
    np.testing.assert_allclose(t.score(x), fitted.score(x), rtol=1e-6)
    # Channel-independent weights serve another channel count.
    four = TSPulseTeacher(CHANNELS[:4], weights=tmp_path / "hf", device="cpu")
    four.fit([s[:, :4] for s in train], seed=0)
    assert np.isfinite(four.score(x[:, :4])).all()


@pytest.mark.exact
def test_same_seed_same_model(train):
    a = tiny_teacher(max_steps=10).fit(train, seed=3)
    b = tiny_teacher(max_steps=10).fit(train, seed=3)
    x = correlated(300, 1)
    assert a.score(x).tobytes() == b.score(x).tobytes()


@pytest.mark.exact
def test_ensemble_round_trip(train, tmp_path):
    from faultbed.models.teacher.ensemble import EnsembleTeacher

    ens = make_teacher(
        "ensemble",
        CHANNELS,
        tspulse=dict(model_config=tiny_config(), max_steps=10, batch_size=32, device="cpu"),
        pca=dict(window=8),
    ).fit(train, seed=0)
    x = correlated(500, 2)
    s = ens.score(x)
    assert s.shape == (500,) and np.isfinite(s).all()
    ens.save(tmp_path / "e")
    back = load_teacher(tmp_path / "e")
    assert isinstance(back, EnsembleTeacher)
    assert back.score(x).tobytes() == s.tobytes()


def test_bad_inputs(fitted, tmp_path):
    with pytest.raises(ValueError, match="has 5 channels, the Teacher was built for 6"):
        fitted.score(np.zeros((100, 5)))
    with pytest.raises(ValueError, match="shorter than the Teacher's window of 64"):
        fitted.score(np.zeros((63, 6)))
    with pytest.raises(OSError, match="no such weights directory"):
        TSPulseTeacher(CHANNELS, weights=tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(OSError, match=r"no config\.json"):
        TSPulseTeacher(CHANNELS, weights=tmp_path / "empty")
    (tmp_path / "ttm").mkdir()
    (tmp_path / "ttm" / "config.json").write_text(json.dumps({"model_type": "tinytimemixer"}))
    with pytest.raises(ValueError, match="expected 'tspulse'"):
        TSPulseTeacher(CHANNELS, weights=tmp_path / "ttm")
    fitted.model.config.to_json_file(str(tmp_path / "empty" / "config.json"))
    (tmp_path / "empty" / "pytorch_model.bin").write_bytes(b"not loaded")
    with pytest.raises(OSError, match="pickled weights"):
        TSPulseTeacher(CHANNELS, weights=tmp_path / "empty")
    with pytest.raises(ValueError, match="mode must be"):
        TSPulseTeacher(CHANNELS, mode="weird")


def test_mix_channel_weights_need_their_channel_count(train, tmp_path):
    t = make_teacher(
        "tspulse",
        CHANNELS,
        mode="mix_channel",
        model_config=tiny_config(mode="mix_channel", decoder_mode="mix_channel"),
        max_steps=5,
        batch_size=16,
        device="cpu",
    ).fit(train, seed=0)
    assert not t.fold and np.isfinite(t.score(correlated(200, 0))).all()
    t.model.save_pretrained(str(tmp_path / "mix"))
    with pytest.raises(ValueError, match="mix_channel TSPulse for 6 channels cannot score 4"):
        TSPulseTeacher(CHANNELS[:4], weights=tmp_path / "mix")


@pytest.mark.slow
def test_default_model_quality_on_injected_faults():
    """The default architecture, one minute of training: far above a constant score."""
    from TSB_AD.evaluation.basic_metrics import generate_curve

    t = make_teacher("tspulse", CHANNELS, time_budget_s=60.0, device="cpu")
    t.fit([correlated(6000, s) for s in range(3)], seed=0)
    scores, labels = [], []
    for a in augment(correlated(4000, 12), 2, seed=3):
        scores.append(t.score(a.data))
        labels.append(a.label())
    s, lab = np.concatenate(scores), np.concatenate(labels).astype(int)
    vus = generate_curve(lab, s, 25, version="opt", thre=250)[-1]
    const = generate_curve(lab, np.zeros_like(s), 25, version="opt", thre=250)[-1]
    assert vus > max(0.4, 3 * const)


_TWO_THREAD_FIT = """
import hashlib, numpy as np
from faultbed.models.teacher import make_teacher
rng = np.random.default_rng(0)
x = np.cumsum(rng.normal(size=(3000, 12)), axis=0) * 0.1
print("ready", flush=True)
t = make_teacher("tspulse", tuple(f"c{i}" for i in range(12)), max_steps=8, context_length=128,
                 d_model=8, num_layers=2, decoder_num_layers=1, eval_every=4, threads=2)
t.fit([x[:1500], x[1500:]], seed=0, time_budget_s=600)
print(hashlib.sha256(t.score(x).tobytes()).hexdigest())
"""


@pytest.mark.exact
def test_two_threads_two_processes_same_bytes():
    # torch's multi-threaded CPU kernels may reduce in a varying order; without its
    # deterministic kernels this fit gave different bits in two processes
    import contextlib
    import io
    import subprocess
    import sys

    # two processes at once, this one and a fresh one (torch is already imported here:
    # a second fresh process would only add its ~8 s of imports); each of their two
    # threads also competes for the cores
    proc = subprocess.Popen(
        [sys.executable, "-c", _TWO_THREAD_FIT], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline() == "ready\n"  # imports done: both fit at once
    here = io.StringIO()
    with contextlib.redirect_stdout(here):
        exec(_TWO_THREAD_FIT, {})
    there = "ready\n" + proc.communicate(timeout=600)[0]
    assert proc.returncode == 0
    assert here.getvalue() == there and len(there.split()[-1]) == 64
