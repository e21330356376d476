"""Pretraining TSPulse, and the pretrained weights faultbed ships (no downloads)."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

pytest.importorskip("tsfm_public")

from faultbed.models.teacher import make_teacher
from faultbed.models.teacher.pretrain import (
    BUILTIN,
    HASHED,
    MANIFEST,
    pretrain_defaults,
    pretrain_tspulse,
    sha256_file,
    verify_pretrained,
    write_pretrained,
)

from tests.cli_helpers import run_cli

CHANNELS = tuple(f"ch{i}" for i in range(4))
TINY = dict(
    context_length=32,
    patch_length=8,
    d_model=8,
    num_layers=1,
    decoder_num_layers=1,
    model_config={"patch_register_tokens": 2},
    batch_windows=4,
    val_windows=8,
    eval_every=2,
    device="cpu",
)


def corpus(n_series: int, seed: int, n: int = 400) -> list[np.ndarray]:
    """Four channels, two of them mixtures of the other two, plus noise."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_series):
        t = np.arange(n) / 50.0
        a = np.sin(2 * np.pi * 0.4 * t + rng.uniform(0, 6))
        b = np.cos(2 * np.pi * 0.15 * t + rng.uniform(0, 6))
        x = np.stack([a, b, a + b, 2 * a - b], axis=1)
        out.append(x + 0.05 * rng.normal(size=x.shape))
    return out


def state(teacher) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in teacher.model.state_dict().items()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    t, summary = pretrain_tspulse(
        corpus(3, 0), corpus(1, 1), CHANNELS, seed=3, max_steps=6, patience=50, **TINY
    )
    d = tmp_path_factory.mktemp("pre") / "w"
    doc = write_pretrained(
        t,
        d,
        summary=summary,
        corpus={"train_seeds": [0, 1, 2], "val_seeds": [3]},
        command="faultbed teacher pretrain --test",
        settings={"seed": 3},
    )
    return t, summary, d, doc


# ------------------------------------------------------------------ shipped weights
@pytest.mark.exact
def test_shipped_weights_verify_and_load():
    doc = verify_pretrained(BUILTIN)
    for name in HASHED:
        assert sha256_file(BUILTIN / name) == doc["sha256"][name]
    size = (BUILTIN / "model.safetensors").stat().st_size
    assert size == doc["weights_bytes"] and size < 2 * 2**20
    t = make_teacher("tspulse", doc["channels"], weights="builtin", device="cpu")
    assert t.pretrained is not None and t.pretrained["sha256"] == doc["sha256"]
    cfg = t.model.config
    for key in ("context_length", "d_model", "num_layers", "mode", "scaling"):
        assert getattr(cfg, key) == doc["model_config"][key]
    assert t.settings["mode"] == doc["model_config"]["mode"]
    assert t.settings["revin"] == (doc["model_config"]["scaling"] == "revin")
    # The manifest says how it was made and what it was trained on.
    assert doc["corpus"]["train_seeds"] and doc["corpus"]["val_seeds"]
    seeds = doc["corpus"]["train_seeds"] + doc["corpus"]["val_seeds"]
    assert min(seeds) >= 9_000_000 and len(set(seeds)) == len(seeds)
    assert set(doc["corpus"]["train_seeds"]).isdisjoint(doc["corpus"]["val_seeds"])
    assert doc["command"].startswith("faultbed teacher pretrain")
    assert math.isfinite(doc["training"]["final_val_loss"])
    assert doc["training"]["steps"] > 0 and doc["training"]["wall_s_total"] > 0


def test_pretrain_defaults_are_declared_once_and_are_the_builtins():
    """The command line's defaults are pretrain_tspulse's keywords, and those are the
    architecture of the shipped weights (a change of one shows in the others)."""
    from faultbed.detector.cli.teacher import pretrain_command

    d = pretrain_defaults()
    dest = {"max_time": "max_time_s", "decoder_layers": "decoder_num_layers"}
    seen = 0
    for opt in pretrain_command.params:
        key = dest.get(opt.name, opt.name)
        if key in d:
            assert opt.default == d[key], opt.name
            seen += 1
    assert seen >= 14
    cfg = json.loads((BUILTIN / "config.json").read_text())
    for key in ("patch_length", "context_length", "d_model", "num_layers", "mode"):
        assert cfg[key] == d[key], key
    assert cfg["decoder_num_layers"] == d["decoder_num_layers"]


