"""The evaluation protocol: seams, scored steps, exact random budgets, fronts, alarms,
intervals, and a pipeline run that proves no test recording reaches a fit, a
calibration or a selection."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from faultbed.detector.evaluation.protocol import (
    WINDUP_EDGES,
    alarm_metrics,
    answers_to_reach,
    best_within,
    front_at,
    method_metrics,
    run_seed,
    student_features,
)
from faultbed.detector.evaluation.stats import claim, mean_ci
from faultbed.detector.evaluation.streams import MissionSpan, SeedStream
from faultbed.detector.online.strategies import ScheduledFeedback, random_schedule
from faultbed.models.student import Student
from scipy import stats as st

from tests.detector.online.test_online import CHANNELS, L, build_student, make_series


@dataclasses.dataclass
class Rec:
    """The few attributes of a Recording the protocol reads."""

    data: np.ndarray
    label: np.ndarray
    channels: tuple[str, ...] = CHANNELS
    sample_rate_hz: float = 50.0

    @property
    def n_samples(self) -> int:
        return self.data.shape[0]


def make_stream(seed: int = 0, n_missions: int = 3, n: int = 600) -> SeedStream:
    faulty, twins = [], []
    for i in range(n_missions):
        x, lab = make_series(seed + i, n)
        rng = np.random.default_rng(100 + seed + i)
        tw = x.copy()
        tw[lab == 1, 1] = 0.05 * np.cumsum(rng.normal(size=int(lab.sum())))  # no offset
        faulty.append(Rec(x, lab))
        twins.append(Rec(tw, np.zeros(n, dtype=np.int8)))
    names = [f"m{i}" for i in range(n_missions)]
    return SeedStream.from_recordings(faulty, twins, names, ["offset"] * n_missions)


@pytest.fixture(scope="module")
def student(tmp_path_factory) -> Student:
    return Student.load(build_student(tmp_path_factory.mktemp("s") / "student.npz"))


def test_no_window_crosses_a_mission_seam(student) -> None:
    stream = make_stream()
    feats = student_features(student, stream)
    scored = stream.scored(L)
    # every mission's first L - 1 rows have no window, whatever came before them
    for sp in stream.missions:
        assert not scored[sp.start : sp.start + L - 1].any()
        assert scored[sp.start + L - 1 : sp.end].all()
        alone = student.stream_features(stream.faulty[stream.missions.index(sp)])
        assert np.array_equal(feats[sp.start : sp.end], alone, equal_nan=True)
    assert np.array_equal(np.isfinite(feats).all(axis=1), scored)
    # the concatenated stream would have windows across the seam: they differ
    joined = student.stream_features(np.concatenate(stream.faulty))
    s2 = stream.missions[1].start
    assert np.isfinite(joined[s2]).all() and not np.isfinite(feats[s2]).all()


def test_random_schedule_asks_exactly_p_of_the_scored_steps_in_time() -> None:
    scored = np.ones(5000, dtype=bool)
    scored[:99] = False
    scored[2000:2099] = False
    for p in (0.0, 0.001, 0.01, 0.2):
        m = random_schedule(scored, p, delay_steps=100, seed=3)
        assert m.size == scored.sum() and m.sum() == round(p * scored.sum())
        steps = np.flatnonzero(scored)[m]
        assert (steps + 100 < scored.size).all()  # every answer arrives before the end
    a, b = random_schedule(scored, 0.01, 0, 7), random_schedule(scored, 0.01, 0, 7)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        random_schedule(scored, 1.5, 0, 0)
    s = ScheduledFeedback(m)
    s.set_state(s.get_state())
    assert np.array_equal(s.mask, m)


def _naive_and_teacher(stream: SeedStream, seed: int) -> tuple[object, dict[str, np.ndarray]]:
    """A naive RLS baseline fitted on a series of its own, and a Teacher's scores (the
    second channel's magnitude) on the stream and its twins."""
    from faultbed.detector.evaluation.baselines import NaiveRLSStudent

    x, _ = make_series(seed, 800)
    naive = NaiveRLSStudent.fit(
        [x], [np.abs(x[:, 1])], [np.ones(800)], channels=CHANNELS, answer_to_target=lambda v: v
    )
    teacher = {
        "faulty": np.concatenate([np.abs(r[:, 1]) for r in stream.faulty]),
        "twin": np.concatenate([np.abs(r[:, 1]) for r in stream.twin]),
    }
    return naive, teacher


