"""The replay experiment: the stream, every method, twins, the tau sweep."""

from __future__ import annotations

import numpy as np
import pytest

from detector.baselines import NaiveRLSStudent
from detector.experiment import (
    MethodRun,
    MissionSpan,
    Stream,
    evaluate_methods,
    fill_warmup,
    replay,
    replay_methods,
    tau_sweep,
)
from models.student import Student, StudentConfig
from scenarios.recording import Recording, time_base

CH = ("a", "b")


def _series(rng, n, fault=None):
    t = np.arange(n)
    x = np.c_[np.sin(t / 15.0), np.cos(t / 7.0)] + 0.1 * rng.normal(size=(n, 2))
    label = np.zeros(n, dtype=np.int8)
    if fault is not None:
        x[fault[0] : fault[1], 0] += 1.5
        label[fault[0] : fault[1]] = 1
    return x, label


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(0)
    train, _ = _series(rng, 1500)
    y = np.convolve(np.abs(train[:, 0]), np.ones(5) / 5, "same")
    cfg = StudentConfig(window=20, n_kernels=84, stride=2, channels=CH)
    student = Student.fit([train], [y], [np.ones(len(y))], cfg)
    naive = NaiveRLSStudent.fit(
        [train], [y], [np.ones(len(y))], channels=CH, answer_to_target=student.answer_to_target
    )
    x, label = _series(rng, 1200, fault=(500, 800))
    twin = x.copy()
    twin[500:800, 0] -= 1.5
    return student, naive, x, twin, label


def _recording(x, label, name):
    n = len(x)
    return Recording(
        time_base(n), x, list(CH), label, [name if v else "" for v in label], {"seed": 0}
    )


def test_stream_concatenates_missions_and_checks_twins():
    rng = np.random.default_rng(1)
    a, la = _series(rng, 300, fault=(100, 150))
    b, lb = _series(rng, 200, fault=(50, 60))
    recs = [_recording(a, la, "f"), _recording(b, lb, "g")]
    twins = [_recording(a, 0 * la, ""), _recording(b, 0 * lb, "")]
    s = Stream.from_recordings(recs, twins, ["m1", "m2"], ["f", "g"])
    assert s.n_steps == 500 and s.missions[1] == MissionSpan("m2", 300, 500, "g")
    assert s.label.sum() == 60 and s.window > 0
    summary = s.summary()
    assert summary["missions"][0]["ratio"] == pytest.approx(50 / 300)
    with pytest.raises(ValueError, match="twin has shape"):
        Stream.from_recordings(recs, [twins[1], twins[0]], ["m1", "m2"], ["f", "g"])
    with pytest.raises(ValueError, match="its twin has fault labels"):
        Stream.from_recordings(recs, recs, ["m1", "m2"], ["f", "g"])
    with pytest.raises(ValueError, match="nothing to detect"):
        Stream.from_recordings(twins, twins, ["m1", "m2"], ["", ""])


def test_replay_strategies_count_interventions_and_leave_the_student_alone(setup):
    student, _, x, _, label = setup
    feats = student.stream_features(x)
    w0 = student.head.w.copy()
    static = replay(student, feats, label, "none")
    assert static.interventions == 0
    assert np.allclose(static.score[19:], student.score(x)[19:])
    every = replay(student, feats, label, "uncertainty", tau=0.0)
    assert every.interventions == len(x) - 19  # every scored step asks at tau = 0
    never = replay(student, feats, label, "uncertainty", tau=1e9)
    assert never.interventions == 0 and np.allclose(never.score, static.score)
    rnd = replay(student, feats, label, "random", p=0.05, seed=2)
    assert 20 < rnd.interventions < 100
    assert np.array_equal(rnd.asked, replay(student, feats, label, "random", p=0.05, seed=2).asked)
    assert np.array_equal(student.head.w, w0) and student.head.n_updates == 0
    # Learning from the oracle moves the score up on the fault.
    assert every.score[600:800].mean() - every.score[:400].mean() > (
        static.score[600:800].mean() - static.score[:400].mean()
    )


def test_replay_methods_and_evaluation_end_to_end(setup):
    student, naive, x, twin, label = setup
    feats, twin_feats = student.stream_features(x), student.stream_features(twin)
    noise = 0.1 * np.random.default_rng(5).random(len(x))
    teacher = {"faulty": noise + (x[:, 0] - twin[:, 0]), "twin": noise}
    faulty, tw = replay_methods(
        student,
        naive,
        feats,
        twin_feats,
        naive.features(x),
        naive.features(twin),
        label,
        teacher,
        tau=0.05,
        random_p=0.02,
        seed=0,
    )
    assert set(faulty) == set(tw) == {"teacher", "static", "uncertainty", "random", "naive_rls"}
    # The random Student and the naive RLS are asked at the same steps.
    assert np.array_equal(faulty["random"].asked, faulty["naive_rls"].asked)
    assert faulty["random"].interventions > 0
    missions = [MissionSpan("m", 0, len(x), "f")]
    ev = evaluate_methods(label, faulty, tw, window=20, every=300, missions=missions)
    assert ev["curve_steps"] == [300, 600, 900, 1200]
    for m in ev["methods"].values():
        assert 0 <= m["final"] <= 1 and 0 <= m["twin"] <= 1
    # This Teacher sees the fault's shift itself: it beats its twin by far.
    assert ev["methods"]["teacher"]["final"] > 0.9 > ev["methods"]["teacher"]["twin"]
    assert ev["methods"]["teacher"]["win_rate"] == 1.0


def test_tau_sweep_spans_asking_always_to_never(setup):
    student, _, x, _, label = setup
    feats = student.stream_features(x)
    rows = tau_sweep(student, feats, label, 20, [0.0, 1e9], seed=0)
    assert rows[0]["interventions"] == len(x) - 19 and rows[1]["interventions"] == 0
    assert any(r["pareto"] for r in rows)


def test_bad_scores_are_refused():
    label = np.r_[np.zeros(50), np.ones(50)].astype(np.int8)
    ok = MethodRun(np.zeros(100))
    bad = MethodRun(np.r_[np.zeros(99), np.nan])
    with pytest.raises(ValueError, match="x: 1 non-finite scores"):
        evaluate_methods(label, {"x": bad}, {"x": ok}, 10, 50, [])
    with pytest.raises(ValueError, match="90 scores for a stream of 100"):
        evaluate_methods(label, {"x": MethodRun(np.zeros(90))}, {"x": ok}, 10, 50, [])
    with pytest.raises(ValueError, match="no finite score"):
        fill_warmup(np.full(5, np.nan))


def test_static_run_equals_a_replay_without_feedback(setup):
    from detector.experiment import static_run

    student, _, x, _, label = setup
    feats = student.stream_features(x)
    a = static_run(student, feats)
    b = replay(student, feats, label, "none")
    assert np.allclose(a.score, b.score, atol=1e-9) and a.interventions == 0
