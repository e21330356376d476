"""The physics-residual Teacher: least squares, causality, NaN GNSS, artifacts, and
the duplicate channels every Teacher drops."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from faultbed.models.teacher import load_teacher, make_teacher
from faultbed.models.teacher.duplicates import (
    DUPLICATE_CHANNELS,
    DUPLICATE_NAMES,
    WithoutDuplicates,
    independent_channels,
)
from faultbed.models.teacher.residual import SPECS, ResidualTeacher, least_squares
from faultbed.scenarios.schema import load_scenario

WHEELS = ("fl", "fr", "rl", "rr")
POWER_CHANNELS = (
    *(f"wheel.{w}.{k}" for w in WHEELS for k in ("voltage", "current")),
    "battery.voltage",
    "battery.current",
)


@pytest.fixture(scope="module")
def sims():
    """Three short nominal missions, a power drain mission and its twin (about 3 s)."""
    nominal = load_scenario("nominal").with_duration(24.0)
    train = [nominal.simulate(s) for s in (11, 12, 13)]
    drain = load_scenario("power_drain").with_duration(30.0)
    return train, drain.simulate(21), drain.twin().simulate(21)


@pytest.fixture(scope="module")
def fitted(sims):
    train, _, _ = sims
    channels = train[0].channels
    return make_teacher("residual", channels).fit([r.data for r in train], seed=0)


# ---------------------------------------------------------------- least squares
def test_least_squares_equals_numpy_lstsq_and_recovers_the_relation():
    rng = np.random.default_rng(0)
    a = np.c_[rng.normal(size=(500, 3)) * [1.0, 100.0, 0.01], np.ones(500)]
    b_true = np.array([2.0, -0.5, 300.0, 7.0])
    y = a @ b_true + 0.01 * rng.normal(size=500)
    b = least_squares(a, y)
    ref, *_ = np.linalg.lstsq(a, y, rcond=None)
    np.testing.assert_allclose(b, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b, b_true, rtol=1e-2)


def test_least_squares_skips_missing_rows_and_refuses_too_few():
    a = np.c_[np.arange(10.0), np.ones(10)]
    y = 3 * np.arange(10.0) - 1
    y[[2, 5]] = np.nan
    np.testing.assert_allclose(least_squares(a, y), [3.0, -1.0], atol=1e-12)
    with pytest.raises(ValueError, match="1 usable rows for 2 coefficients"):
        least_squares(a[:1], y[:1])


def synthetic_power(n: int, seed: int) -> np.ndarray:
    """Wheel voltages/currents and a battery obeying a known power balance."""
    rng = np.random.default_rng(seed)
    cols = {}
    p_pos = np.zeros(n)
    p_neg = np.zeros(n)
    for w in WHEELS:
        u = 10 * np.sin(np.arange(n) / (40 + 5 * rng.random())) + rng.normal(size=n)
        i = 3 * np.cos(np.arange(n) / 25) + rng.normal(size=n)
        cols[f"wheel.{w}.voltage"], cols[f"wheel.{w}.current"] = u, i
        p_pos += np.clip(u * i, 0, None)
        p_neg += np.clip(u * i, None, 0)
    v = 26 + 0.1 * rng.normal(size=n)
    power = 1.06 * p_pos + 0.93 * p_neg + 45.0 + 0.2 * rng.normal(size=n)
    cols["battery.voltage"], cols["battery.current"] = v, power / v
    return np.stack([cols[c] for c in POWER_CHANNELS], axis=1)


def test_power_balance_coefficients_are_the_least_squares_solution():
    train = [synthetic_power(2000, s) for s in range(3)]
    t = ResidualTeacher(POWER_CHANNELS, residuals=["power_balance"], warmup=10).fit(train)
    # The closed-form reference on the very rows the Teacher fits (before the hold-out).
    rows_a, rows_y = [], []
    for x in train:
        k = round(0.75 * x.shape[0])
        c = dict(zip(POWER_CHANNELS, x.T, strict=True))
        p = np.stack([c[f"wheel.{w}.voltage"] * c[f"wheel.{w}.current"] for w in WHEELS])
        a = np.c_[np.clip(p, 0, None).sum(0), np.clip(p, None, 0).sum(0), np.ones(x.shape[0])]
        rows_a.append(a[10:k])
        rows_y.append((c["battery.voltage"] * c["battery.current"])[10:k])
    ref, *_ = np.linalg.lstsq(np.concatenate(rows_a), np.concatenate(rows_y), rcond=None)
    np.testing.assert_allclose(t.coef_["power_balance"], ref, rtol=1e-9)
    np.testing.assert_allclose(t.coef_["power_balance"], [1.06, 0.93, 45.0], rtol=5e-3)
    # A 30 W drain on held-out data stands far above the nominal score.
    x = synthetic_power(2000, 9)
    x[1000:, POWER_CHANNELS.index("battery.current")] += 30.0 / 26.0
    s = t.score(x)
    assert s[1100:].min() > 10 * np.quantile(s[200:1000], 0.99)


# ---------------------------------------------------------------- the protocol
@pytest.mark.exact
def test_causal_future_samples_do_not_change_past_scores(fitted, sims):
    _, drain, _ = sims
    x = drain.data.copy()
    s = fitted.score(x)
    t0 = 700
    y = x.copy()
    rng = np.random.default_rng(1)
    y[t0:] = y[t0:] * (1 + rng.normal(size=y[t0:].shape)) + 5.0
    s2 = fitted.score(y)
    np.testing.assert_array_equal(s[:t0], s2[:t0])
    assert not np.allclose(s[t0:], s2[t0:])
    # A truncated recording scores its steps as the whole one does.
    np.testing.assert_allclose(fitted.score(x[:t0]), s[:t0], rtol=1e-12, atol=1e-12)


def test_one_finite_score_per_step_with_nan_gnss(fitted, sims):
    _, _, twin = sims
    ch = list(twin.channels)
    x = twin.data.copy()
    for c in ("gnss.east", "gnss.north", "gnss.up", "gnss.speed", "gnss.course", "gnss.hdop"):
        x[400:700, ch.index(c)] = np.nan
    s = fitted.score(x)
    assert s.shape == (x.shape[0],) and s.dtype == np.float64 and np.isfinite(s).all()
    # Losing the fix, never seen on nominal data, is evidence.
    assert s[450:700].min() > np.quantile(fitted.score(twin.data), 0.99)
    assert fitted.last_score_stats["steps_per_s"] > 0


@pytest.mark.exact
def test_power_drain_scores_above_its_twin(fitted, sims):
    _, drain, twin = sims
    sf, st = fitted.score(drain.data), fitted.score(twin.data)
    lab = drain.label.astype(bool)
    assert lab.any()
    assert np.median(sf[lab]) > 5 * st.max()
    np.testing.assert_array_equal(sf[: np.argmax(lab)], st[: np.argmax(lab)])


def test_missing_channel_named():
    with pytest.raises(ValueError, match=re.escape("needs channel 'battery.soc'")):
        ResidualTeacher(POWER_CHANNELS, residuals=["power_balance", "battery_voltage"])
    with pytest.raises(ValueError, match="unknown residual 'power'"):
        ResidualTeacher(POWER_CHANNELS, residuals=["power"])
    with pytest.raises(ValueError, match="smooth must be"):
        ResidualTeacher(POWER_CHANNELS, residuals=["power_balance"], smooth=0)


def test_no_residual_reads_a_duplicate_channel():
    for spec in SPECS:
        assert not set(spec.needs) & DUPLICATE_NAMES, spec.name


# ---------------------------------------------------------------- artifacts
@pytest.mark.exact
def test_save_load_round_trip_identical(fitted, sims, tmp_path):
    _, drain, _ = sims
    assert isinstance(fitted, WithoutDuplicates)  # the recording has duplicates
    fitted.save(tmp_path / "t")
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["faultbed.json", "residual.npz"]
    doc = json.loads((tmp_path / "t" / "faultbed.json").read_text())
    assert doc["kind"] == "residual" and set(doc["dropped_channels"]) == DUPLICATE_NAMES
    back = load_teacher(tmp_path / "t")
    assert isinstance(back, WithoutDuplicates) and back.channels == fitted.channels
    assert back.score(drain.data).tobytes() == fitted.score(drain.data).tobytes()
    inner = ResidualTeacher.load(tmp_path / "t")
    assert inner.channels == independent_channels(fitted.channels)


@pytest.mark.exact
def test_corrupt_or_missing_files_refused(fitted, tmp_path):
    d = tmp_path / "t"
    fitted.save(d)
    manifest = (d / "faultbed.json").read_text()
    arrays = (d / "residual.npz").read_bytes()
    with np.load(d / "residual.npz") as z:
        good = {k: z[k] for k in z.files}

    (d / "faultbed.json").unlink()
    with pytest.raises(OSError, match=re.escape("no faultbed.json")):
        load_teacher(d)
    (d / "faultbed.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_teacher(d)
    doc = json.loads(manifest)
    del doc["smooth"]
    (d / "faultbed.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="missing field 'smooth'"):
        load_teacher(d)
    doc = json.loads(manifest)
    doc["combine"] = "median"
    (d / "faultbed.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="combine must be one of"):
        load_teacher(d)
    doc = json.loads(manifest)
    doc["input_channels"] = ["a"]
    (d / "faultbed.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="'input_channels'"):
        load_teacher(d)

    (d / "faultbed.json").write_text(manifest)
    (d / "residual.npz").write_bytes(arrays[: len(arrays) // 2])
    with pytest.raises(ValueError, match=re.escape("not a plain .npz")):
        load_teacher(d)
    bad = dict(good, scale=good["scale"][:-1])
    np.savez(d / "residual.npz", **bad)
    with pytest.raises(ValueError, match="array 'scale' should have shape"):
        load_teacher(d)
    bad = dict(good, **{"coef.power_balance": np.zeros(7)})
    np.savez(d / "residual.npz", **bad)
    with pytest.raises(ValueError, match=re.escape("'coef.power_balance' should have shape")):
        load_teacher(d)
    bad = dict(good, centre=np.full_like(good["centre"], np.nan))
    np.savez(d / "residual.npz", **bad)
    with pytest.raises(ValueError, match="must be finite float64"):
        load_teacher(d)
    (d / "residual.npz").unlink()
    with pytest.raises(OSError, match=re.escape("residual.npz: missing")):
        load_teacher(d)


# ---------------------------------------------------------------- duplicates
@pytest.mark.exact
def test_duplicates_hold_on_a_simulated_recording(sims):
    """Each listed duplicate is what the simulator writes: a fixed function of others."""
    rec = sims[0][0]
    c = {n: rec.data[:, i] for i, n in enumerate(rec.channels)}
    np.testing.assert_array_equal(c["battery.power"], c["battery.voltage"] * c["battery.current"])
    speeds = np.stack([c[f"wheel.{w}.speed"] for w in WHEELS], axis=1)
    for odom in ("odom.v", "odom.w"):
        b, *_ = np.linalg.lstsq(speeds, c[odom], rcond=None)
        np.testing.assert_allclose(speeds @ b, c[odom], atol=1e-9)
    # HDOP comes from the geometry of the satellites in view, not from their number:
    # one satellite count shows several HDOP values, so it is no duplicate
    sats, hdop = c["gnss.sats"], c["gnss.hdop"]
    ok = np.isfinite(hdop)
    assert any(np.unique(hdop[ok & (sats == n)]).size > 1 for n in np.unique(sats[ok]))
    assert "gnss.hdop" not in {n for n, _ in DUPLICATE_CHANNELS}
    for w in WHEELS:
        torque, current = c[f"wheel.{w}.torque"], c[f"wheel.{w}.current"]
        k = float(torque @ current / (current @ current))
        # Exactly proportional up to the current sensor's own noise.
        assert np.std(torque - k * current) / np.std(torque) < 0.05
    assert {n for n, _ in DUPLICATE_CHANNELS} <= set(rec.channels)


@pytest.mark.exact
def test_every_teacher_ignores_the_duplicates(sims):
    train, drain, _ = sims
    ch = train[0].channels
    t = make_teacher("pca", ch, window=8).fit([r.data for r in train], seed=0)
    assert isinstance(t, WithoutDuplicates)
    assert t.inner.channels == independent_channels(ch) and len(t.inner.channels) < len(ch)
    x = drain.data.copy()
    s = t.score(x)
    for name in DUPLICATE_NAMES:
        x[:, list(ch).index(name)] = 1e6  # a duplicate's value is never read
    assert t.score(x).tobytes() == s.tobytes()
    with pytest.raises(ValueError, match="has 3 channels"):
        t.score(x[:, :3])
    with pytest.raises(ValueError, match="every channel given is a duplicate"):
        make_teacher("pca", ("battery.power", "odom.v"))


# ---------------------------------------------------------------- the CLI
def _cli(argv) -> int:
    from faultbed.detector.cli import main

    try:
        main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)
    return 0


def test_cli_fits_and_scores_the_residual_teacher(sims, tmp_path, capsys):
    from faultbed.scenarios.recording import Recording

    train, drain, _ = sims
    (tmp_path / "nom").mkdir()
    for i, r in enumerate(train):
        r.write(tmp_path / "nom" / f"nom{i}.parquet")
    drain.write(tmp_path / "drain.parquet")
    few = drain.channels[:4]
    Recording(drain.t, drain.data[:, :4], few, drain.label, drain.fault, {}).write(
        tmp_path / "few.parquet"
    )
    fit = ["teacher", "fit", "--teacher", "residual", "--quiet", "--recordings"]
    assert _cli([*fit, str(tmp_path / "nom"), "--out", str(tmp_path / "t")]) == 0
    assert "residual Teacher fitted on 3 recordings" in capsys.readouterr().out
    score = ["teacher", "score", "--teacher", str(tmp_path / "t"), "--quiet"]
    assert _cli([*score, str(tmp_path / "drain.parquet"), "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "drain.scores.parquet").is_file()
    capsys.readouterr()
    assert _cli([*fit, str(tmp_path / "few.parquet"), "--out", str(tmp_path / "t2")]) == 2
    err = capsys.readouterr().err
    assert "needs channel" in err and "Traceback" not in err
    assert not (tmp_path / "t2" / "faultbed.json").exists()


def test_run_config_accepts_the_residual_kind_and_its_options(tmp_path):
    from faultbed.detector.pipeline.config import load_config

    p = tmp_path / "my.toml"
    p.write_text("[teacher]\nkinds = ['residual', 'pca']\n[teacher.residual]\nsmooth = 10\n")
    cfg = load_config(p)
    assert cfg.teachers == ("residual", "pca")
    assert cfg.teacher_options("residual") == {"smooth": 10}
    t = make_teacher("residual", POWER_CHANNELS, residuals=["power_balance"], smooth=10)
    assert t.smooth == 10.0


# ---------------------------------------------------------------- nominal shift
def _mission(name: str, seed: int, *, twin: bool = False, **spec_changes):
    """A library scenario's mission, 60 s, with its nominal conditions replaced."""
    import dataclasses

    from faultbed.scenarios.mission import simulate

    sc = load_scenario(name).with_duration(60.0)
    sc = sc.twin() if twin else sc
    m = sc.get()
    spec = dataclasses.replace(m.spec, **spec_changes)
    return simulate(spec, m.seed(seed), m.faults, scenario=sc.metadata(m))