def test_shipped_weights_zero_shot_scores_nominal_data():
    doc = verify_pretrained(BUILTIN)
    n_ch = len(doc["channels"])
    rng = np.random.default_rng(0)
    length = doc["model_config"]["context_length"]
    x = np.cumsum(rng.normal(size=(6 * length, n_ch)), axis=0) * 0.01
    t = make_teacher("tspulse", doc["channels"], weights="builtin", device="cpu")
    t.fit([x], seed=0)
    assert t.fit_summary["stopped"] == "pretrained" and t.fit_summary["steps"] == 0
    s = t.score(x)
    assert s.shape == (x.shape[0],) and np.all(np.isfinite(s))


@pytest.mark.exact
def test_teacher_fitted_from_builtin_saves_and_reloads_identically(tmp_path):
    # The pipeline fits, saves and reloads the Teacher before scoring.
    from faultbed.models.teacher import load_teacher

    doc = verify_pretrained(BUILTIN)
    n_ch = len(doc["channels"])
    length = doc["model_config"]["context_length"]
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(size=(5 * length, n_ch)), axis=0) * 0.01
    t = make_teacher("tspulse", doc["channels"], weights="builtin", device="cpu", threads=1)
    t.fit([x], seed=0)
    t.save(tmp_path / "teacher")
    back = load_teacher(tmp_path / "teacher")
    assert back.settings["mode"] == "mix_channel" and back.pretrained is None
    y = x[::-1].copy()
    np.testing.assert_array_equal(back.score(y), t.score(y))


def test_builtin_serves_whole_recordings_through_make_teacher():
    # make_teacher drops the duplicate channels; the model was pretrained on the rest.
    doc = verify_pretrained(BUILTIN)
    full = ["battery.power", *doc["channels"], "odom.v"]
    t = make_teacher("tspulse", full, weights="builtin", device="cpu", threads=1)
    assert list(t.inner.channels) == doc["channels"]
    length = doc["model_config"]["context_length"]
    x = np.cumsum(np.random.default_rng(2).normal(size=(4 * length, len(full))), axis=0) * 0.01
    t.fit([x], seed=0)
    assert t.score(x).shape == (x.shape[0],)


def test_builtin_refuses_other_channels():
    doc = verify_pretrained(BUILTIN)
    names = list(doc["channels"])
    names[1] = "not.a.channel"
    with pytest.raises(ValueError, match=r"channel 1 is .*'not\.a\.channel'"):
        make_teacher("tspulse", names, weights="builtin", device="cpu")


# ------------------------------------------------------------------ tampering
@pytest.mark.exact
def test_tampered_weights_are_refused(tmp_path):
    d = tmp_path / "w"
    shutil.copytree(BUILTIN, d)
    doc = json.loads((d / MANIFEST).read_text())
    raw = bytearray((d / "model.safetensors").read_bytes())
    raw[-5] ^= 0xFF  # one byte of one weight
    (d / "model.safetensors").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"model\.safetensors: sha256 .* does not match") as e:
        make_teacher("tspulse", doc["channels"], weights=d, device="cpu")
    assert "\n" not in str(e.value)


@pytest.mark.exact
def test_wrong_manifest_sha_is_refused(tmp_path):
    d = tmp_path / "w"
    shutil.copytree(BUILTIN, d)
    doc = json.loads((d / MANIFEST).read_text())
    doc["sha256"]["config.json"] = "0" * 64
    (d / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"config\.json: sha256 .* does not match"):
        verify_pretrained(d)
    del doc["sha256"]["config.json"]
    (d / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="field 'sha256'"):
        make_teacher("tspulse", doc["channels"], weights=d, device="cpu")


def test_missing_weights_file_is_refused(tmp_path):
    d = tmp_path / "w"
    shutil.copytree(BUILTIN, d)
    (d / "model.safetensors").unlink()
    with pytest.raises(OSError, match=r"no model\.safetensors"):
        verify_pretrained(d)