def test_run_seed_reports_every_method_with_exact_budgets(student) -> None:
    stream = make_stream(seed=1)
    scored = stream.scored(L)
    naive, teacher = _naive_and_teacher(stream, 50)
    from faultbed.detector.evaluation.protocol import static_scores

    u = student.head.uncertainty_many(student_features(student, stream)[scored].astype(np.float64))
    tau = float(np.quantile(u, 0.95))
    res = run_seed(
        stream,
        student,
        naive,
        teacher,
        variant="directional",
        taus={"paper": tau, "bounded": tau, "directional": tau},
        sweep=[(1.0, tau), (2.0, 2 * tau)],
        random_p=0.02,
        p_sweep=[0.01, 0.02],
        operator={"name": "late", "delay_s": 0.1},
        thresholds={"teacher": 1.0, "student": 0.5, "naive": 0.5},
        seed=0,
        every=200,
        extras={
            "relative": {"variant": "paper", "setting": 2.0},
            "variable": {"variant": "bounded", "setting": 0.02},
            "randomized_variable": {"variant": "paper", "setting": 0.02},
            "split": {"variant": "bounded", "setting": 0.02},
            "margin": {"variant": "directional", "setting": 0.02},
            "novelty": {"variant": "paper", "setting": 1.0},
        },
        extra_options={
            "relative_half_life_s": 1.0,
            "variable_step": 0.05,
            "variable_window_s": 4,
            "variable_delta": 1.0,
            "split_share": 0.2,
            "score_threshold": 0.5,
        },
        tau_ref=tau,
    )
    M = res["methods"]
    n = int(scored.sum())
    # the other strategies: at their variant and setting, on the stream and its twins
    for name, v, x in (
        ("relative", "paper", 2.0),
        ("variable", "bounded", 0.02),
        ("randomized_variable", "paper", 0.02),
        ("split", "bounded", 0.02),
        ("margin", "directional", 0.02),
        ("novelty", "paper", 1.0),
    ):
        assert M[name]["variant"] == v and M[name]["setting"] == x
        assert M[name]["answered"] > 0 and 0 <= M[name]["twin_vus_pr"] <= 1
    # the budgeted ones keep to their budget (one question over, at most, per window)
    for name in ("variable", "randomized_variable", "split", "margin"):
        assert 0 < M[name]["asked"] <= (0.02 + 1 / 200) * n, name
    assert M["random"]["answered"] == M["random"]["asked"] == round(0.02 * n)
    assert M["random"]["twin_asked"] == M["random"]["asked"]  # the same schedule
    assert M["naive_random"]["answered"] == M["random"]["answered"]
    assert M["naive_uncertainty"]["asked"] == M["uncertainty"]["asked"]
    for key in ("constant", "teacher", "static", "uncertainty_paper", "uncertainty_bounded"):
        assert key in M
    assert M["uncertainty"]["variant"] == "directional"
    for m in M.values():
        assert 0 <= m["vus_pr"] <= 1 and 0 <= m["twin_vus_pr"] <= 1
        assert m["answered"] + m["dropped"] == m["asked"]
        assert len(m["per_mission"]) == 3
    # the static Student's score equals x'w on the scored steps
    feats = student_features(student, stream)
    assert np.allclose(static_scores(student, feats)[scored], feats[scored] @ student.head.w)
    # fronts start at the static Student, then one point per setting
    fu, fr = res["fronts"]["uncertainty"], res["fronts"]["random"]
    assert fu[0][:2] == (0, M["static"]["vus_pr"]) and len(fu) == 3
    assert [p[0] for p in fr[1:]] == [round(0.01 * n), round(0.02 * n)]
    assert fr[2][1] == M["random"]["vus_pr"]  # the main random run is the sweep's 2 %
    assert M["uncertainty"]["asked"] > 0
    assert 0 <= M["uncertainty"]["asked_in_fault"] <= 1
    # the oracle: random's budget, all answered, and better targeted than random
    fo = res["fronts"]["oracle"]
    assert M["oracle"]["answered"] == M["random"]["answered"]
    assert [p[0] for p in fo[1:]] == [p[0] for p in fr[1:]]
    # every onset asked (at once), the rest of its questions on nominal steps
    assert M["oracle"]["onset_coverage"] == 1.0
    assert M["oracle"]["first_question_delay_s"] == 0.0
    # the wind-up: one median per bin of answers, the first before any answer
    wu = M["uncertainty"]["windup"]
    assert len(wu) == len(WINDUP_EDGES) - 1 and np.isfinite(wu[0])


