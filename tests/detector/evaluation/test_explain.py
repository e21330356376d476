"""Attributions of a Student's score, and their hit rates against the twin's truth."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from faultbed.detector.evaluation.explain import (
    GROUPS,
    channel_auroc,
    explain_recording,
    random_hit_rate,
    summarise,
)
from faultbed.models.attribution import occlusion, top_channels, zscore
from faultbed.models.student import Student, StudentConfig
from faultbed.scenarios.schema import load_scenario

from tests.cli_helpers import run_cli
from tests.detector.online.test_online import make_series

CH4 = ("battery.current", "battery.voltage", "wheel.fl.current", "imu.gyro.z")


def test_the_random_reference_is_the_exact_chance():
    for n, a, k in [(6, 1, 3), (6, 2, 3), (7, 3, 2), (5, 5, 3), (5, 0, 3)]:
        draws = list(itertools.combinations(range(n), k))
        hit = sum(any(i < a for i in d) for d in draws) / len(draws)
        assert random_hit_rate(n, a, k) == pytest.approx(hit)


def test_attribution_auroc_is_the_pairwise_chance_with_ties_half():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(2, 12))
        a = rng.integers(0, 4, size=n).astype(float)  # ties on purpose
        names = [f"c{i}" for i in range(n)]
        blame = {c for c in names if rng.random() < 0.4}
        pos = [a[i] for i, c in enumerate(names) if c in blame]
        neg = [a[i] for i, c in enumerate(names) if c not in blame]
        got = channel_auroc(a, names, blame)
        if not pos or not neg:
            assert np.isnan(got)
            continue
        pairs = [(p > q) + 0.5 * (p == q) for p in pos for q in neg]
        assert got == pytest.approx(np.mean(pairs))
    # NaN attributions rank as 0; a reversed ranking is 0
    assert channel_auroc(np.array([np.nan, 1.0]), ["a", "b"], {"a"}) == 0.0


def test_top_channels_and_shares():
    assert top_channels(np.array([1.0, -5.0, 3.0]), ("a", "b", "c"), 2) == [
        ("c", 0.75), ("a", 0.25)]  # fmt: skip
    assert top_channels(np.zeros(2), ("a", "b"), 1) == [("a", 0.0)]


@pytest.fixture(scope="module")
def offset_student():
    """Trained to score |channel b| (test_online's series): a fault offsets b."""
    x, _ = make_series(100, 800)
    y = np.convolve(np.abs(x[:, 1]), np.ones(8) / 8, "same")
    cfg = StudentConfig(window=16, n_kernels=84, stride=2, fit_windows=64,
                        channels=("a", "b", "c"), level_features=True)  # fmt: skip
    return Student.fit([x], [y], [np.ones(len(y))], cfg, seed=0)


def test_occlusion_blames_the_channel_the_fault_moved_where_largest_z_cannot(offset_student):
    """b is a random walk: its offset is small against its own spread, so the largest-z
    baseline misses it, while occlusion asks the Student, which learnt to watch b."""
    x, label = make_series(7, 1200)
    steps = [s for s in np.flatnonzero(label) if s >= 15][10::40][:8]
    assert len(steps) == 8
    assert all(int(np.argmax(occlusion(offset_student, x, s))) == 1 for s in steps)
    z_hits = sum(int(np.argmax(zscore(offset_student, x, s))) == 1 for s in steps)
    assert z_hits < len(steps)
    # the z route is what it says: |x - mean| / scale of the step
    s = steps[0]
    z = np.abs(x[s] - offset_student.scaler.mean) / offset_student.scaler.scale
    assert np.allclose(zscore(offset_student, x, s), z)
    with pytest.raises(ValueError, match="needs a full window of 16 samples"):
        occlusion(offset_student, x, 3)


@pytest.fixture(scope="module")
def sim_student():
    recs = [load_scenario("nominal").with_duration(30).simulate(s) for s in (21, 22)]
    cols = [list(recs[0].channels).index(c) for c in CH4]
    xs = [r.data[:, cols] for r in recs]
    ys = [np.convolve(np.abs(x[:, 0] - x[:, 0].mean()), np.ones(8) / 8, "same") for x in xs]
    cfg = StudentConfig(window=16, n_kernels=84, stride=2, fit_windows=64, channels=CH4,
                        level_features=True)  # fmt: skip
    return Student.fit(xs, ys, [np.ones(len(y)) for y in ys], cfg, seed=0)


def test_hit_rates_per_window_against_the_twin(sim_student):
    s = load_scenario("power_drain").with_duration(30)
    f, t = s.simulate(3), s.twin().simulate(3)
    (row,) = explain_recording(sim_student, f, t, every_s=1.0)
    assert row["kind"] == "power_drain" and row["probes"] == 10 - 0  # 10 s window, 1 s apart
    # the battery's two channels are affected, of the Student's four
    assert row["affected_student_channels"] == 2
    assert row["random"] == pytest.approx(random_hit_rate(4, 2, 3)) == 1.0
    assert row["zscore"] == 1.0
    assert {"occlusion_auroc", "head_auroc", "zscore_auroc"} <= set(row)
    assert all(0 <= row[f"{r}_auroc"] <= 1 for r in ("occlusion", "head", "zscore"))
    (kind,) = summarise([row]).items()
    assert kind[0] == "power_drain" and kind[1]["windows"] == 1
    assert kind[1]["zscore_auroc"] == pytest.approx(row["zscore_auroc"])


def test_explain_cli_prints_the_top_channels_and_the_hit_rates(sim_student, tmp_path, capsys):
    path = tmp_path / "student.npz"
    sim_student.save(path)
    code, _, err = run_cli(capsys, "generate", "-s", "power_drain", "--seed", "3", "--duration",
                           "30", "--twin", "-o", str(tmp_path / "r"), "-q")  # fmt: skip
    assert code == 0, err
    rec, twin = (
        tmp_path / "r" / "power_drain_seed3.parquet",
        tmp_path / "r" / "power_drain_seed3_twin.parquet",
    )
    code, out, err = run_cli(capsys, "explain", str(path), str(rec), "--step", "700", "--twin",
                             str(twin))  # fmt: skip
    assert code == 0, err
    assert "step 700 (14.00 s), occlusion:" in out and "step 700 (14.00 s), largest z:" in out
    assert "step 700 (14.00 s), head:" in out and "step 700 (14.00 s), uncertainty:" in out
    assert "| occlusion | head | uncertainty | largest z |" in out
    assert "| power_drain | power_drain | 10 |" in out
    code, _, err = run_cli(capsys, "explain", str(path), str(rec), "--step", "1", "--top", "0")
    assert code == 2 and "--top: expected at least 1 channel" in err
    code, _, err = run_cli(capsys, "explain", str(path), str(rec), "--step", "3")
    assert code == 2 and "needs a full window of 16 samples" in err
    code, _, err = run_cli(capsys, "explain", str(path), str(rec))
    assert code == 2 and "give --step STEP" in err


def test_head_route_sums_to_the_score_and_maps_features_to_the_channels_they_read(
    offset_student,
):
    from faultbed.models.attribution import channel_map, head

    st = offset_student
    x, _ = make_series(8, 600)
    L = st.config.window
    M, phi0 = channel_map(st)
    # every input spread over its channels, the intercept over none
    rows = M.sum(axis=1)
    assert np.allclose(rows[: st.layout.constant_index], 1.0) and rows[-1] == 0.0
    for s in (40, 300, 555):
        a = head(st, x, s)
        score = st.score_features(st.stream_features(x[s - L + 1 : s + 1], L - 1, L))[0]
        base = st.score_features(phi0[None].astype(np.float32))[0]
        assert a.sum() == pytest.approx(score - base, rel=1e-6, abs=1e-9)
    # a feature that does not read a channel does not move when only that channel moves
    w = x[100 : 100 + L].copy()
    f0 = st.stream_features(w, L - 1, L)[0]
    for c in range(3):
        moved = w.copy()
        moved[:, c] += np.random.default_rng(c).normal(0, 2.0, L)
        changed = st.stream_features(moved, L - 1, L)[0] != f0
        assert changed.any() and not (changed & (M[:, c] == 0)).any(), c


def test_head_route_blames_the_channel_the_fault_moved(offset_student):
    from faultbed.models.attribution import head

    x, label = make_series(7, 1200)
    steps = [s for s in np.flatnonzero(label) if s >= 15][10::40][:8]
    hits = sum(int(np.argmax(head(offset_student, x, s))) == 1 for s in steps)
    z_hits = sum(int(np.argmax(zscore(offset_student, x, s))) == 1 for s in steps)
    assert hits > z_hits


@pytest.fixture(scope="module")
def residual_teacher():
    from faultbed.models.teacher import make_teacher

    recs = [load_scenario("nominal").with_duration(30).simulate(s) for s in (21, 22)]
    return make_teacher("residual", recs[0].channels).fit([r.data for r in recs], seed=0)


def test_residual_teacher_attribution_spreads_each_residual_over_its_channels(
    residual_teacher,
):
    s = load_scenario("power_drain").with_duration(30)
    rec = s.simulate(3)
    t = residual_teacher
    inner = t.inner
    e = inner._exceedance(inner.residuals(rec.data[:, t._keep]))
    names = list(rec.channels)
    step = int(20 * rec.sample_rate_hz)  # inside the drain's window (10-20 s of 30)
    for blame in ("needs", "measured", "both"):
        a = t.channel_attribution(rec.data, blame=blame)
        assert a.shape == (rec.n_samples, len(names))
        np.testing.assert_allclose(a.sum(axis=1), e.sum(axis=1), rtol=1e-12)
        # the Teacher never reads a duplicate channel, so it never blames one
        assert not a[:, [names.index(c) for c in GROUPS]].any()
    # the drain sets off the power balance: blamed on the battery's own channels when
    # the predicted side takes the blame, shared with the eight wheel channels otherwise
    top = names[int(np.argmax(t.channel_attribution(rec.data, blame="measured")[step]))]
    assert top in ("battery.current", "battery.voltage")
    spread = t.channel_attribution(rec.data, blame="needs")[step]
    assert spread[names.index("battery.current")] == pytest.approx(
        spread[names.index("wheel.fl.voltage")], rel=0.2
    )
    with pytest.raises(ValueError, match="blame must be one of"):
        t.channel_attribution(rec.data, blame="all")


def test_the_teachers_attribution_is_scored_at_the_same_probes(sim_student, residual_teacher):
    s = load_scenario("gnss_jamming").with_duration(30)
    f, tw = s.simulate(3), s.twin().simulate(3)
    from faultbed.scenarios.truth import ground_truth

    (row,) = explain_recording(sim_student, f, tw, teacher=residual_teacher)
    (window,) = ground_truth(f, tw)["windows"]
    blame = set(window["affected"]) | {s for c in window["affected"] for s in GROUPS.get(c, ())}
    n = sum(1 for c in f.channels if c in blame)
    assert row["teacher_random"] == pytest.approx(random_hit_rate(len(f.channels), n, 3))
    # none of the Student's four channels is a GNSS one; the Teacher reads them
    assert row["affected_student_channels"] == 0 and row["teacher"] > row["teacher_random"]
    assert set(summarise([row])["gnss_jamming"]) >= {"teacher", "teacher_random"}


def test_reconstruction_teachers_attribute_the_values_their_score_combines():
    from faultbed.models.teacher import make_teacher

    x = np.random.default_rng(0).normal(size=(600, 3))
    x[300:340, 2] += 4.0
    t = make_teacher("pca", ("a", "b", "c"), window=8, reduce="max").fit([x[:300]], seed=0)
    a = t.channel_attribution(x)
    np.testing.assert_allclose(a.max(axis=1), t.score(x))


def test_explain_cli_scores_a_teacher_beside_the_student(
    sim_student, residual_teacher, tmp_path, capsys
):
    student, teacher = tmp_path / "student.npz", tmp_path / "teacher"
    sim_student.save(student)
    residual_teacher.save(teacher)
    gen = ["generate", "-s", "gnss_jamming", "--seed", "3", "--duration", "30", "--twin"]
    code, _, err = run_cli(capsys, *gen, "-o", str(tmp_path / "r"), "-q")
    assert code == 0, err
    rec = tmp_path / "r" / "gnss_jamming_seed3.parquet"
    twin = tmp_path / "r" / "gnss_jamming_seed3_twin.parquet"
    code, out, err = run_cli(capsys, "explain", str(student), str(rec), "--twin", str(twin),
                             "--teacher", str(teacher))  # fmt: skip
    assert code == 0, err
    assert "| Teacher | random (Teacher's channels) |" in out
    assert "| gnss_jamming | gnss_jamming | 14 |" in out
    code, _, err = run_cli(capsys, "explain", str(student), str(rec), "--step", "700",
                           "--teacher", str(teacher))  # fmt: skip
    assert code == 2 and "--teacher scores the Teacher against the truth" in err


def test_a_teachers_stored_ranks_score_as_the_teacher_itself(sim_student, residual_teacher):
    # faultbed run stores the Teacher's rank of every channel beside its scores and
    # scores the explanations from them, without loading the Teacher again: the same
    # hit rates and, ties shared as the ranks keep them, the same AUROC
    from scipy.stats import rankdata

    s = load_scenario("power_drain").with_duration(30)
    f, tw = s.simulate(4), s.twin().simulate(4)
    a = np.nan_to_num(residual_teacher.channel_attribution(f.data))
    assert (np.diff(np.sort(a, axis=1), axis=1) == 0).any()  # ties to keep
    ranks = rankdata(-a, method="min", axis=1).astype(np.int16)
    direct = explain_recording(sim_student, f, tw, teacher=residual_teacher, routes=("head",))
    stored = explain_recording(sim_student, f, tw, teacher_rank=ranks, routes=("head",))
    assert stored == direct and "occlusion" not in stored[0]
    assert 0.5 < stored[0]["teacher_auroc"] <= 1
    with pytest.raises(ValueError, match="teacher_rank: expected"):
        explain_recording(sim_student, f, tw, teacher_rank=ranks[:, :3])
    with pytest.raises(ValueError, match="unknown attribution route 'lime'"):
        explain_recording(sim_student, f, tw, routes=("lime",))


def test_a_teacher_reading_a_channel_the_recording_lacks_is_refused(sim_student):
    class Elsewhere:
        kind = "other"
        channels = ("battery.current", "lidar.range")

        def channel_attribution(self, x):  # pragma: no cover - refused before
            raise AssertionError("never called")

    s = load_scenario("power_drain").with_duration(30)
    f, tw = s.simulate(3), s.twin().simulate(3)
    with pytest.raises(ValueError, match=r"lacks the Teacher's channel 'lidar\.range'"):
        explain_recording(sim_student, f, tw, teacher=Elsewhere())
    with pytest.raises(ValueError, match="a teacher or its ranks, not both"):
        explain_recording(sim_student, f, tw, teacher=Elsewhere(), teacher_rank=np.zeros((1, 3)))


def test_uncertainty_route_sums_to_the_uncertainty_above_the_calibration_window(
    sim_student,
):
    from faultbed.models.attribution import channel_map, uncertainty

    s = load_scenario("power_drain").with_duration(30)
    rec = s.simulate(5)
    cols = [list(rec.channels).index(c) for c in sim_student.channels]
    x = rec.data[:, cols]
    L = sim_student.config.window
    _, phi0 = channel_map(sim_student)
    for step in (L - 1, 700, 1200):
        att = uncertainty(sim_student, x, step)
        phi = sim_student.stream_features(x[step - L + 1 : step + 1], L - 1, L)[0]
        want = sim_student.head.uncertainty(phi) - sim_student.head.uncertainty(phi0)
        assert att.shape == (len(sim_student.channels),)
        assert att.sum() == pytest.approx(want, rel=1e-8, abs=1e-14)
    # P x is the head's own product: the closed form on the full P
    v = np.random.default_rng(1).normal(size=sim_student.head.k)
    np.testing.assert_allclose(sim_student.head.times(v), sim_student.head.P @ v, rtol=1e-10)