# ------------------------------------------------------------------ pretraining
@pytest.mark.exact
def test_pretrain_writes_a_complete_manifest(tiny):
    t, summary, d, doc = tiny
    assert summary["steps"] == 6 and summary["stopped"] == "max_steps"
    assert summary["device"] == "cpu" and summary["val_windows"] == TINY["val_windows"]
    assert len(summary["val_history"]) == 3 and len(summary["train_history"]) == 3
    back = verify_pretrained(d)
    assert back["sha256"] == doc["sha256"]
    for key in (
        "channels",
        "model_config",
        "training",
        "corpus",
        "command",
        "machine",
        "corpus_scaling",
        "weights_bytes",
    ):
        assert key in back, key
    assert back["channels"] == list(CHANNELS)
    assert back["model_config"]["mode"] == "mix_channel"
    assert back["training"]["final_val_loss"] == summary["val_history"][-1]
    assert back["training"]["seed"] == 3
    # It loads as a zero-shot Teacher for its channels.
    teacher = make_teacher("tspulse", CHANNELS, weights=d, device="cpu")
    ref = state(t)
    for k, v in state(teacher).items():
        np.testing.assert_array_equal(v, ref[k])


def test_pretrain_same_seed_same_weights(tiny):
    t, *_ = tiny
    again, _ = pretrain_tspulse(
        corpus(3, 0), corpus(1, 1), CHANNELS, seed=3, max_steps=6, patience=50, **TINY
    )
    other, _ = pretrain_tspulse(
        corpus(3, 0), corpus(1, 1), CHANNELS, seed=4, max_steps=6, patience=50, **TINY
    )
    a, b, c = state(t), state(again), state(other)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], c[k]) for k in a)


def test_early_stopping_stops():
    # With lr = 0 the validation loss never improves: it stops after `patience` evaluations.
    opts = {**TINY, "lr": 0.0}
    _, summary = pretrain_tspulse(
        corpus(2, 0), corpus(1, 1), CHANNELS, seed=0, max_steps=500, patience=3, **opts
    )
    assert summary["stopped"] == "early"
    assert summary["steps"] == 2 * (1 + 3)
    assert summary["best_step"] == 2


def test_pretrain_bad_arguments():
    x, v = corpus(2, 0), corpus(1, 1)
    for bad in (float("nan"), float("inf"), -1.0, 0.0):
        with pytest.raises(ValueError, match="max_time_s must be a positive number"):
            pretrain_tspulse(x, v, CHANNELS, seed=0, max_time_s=bad, **TINY)
    with pytest.raises(ValueError, match="need training and validation"):
        pretrain_tspulse(x, [], CHANNELS, seed=0, max_steps=1, **TINY)
    with pytest.raises(ValueError, match="device must be"):
        pretrain_tspulse(x, v, CHANNELS, seed=0, max_steps=1, **{**TINY, "device": "tpu"})


def test_cuda_device_without_gpu_is_one_clear_error():
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present: the error path for a missing GPU cannot be reached")
    with pytest.raises(ValueError, match="torch sees no GPU"):
        pretrain_tspulse(
            corpus(2, 0), corpus(1, 1), CHANNELS, seed=0, max_steps=1, **{**TINY, "device": "cuda"}
        )


def test_auto_device_trains_where_torch_can():
    import torch

    _, summary = pretrain_tspulse(
        corpus(2, 0), corpus(1, 1), CHANNELS, seed=0, max_steps=2, **{**TINY, "device": "auto"}
    )
    assert summary["device"] == ("cuda" if torch.cuda.is_available() else "cpu")


# ------------------------------------------------------------------ CLI
def run(argv, capsys):
    return run_cli(capsys, *argv)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--max-time", "nan"], "--max-time must be a positive finite"),
        (["--max-time", "inf"], "--max-time must be a positive finite"),
        (["--max-time", "-5"], "--max-time must be a positive finite"),
        (["--duration", "0"], "--duration must be a positive finite"),
        (["--device", "gpu"], "'gpu' is not one of"),
        (["--missions", "1"], "--missions must be at least 2"),
        (["--missions", "4", "--val-missions", "4"], "must leave training missions"),
        (["--max-steps", "0"], "--max-steps must be at least 1"),
        (["--lr", "nan"], "--lr must be a positive finite"),
        (["--threads", "0"], "--threads must be at least 1"),
    ],
)
def test_cli_bad_inputs_exit_2_one_line(args, message, capsys, tmp_path):
    out = tmp_path / "w"
    code, _, err = run(["teacher", "pretrain", "--out", str(out), *args, "-q"], capsys)
    assert code == 2
    assert message in err and err.count("\n") == 1
    assert not out.exists()  # nothing written before the inputs were checked