def test_alarm_metrics_delay_and_false_alarms_by_hand() -> None:
    label = np.zeros(1000, dtype=np.int8)
    label[200:300] = 1
    label[600:700] = 1
    score = np.zeros(1000)
    score[210:230] = 5  # first window found 10 steps late
    twin = np.zeros(1000)
    twin[[50, 51, 400, 800]] = 5  # three alarm onsets
    scored = np.ones(1000, dtype=bool)
    m = alarm_metrics(score, twin, label, scored, [MissionSpan("a", 0, 1000, "x")], 1.0, 50.0)
    assert m["detected"] == 0.5
    assert m["delay_s"] == pytest.approx(10 / 50)
    assert m["false_alarms_per_h"] == pytest.approx(3 / (1000 / 50 / 3600))
    assert m["alarm_share"] == pytest.approx(4 / 1000)  # four twin steps in alarm
    # an alarm that never ends: one onset, every scored step in alarm
    scored[:100] = False
    stuck = alarm_metrics(score, np.full(1000, 5.0), label, scored,
                          [MissionSpan("a", 0, 1000, "x")], 1.0, 50.0)  # fmt: skip
    assert stuck["false_alarms_per_h"] == pytest.approx(1 / (900 / 50 / 3600))
    assert stuck["alarm_share"] == 1.0


def test_fronts_interpolate_their_envelope() -> None:
    pts = [(0, 0.4), (100, 0.6), (50, 0.3), (200, 0.7)]  # (50, 0.3) is dominated
    assert front_at(pts, 50) == pytest.approx(0.5)
    assert best_within(pts, 150) == pytest.approx(0.6)
    assert answers_to_reach(pts, 0.65) == pytest.approx(150)
    assert np.isnan(answers_to_reach(pts, 0.8))
    assert np.isnan(front_at(pts, 250))


def test_intervals_are_students_t_and_verdicts_follow_them() -> None:
    v = [0.51, 0.58, 0.49, 0.66, 0.55]
    m = mean_ci(v)
    lo, hi = st.t.interval(0.95, len(v) - 1, loc=np.mean(v), scale=st.sem(v))
    assert (m["lo"], m["hi"]) == pytest.approx((lo, hi))
    assert claim([0.6, 0.7, 0.65], [0.5, 0.52, 0.49])["verdict"] == "holds"
    assert claim([0.4, 0.45, 0.42], [0.5, 0.52, 0.49])["verdict"] == "fails"
    assert claim([0.6, 0.4, 0.5], [0.5, 0.5, 0.5])["verdict"] == "not resolved"
    assert claim([0.9], [0.1])["verdict"] == "not resolved"  # one seed decides nothing
    # two seeds: t = 12.7, no interval and no verdict, however far apart the pair
    assert claim([0.9, 0.91], [0.1, 0.12])["verdict"] == "not resolved"