@pytest.fixture(scope="module")
def narrow():
    """Fitted on three nominal missions whose charges lie in [0.64, 0.78] at 20 C."""
    train = [
        _mission("nominal", 4100 + i, battery_soc=[s, s])
        for i, s in enumerate((0.648, 0.685, 0.78))
    ]
    t = make_teacher("residual", train[0].channels).fit([r.data for r in train], seed=0)
    inside = _mission("nominal", 77, battery_soc=[0.7, 0.7])
    return t, float(np.quantile(t.score(inside.data), 0.99))


def _auroc(fault: np.ndarray, twin: np.ndarray) -> float:
    """P(a fault step's score > the twin's same step), ties counted half."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(fault, twin).statistic) / (fault.size * twin.size)


@pytest.mark.parametrize(
    "shift",
    [
        {"battery_soc": [0.55, 0.55]},  # below the training charges
        {"battery_soc": [0.95, 0.95]},  # above them
        {"ambient_temp_c": 35.0},  # another ambient than the training missions' 20 C
    ],
    ids=["soc-0.55", "soc-0.95", "ambient-35C"],
)
def test_a_shifted_mission_stays_nominal_and_its_faults_still_separate(narrow, shift):
    """Fitted on a narrow band of charges at one temperature, scored outside it: the
    battery residual read 20 to 160 standard deviations at every step, and the motor
    law (its temperature terms unidentifiable at one ambient) 7 to 8."""
    teacher, inside_p99 = narrow
    twin = teacher.score(_mission("overload", 77, twin=True, **shift).data)
    # the fault-free twin scores like an in-range nominal mission, not 20 x above it
    assert np.quantile(twin, 0.99) <= 2.0 * inside_p99, (np.quantile(twin, 0.99), inside_p99)
    for kind in ("overload", "power_drain"):
        f = _mission(kind, 77, **shift)
        tw = _mission(kind, 77, twin=True, **shift)
        lab = f.label > 0
        auc = _auroc(teacher.score(f.data)[lab], teacher.score(tw.data)[lab])
        assert auc >= 0.9, (kind, auc)


def test_ocv_knots_keep_their_spacing_and_the_residual_stands_aside_outside():
    from faultbed.models.teacher.residual import SOC_KNOT_SPACING, SOC_MARGIN, soc_knots

    rng = np.random.default_rng(0)
    soc = np.r_[
        0.648 + 0.002 * rng.random(500),
        0.685 + 0.002 * rng.random(500),
        0.78 + 0.002 * rng.random(500),
    ]
    k = soc_knots(soc, 6)
    assert np.all(np.diff(k) >= SOC_KNOT_SPACING - 1e-12) and k.size >= 2
    assert k[0] == pytest.approx(np.quantile(soc, 0.001)) and k[-1] == pytest.approx(
        np.quantile(soc, 0.999)
    )
    assert SOC_MARGIN > 0


def test_a_saved_knot_count_outside_its_bounds_is_refused(fitted, tmp_path):
    d = tmp_path / "t"
    fitted.save(d)
    path = d / "residual.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    for bad in (np.array([0.7]), np.linspace(0.6, 0.9, 7)):
        np.savez(path, **{**arrays, "soc_knots": bad})
        with pytest.raises(ValueError, match="'soc_knots' should have shape"):
            load_teacher(d)