def test_cli_cuda_without_gpu(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    code, _, err = run(
        ["teacher", "pretrain", "--out", str(tmp_path / "w"), "--device", "cuda", "-q"], capsys
    )
    assert code == 2 and "torch sees no GPU" in err and err.count("\n") == 1


# ------------------------------------------------------------------ input scaling
def test_builtin_scales_with_its_corpus_and_fit_refits():
    doc = verify_pretrained(BUILTIN)
    length = doc["model_config"]["context_length"]
    rng = np.random.default_rng(3)
    x = 5.0 + np.cumsum(rng.normal(size=(4 * length, len(doc["channels"]))), axis=0) * 0.01
    auto = make_teacher("tspulse", doc["channels"], weights="builtin", device="cpu", threads=1)
    auto.fit([x], seed=0)
    assert auto.fit_summary["scaling"] == "corpus"
    np.testing.assert_array_equal(auto.scaler.mean, doc["corpus_scaling"]["mean"])
    np.testing.assert_array_equal(auto.scaler.scale, doc["corpus_scaling"]["scale"])
    refit = make_teacher(
        "tspulse", doc["channels"], weights="builtin", scaling="fit", device="cpu", threads=1
    )
    refit.fit([x], seed=0)
    assert refit.fit_summary["scaling"] == "fit"
    # Fitted on the training split only (the held-out part calibrates).
    from faultbed.models.teacher.artifact import holdout_split

    part, _ = holdout_split([x], refit.holdout, length)
    np.testing.assert_allclose(refit.scaler.mean, np.concatenate(part).mean(axis=0))
    np.testing.assert_allclose(refit.scaler.scale, np.concatenate(part).std(axis=0))


def test_corpus_scaling_needs_weights_that_carry_one():
    with pytest.raises(ValueError, match=r"scaling = 'corpus' needs .*from scratch has none"):
        make_teacher("tspulse", CHANNELS, scaling="corpus", device="cpu")
    with pytest.raises(ValueError, match=r"scaling must be one of .*'global'"):
        make_teacher("tspulse", CHANNELS, scaling="global", device="cpu")


def _charge_missions(scenario: str, charges, seed: int, *, twin: bool = False):
    from faultbed.scenarios.schema import load_scenario

    out = []
    for i, soc in enumerate(charges):
        scen = load_scenario(scenario).with_duration(30.0)
        scen = scen.with_conditions({"battery_soc": [soc, soc]})
        out.append((scen.twin() if twin else scen).simulate(seed + i))
    return out


def test_zero_shot_teacher_holds_outside_its_training_charge_band():
    # Issue 23's report, for TSPulse: fitted on missions whose charges span 0.70-0.72,
    # a refitted scaling put a 0.95 charge 15 standard deviations out and the twin in
    # alarm on every step. The corpus scaling keeps the twin under the threshold
    # and still separates a GNSS jamming window from the twin's same steps.
    train = [r.data for r in _charge_missions("nominal", (0.70, 0.71, 0.72), 7100)]
    calib = _charge_missions("nominal", (0.71,), 7200)[0].data
    faulty = _charge_missions("gnss_jamming", (0.95,), 7300)[0]
    twin = _charge_missions("gnss_jamming", (0.95,), 7300, twin=True)[0]
    lab = faulty.label > 0
    share = {}
    for scaling in ("auto", "fit"):
        t = make_teacher(
            "tspulse", faulty.channels, weights="builtin", scaling=scaling, device="cpu"
        ).fit(train, seed=0)
        threshold = np.quantile(t.score(calib), 0.999)
        tw = t.score(twin.data)
        share[scaling] = float(np.mean(tw >= threshold))
        if scaling == "auto":
            assert np.median(t.score(faulty.data)[lab]) > 2 * np.quantile(tw[lab], 0.99)
    assert share["auto"] < 0.05
    # The same missions with the refitted scaling: the defect this guards against.
    assert share["fit"] > 0.5