def test_intervals_stay_inside_the_range_of_their_figure() -> None:
    """The issue's leaderboard printed VUS-PR 0.910 [0.775, 1.044] and false alarms per
    hour 150.0 [-1755.9, 2055.9]: the cut keeps the t interval's inner end."""
    from faultbed.detector.evaluation.stats import FIGURE_BOUNDS, figure_ci, format_ci

    v = [0.99, 0.97, 1.0, 0.88]
    whole = mean_ci(v)
    cut = figure_ci("vus_pr", v)
    assert whole["hi"] > 1 and cut["hi"] == 1.0 and cut["lo"] == whole["lo"]
    fa = figure_ci("false_alarms_per_h", [0.0, 0.0, 600.0])
    assert fa["lo"] == 0.0 and fa["hi"] == mean_ci([0.0, 0.0, 600.0])["hi"] > 600
    assert FIGURE_BOUNDS["delay_s"][0] == 0 and FIGURE_BOUNDS["detected"] == (0.0, 1.0)
    two = figure_ci("vus_pr", [0.84, 0.98])
    assert np.isnan(two["lo"]) and np.isnan(two["hi"]) and two["n"] == 2
    assert format_ci(two) == "0.910 (2 seeds: no interval)"
    assert format_ci(cut) == f"{cut['mean']:.3f} [{cut['lo']:.3f}, 1.000]"
    assert format_ci(mean_ci([0.5])) == "0.500" and format_ci(mean_ci([])) == "n/a"


def test_no_test_recording_reaches_a_fit_a_calibration_or_a_selection(tmp_path, monkeypatch):
    """A small pipeline, in process; every recording read is traced with its callers."""
    from faultbed.detector.pipeline.config import load_config
    from faultbed.detector.pipeline.run import Pipeline
    from faultbed.scenarios.recording import Recording

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(
        """
[run]
jobs = 1
[train]
missions = 1
duration_s = 20.0
calibration_missions = 1
[validation]
seeds = 1
[test]
# one fault mission per seed: which recordings reach which code does not depend on
# how many (the paper's six would simulate 36 missions here)
scenario = "power_drain"
duration_s = 20.0
seeds = 2
[shift]
seeds = 1
duration_s = 20.0
[shift.conditions]
reference = {}
cold = { ambient_temp_c = 5.0 }
[augment]
n_aug = 1
[teacher]
kinds = ["pca"]
[student]
window = 20
n_kernels = 84
[online]
tau_sweep_scales = [1.0, 2.0]
random_p_sweep = [0.01]
operator_delay_s = 0.2
[ablation]
n_aug = []
"""
    )
    c = load_config(cfg)
    reads: list[tuple[str, set[str]]] = []
    original = Recording.read.__func__

    def traced(cls, path, *a, **k):
        # the callers' names from the frames themselves: inspect.stack() reads every
        # caller's source and cost 20 s over this run's reads
        names, f = set(), sys._getframe(1)
        for _ in range(39):  # the callers inspect.stack()[1:40] named
            if f is None:
                break
            names.add(f.f_code.co_name)
            f = f.f_back
        reads.append((str(path), names))
        return original(cls, path, *a, **k)

    monkeypatch.setattr(Recording, "read", classmethod(traced))
    pipe = Pipeline(c, out=tmp_path / "out", cache=tmp_path / "cache")
    _, results = pipe.run()
    sim = results["splits"]["simulator_seeds"]
    all_seeds = [s for v in sim.values() for s in v]
    assert len(all_seeds) == len(set(all_seeds))  # disjoint by construction
    test_paths = {p for p, _ in reads if "/fault-missions/" in p} - {
        p for p, names in reads if "validation" in names
    }
    assert test_paths, "the test missions were read"
    forbidden = {"fit", "distill", "calibration", "validation", "train_missions"}
    shift_paths = {p for p, _ in reads if "/shift-missions/" in p}
    assert shift_paths, "the shift missions were read"
    for p, names in reads:
        if p in test_paths or p in shift_paths:
            assert not (names & forbidden), (p, names & forbidden)
    assert pipe.access["test"].isdisjoint(pipe.access["fit"] | pipe.access["calibrate"])
    assert pipe.access["test"].isdisjoint(pipe.access["select"])
    # the shift missions are their own: no other split reads them, they read no other's
    others = set().union(*(pipe.access[k] for k in ("fit", "calibrate", "select", "test")))
    assert pipe.access["shift"] and pipe.access["shift"].isdisjoint(others)
    res = results["teachers"]["pca"]
    shift = res["shift"]
    assert set(shift["summary"]) == {"reference", "cold"} and shift["seeds"] == [5_000_000]
    cold = shift["summary"]["cold"]
    assert set(cold) == {"teacher", "static", "uncertainty"}
    assert 0 <= cold["static"]["auroc"]["power_drain"]["mean"] <= 1
    assert res["summary"]["n_seeds"] == 2
    r = res["summary"]["methods"]["random"]
    assert r["answered"]["mean"] == round(0.01 * res["summary"]["n_scored"]["mean"])
    assert Path(tmp_path / "out" / "report.md").is_file()


@pytest.mark.parametrize("rows", [1, L - 1, L, 37, 512])
def test_uncertainty_in_blocks_is_the_whole_series_one(student, rows: int) -> None:
    """Blocks carry the window and the last valid values across their seams: every
    full window gets the uncertainty it has in the whole series (the dense formula on
    the whole series' features), with gaps in the data crossing block boundaries and a
    channel missing from the start."""
    from faultbed.detector.evaluation.protocol import training_uncertainty, uncertainty_along

    x, _ = make_series(7, 300)
    x = x.copy()
    x[:130, 0] = np.nan  # no valid value yet: the channel reads its training mean
    x[140:175, 1] = np.nan  # a gap across several block seams
    x[200, 2] = np.inf
    f = student.stream_features(x)
    ok = np.isfinite(f).all(axis=1)
    F = f[ok].astype(np.float64)
    P = student.head.P
    dense = student.head.sigma2 * np.einsum("ij,jk,ik->i", F, P, F)
    got = uncertainty_along(student, (x[a : a + rows] for a in range(0, 300, rows)))
    assert got.shape == (300 - L + 1,) == dense.shape
    np.testing.assert_allclose(got, dense, rtol=1e-10)
    # The pipeline's calibration cuts each series into UNCERTAINTY_ROWS blocks: the
    # whole series' values to rounding. Not to the bit: the batch size changes the
    # dsymm call, and OpenBLAS's last bit depends on its kernel and the shape.
    blocks = training_uncertainty(student, [x, x[:50]])
    np.testing.assert_allclose(blocks[: got.size], uncertainty_along(student, [x]), rtol=1e-12)
    assert blocks.size == got.size + max(0, 50 - L + 1)
    # Its series start their windows afresh: the second is the first's head, alone.
    np.testing.assert_allclose(blocks[got.size :], training_uncertainty(student, [x[:50]]))


def test_targeting_metrics_on_a_hand_made_stream() -> None:
    """Question lift, onset coverage, first-question delay and questions per hour in
    fault windows and on nominal stretches, by hand on two missions of 100 s."""
    label = np.zeros(10_000, dtype=np.int8)
    label[2000:3000] = 1  # a 20 s fault in the first mission, onset at 40 s
    label[7000:8000] = 1  # one in the second, onset at 140 s
    missions = [MissionSpan("a", 0, 5000, "x"), MissionSpan("b", 5000, 10_000, "y")]
    st = SeedStream([np.zeros((5000, 1))] * 2, [np.zeros((5000, 1))] * 2, label, missions, 20)
    scored = np.ones(10_000, dtype=bool)
    asked = np.zeros(10_000, dtype=bool)
    asked[[2150, 2900]] = True  # 3 s after the first onset, and late in that window
    asked[[8500, 100, 4000]] = True  # after the second window, and two nominal steps
    z = np.zeros(10_000)
    m = method_metrics(st, scored, z, z, asked=asked, answer=np.where(asked, 1.0, np.nan))
    assert m["asked_in_fault"] == pytest.approx(2 / 5)
    assert m["question_lift"] == pytest.approx((2 / 5) / 0.2)  # anomaly ratio 0.2
    assert m["onset_coverage"] == pytest.approx(1 / 2)  # the second onset gets none
    assert m["first_question_delay_s"] == pytest.approx(3.0)
    assert m["questions_per_h_fault"] == pytest.approx(2 / (40.0 / 3600))
    assert m["questions_per_h_nominal"] == pytest.approx(3 / (160.0 / 3600))
    # random questions: lift near 1 by construction
    rng = np.random.default_rng(0)
    rand = rng.random(10_000) < 0.05
    r = method_metrics(st, scored, z, z, asked=rand, answer=np.where(rand, 1.0, np.nan))
    assert 0.8 < r["question_lift"] < 1.2
    # no question at all: lift and coverage say so, not 0/0 errors
    none = method_metrics(
        st, scored, z, z, asked=np.zeros(10_000, bool), answer=np.full(10_000, np.nan)
    )
    assert np.isnan(none["question_lift"]) and none["onset_coverage"] == 0.0
    assert np.isnan(none["first_question_delay_s"]) and none["questions_per_h_fault"] == 0.0


def test_oracle_schedule_asks_at_onsets_first() -> None:
    from faultbed.detector.online.strategies import oracle_schedule

    lab = np.zeros(1000)
    for a in (100, 400, 700):
        lab[a : a + 50] = 1
    scored = np.ones(1000, dtype=bool)
    scored[:20] = False  # the warm-up
    idx = np.flatnonzero(scored)
    for n in (0, 1, 2, 3, 10, 200):
        m = oracle_schedule(lab, scored, n)
        assert m.size == idx.size and int(m.sum()) == n
        at = idx[m]
        onsets = [a for a in (100, 400, 700) if a in at]
        assert len(onsets) == min(n, 3)
        if n > 3:  # the rest on nominal steps only
            assert lab[at].sum() == 3
    # an operator's delay: no question whose answer would come after the end
    m = oracle_schedule(lab, scored, 900, delay_steps=80)
    assert idx[m].max() + 80 < 1000
    with pytest.raises(ValueError, match="cannot ask"):
        oracle_schedule(lab, scored, 1000)


def test_gain_over_random_by_hand_for_every_strategy() -> None:
    from faultbed.detector.evaluation.protocol import gain_over_random

    # two validation seeds; random's front from the static Student (0.3) at 0 answers
    rows = [
        {
            "static": 0.3,
            "fronts": {"paper": [(1.0, 100, 0.5), (2.0, 10, 0.35)]},
            "random": {"paper": [(0.01, 100, 0.4), (0.02, 200, 0.6)]},
            "extra": {"relative": {"paper": [(2.0, 50, 0.5), (4.0, 20, 0.4), (8.0, 300, 0.9)]}},
        },
        {
            "static": 0.3,
            "fronts": {"paper": [(1.0, 100, 0.6), (2.0, 10, 0.3)]},
            "random": {"paper": [(0.01, 100, 0.5), (0.02, 200, 0.7)]},
            "extra": {"relative": {"paper": [(2.0, 50, 0.3), (4.0, 20, 0.44), (8.0, 150, 0.9)]}},
        },
    ]
    g = gain_over_random(rows, ["paper"], [(1.0, 0.1), (2.0, 0.2)])["paper"]
    # tau 1x: 0.5 - 0.4 and 0.6 - 0.5; tau 2x: 0.35 - 0.31 and 0.3 - 0.32
    assert [p["gain_over_random"] for p in g["front"]] == pytest.approx([0.1, 0.01])
    assert g["tau"] == 0.1 and g["rank"] == pytest.approx(0.1)
    r = gain_over_random(rows, ["paper"], [(2.0, 2.0), (4.0, 4.0), (8.0, 8.0)], "relative")
    r = r["paper"]
    # ratio 2: 0.5 - 0.35, 0.3 - 0.4; ratio 4: 0.4 - 0.32, 0.44 - 0.34; ratio 8: beyond
    # random's front on the first seed (300 > 200 answers): no gain, never chosen
    front = [p["gain_over_random"] for p in r["front"]]
    assert front[:2] == pytest.approx([0.025, 0.09]) and np.isnan(front[2])
    assert r["tau"] == 4.0 and r["front"][1]["answered"] == 20.0


def test_vus_pr_against_the_observable_label_leaves_unseen_fault_steps_out():
    """An overload is injected over its window but shows only where the robot drives:
    the observable figure scores those steps as faults and leaves the others out."""
    from faultbed.detector.evaluation.protocol import method_metrics
    from faultbed.detector.evaluation.streams import SeedStream
    from faultbed.detector.evaluation.vus import vus_pr
    from faultbed.scenarios.schema import load_scenario
    from faultbed.scenarios.truth import OBSERVABLE_AT, deviations

    s = (
        load_scenario("nominal")
        .with_duration(40)
        .with_faults(["overload:start=10,duration=20,mass_kg=25"])
    )
    f, t = s.simulate(3), s.twin().simulate(3)
    st = SeedStream.from_recordings([f], [t], ["m"], ["overload"])
    shows = deviations(f.data, t.data).max(axis=1) >= OBSERVABLE_AT
    assert np.array_equal(st.observable, (f.label > 0) & shows)
    assert 0 < st.observable.sum() < (f.label > 0).sum()  # partly unobservable
    sc = st.scored(100)
    score = np.random.default_rng(0).random(st.n_steps) + st.observable
    m = method_metrics(st, sc, score, score * 0.0)
    keep = sc & ~((st.label > 0) & ~st.observable)
    expect = vus_pr(st.observable[keep].astype(np.int8), score[keep], st.window)
    assert m["vus_pr_observable"] == pytest.approx(expect, rel=1e-12)
    assert m["vus_pr_observable"] > m["vus_pr"]  # the score follows what can be seen
    assert m["observable_share"] == pytest.approx(st.observable[sc].sum() / st.label[sc].sum())


@pytest.mark.exact
def test_the_shift_axis_replays_the_adaptive_student_as_a_test_seed_does(student) -> None:
    # The nominal-shift axis replays uncertainty feedback on each shifted stream and its
    # twins (shift.adaptive_scores); on the same stream it must give the test seed's
    # uncertainty row bit for bit, and the same false alarms on the twins.
    from faultbed.detector.evaluation.shift import adaptive_scores, shift_metrics

    stream = make_stream(seed=3)
    scored = stream.scored(L)
    naive, teacher = _naive_and_teacher(stream, 51)
    u = student.head.uncertainty_many(student_features(student, stream)[scored].astype(np.float64))
    tau = float(np.quantile(u, 0.9))
    operator = {"name": "late", "delay_s": 0.1}
    res = run_seed(
        stream,
        student,
        naive,
        teacher,
        variant="bounded",
        taus={"bounded": tau},
        sweep=[(1.0, tau)],
        random_p=0.02,
        p_sweep=[0.02],
        operator=operator,
        thresholds={"teacher": 1.0, "student": 0.5, "naive": 0.5},
        seed=4,
        every=200,
        keep_arrays=True,
        tau_ref=tau,
    )
    feats = (student_features(student, stream, "faulty"), student_features(student, stream, "twin"))
    f, t = adaptive_scores(
        student, stream, feats, variant="bounded", tau=tau, operator=operator, seed=4
    )
    np.testing.assert_array_equal(f, res["arrays"]["score"])
    row = res["methods"]["uncertainty"]
    assert row["answered"] > 0  # it did adapt, so the equality is not the static Student's
    m = shift_metrics(stream, scored, {"u": (f, t)}, {"u": 0.5})["u"]
    assert m["false_alarms_per_h"] == row["alarms"]["false_alarms_per_h"]
    assert m["alarm_share"] == row["alarms"]["alarm_share"]
