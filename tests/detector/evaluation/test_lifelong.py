"""Lifelong figures checked by hand on a small stream at 1 Hz (an hour is 3600 steps)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from faultbed.detector.evaluation.lifelong import (
    lifelong_metrics,
    occurrences,
    summarise_lifelong,
)
from faultbed.detector.evaluation.streams import scored_steps
from faultbed.detector.evaluation.vus import vus_pr

from tests.cli_helpers import run_cli

RATE, W = 1.0, 10
SIZES = [1800, 1800, 1800, 1800]  # two hours in four missions
STARTS = [0, 1800, 3600, 5400]


def _stream():
    # kind A twice (mission 0 and mission 2), kind B once (mission 1)
    windows = [
        [{"kind": "A", "name": "a1", "start": 100.0, "end": 200.0}],
        [{"kind": "B", "name": "b1", "start": 200.0, "end": 300.0}],
        [{"kind": "A", "name": "a2", "start": 100.0, "end": 200.0}],
        [],
    ]
    occ = occurrences(windows, STARTS, RATE)
    n = sum(SIZES)
    label = np.zeros(n, dtype=np.int8)
    for o in occ:
        label[o.start : o.end] = 1
    return occ, label, scored_steps(SIZES, W)


def _run(asked_at=(120,), twin_alarms=((5500, 5510), (5600, 5601))):
    occ, label, sc = _stream()
    n = label.size
    score = np.zeros(n)
    score[150:200] = 1.0  # half of A's first occurrence
    score[2000:2100] = 1.0  # all of B
    asked = np.zeros(n, dtype=bool)
    asked[list(asked_at)] = True
    tw = np.zeros(n)
    for a, b in twin_alarms:
        tw[a:b] = 1.0
    m = lifelong_metrics(occ, label, sc, STARTS, score, asked, tw, np.zeros(n, bool), 0.5, RATE, W)
    return occ, label, sc, score, m


def test_occurrences_are_numbered_per_kind_in_stream_order():
    occ, _, _ = _stream()
    assert [(o.kind, o.index, o.start, o.end, o.mission) for o in occ] == [
        ("A", 1, 100, 200, 0),
        ("B", 1, 2000, 2100, 1),
        ("A", 2, 3700, 3800, 2),
    ]


def test_per_occurrence_detection_delay_recall_and_local_vus():
    _, label, sc, score, m = _run()
    a1, b1, a2 = m["occurrences"]
    assert (a1["detected"], a1["delay_s"], a1["recall"]) == (True, 50.0, 0.5)
    assert (b1["detected"], b1["delay_s"], b1["recall"]) == (True, 0.0, 1.0)
    assert a2["detected"] is False and np.isnan(a2["delay_s"]) and a2["recall"] == 0.0
    # the local VUS-PR: the occurrence and 100 steps of its mission on either side
    keep = sc[0:300]
    expect = vus_pr(label[0:300][keep].astype(np.int8), score[0:300][keep], W)
    assert a1["vus_pr"] == pytest.approx(expect, rel=1e-12)
    assert m["by_index"]["1"]["recall"] == pytest.approx(0.75)
    assert m["by_index"]["2"]["recall"] == 0.0 and m["by_index"]["2"]["n"] == 1


def test_forgetting_drop_and_hours_since_the_answer():
    _, _, _, _, m = _run()
    a1, b1, a2 = m["occurrences"]
    # answered "fault" at step 120; after it, steps 121..199 hold 50 alarms
    assert m["forgetting_drop"] == pytest.approx(50 / 79 - 0.0)
    assert a2["since_answer_h"] == pytest.approx((3700 - 120) / 3600)
    assert np.isnan(a1["since_answer_h"]) and np.isnan(b1["since_answer_h"])
    curve = {(c["from_h"], c["to_h"]): c for c in m["forgetting_curve"]}
    assert curve[(0.5, 1.0)]["n"] == 1 and curve[(0.5, 1.0)]["recall"] == 0.0
    assert sum(c["n"] for c in m["forgetting_curve"]) == 1


def test_a_question_outside_the_faults_teaches_nothing_to_forget():
    _, _, _, _, m = _run(asked_at=(50,))  # a nominal step: answered "no fault"
    assert np.isnan(m["forgetting_drop"])
    assert all(np.isnan(o["since_answer_h"]) for o in m["occurrences"])


def test_questions_and_twin_alarms_per_hour():
    _, _, _, _, m = _run(asked_at=(120, 500))
    hour = (3600 - 2 * (W - 1)) / 3600  # two missions' warm-ups in each hour
    assert m["asked_per_h"] == pytest.approx([2 / hour, 0.0])
    # one of the two questions in a fault; the first hour's anomaly ratio 200 / 3582
    assert m["lift_per_h"][0] == pytest.approx(0.5 / (200 / 3582))
    assert np.isnan(m["lift_per_h"][1])  # no question in the second hour
    # two alarm onsets on the twins, both in the second hour
    assert m["twin_alarms_per_h"] == pytest.approx([0.0, 2 / hour])
    assert (m["twin_alarms_first_h"], m["twin_alarms_last_h"]) == pytest.approx((0.0, 2 / hour))


def test_the_stream_at_hour_scale_is_each_minutes_largest_score():
    _, _, _, _, m = _run()
    per_min = m["score_max_per_min"]
    assert len(per_min) == 120  # two hours of 60-step minutes at 1 Hz
    ones = [i for i, v in enumerate(per_min) if v == 1.0]
    assert ones == [2, 3, 33, 34]  # steps 150-199 and 2000-2099
    assert set(per_min) - {1.0} == {0.0}  # every minute has a scored step here
    twin = m["twin_score_max_per_min"]
    assert [i for i, v in enumerate(twin) if v == 1.0] == [91, 93]  # steps 5500, 5600


def test_an_alarm_run_across_a_seam_counts_once_per_mission():
    # alarms over the seam between missions 2 and 3 (steps 5390..5410): the twin's
    # warm-up at 5400..5408 breaks the run, so there are two onsets, not one
    _, _, _, _, m = _run(twin_alarms=((5390, 5410),))
    assert m["twin_alarms_per_h"][1] * (3582 / 3600) == pytest.approx(2.0)


def test_summary_over_streams_has_intervals_from_three():
    ms = [_run()[4] for _ in range(3)]
    s = summarise_lifelong(ms)
    assert s["recall_1st"]["mean"] == pytest.approx(0.75) and s["recall_1st"]["n"] == 3
    assert s["forgetting_drop"]["mean"] == pytest.approx(50 / 79)
    assert np.isnan(s["recall_3rd"]["mean"])  # no kind occurs three times


# -- the whole route: a stream suite built, an online method replayed, the figures ------

DATA = Path(__file__).parents[2] / "data"


@pytest.fixture(scope="module")
def mini(tmp_path_factory) -> Path:
    from faultbed.detector.pipeline.dataset import build_dataset

    out = tmp_path_factory.mktemp("lifelong") / "mini"
    build_dataset(DATA / "lifelong_mini_suite.toml", out, jobs=2)
    return out


class EveryFiftieth:
    """Scores the battery current; asks at every 50th step; adds what it is told."""

    name = "every fiftieth"

    def reset(self, channels, units, rate_hz):
        self.i, self.k, self.bias = channels.index("battery.current"), 0, 0.0

    def score_one(self, x):
        self.k += 1
        return float(x[self.i]) + self.bias

    def wants_label(self):
        return self.k % 50 == 0

    def learn_one(self, step, y):
        self.bias += 0.01 * y


def test_eval_online_on_a_stream_suite_reports_the_lifelong_figures(mini, tmp_path, capsys):
    from faultbed.detector.evaluation.online_eval import evaluate_online

    board = evaluate_online(mini, [EveryFiftieth], out=tmp_path, lifelong=True)
    rows = {r["name"]: r for r in board.rows}
    own = rows["every fiftieth"]["lifelong"]
    assert len(own["streams"]) == 3 and "every fiftieth, random at equal answers" in rows
    occ = board.info["lifelong"]["occurrences"][0]
    # overload three times and the late power drain, in stream order
    assert [(o["kind"], o["index"]) for o in occ] == [
        ("overload", 1), ("overload", 2), ("power_drain", 1), ("overload", 3),
    ]  # fmt: skip
    assert [o["mission"] for o in occ] == [0, 2, 3, 4]
    # 36 s missions: the first overload 9 s into mission 0, for 10 s, at 50 Hz
    assert (occ[0]["start"], occ[0]["end"]) == (450, 950)
    first = own["streams"][0]
    assert [o["kind"] for o in first["occurrences"]] == [o["kind"] for o in occ]
    assert own["recall_1st"]["n"] == 3 and 0.0 <= own["recall_1st"]["mean"] <= 1.0
    # a question every 50 steps over about 0.06 scored hours of stream
    assert first["asked_per_h"][0] > 1000
    assert (tmp_path / "lifelong.png").stat().st_size > 10_000
    md = (tmp_path / "leaderboard.md").read_text()
    assert "## Lifelong" in md and "forgetting drop" in md
    # and through the command line, with options in the method's spec
    code, _, err = run_cli(
        capsys, "eval", str(mini), "--online",
        "faultbed.detector.evaluation.online_adapters:StudentMethod(student=missing.npz)",
        "--out", str(tmp_path / "cli"), "-q",
    )  # fmt: skip
    assert code == 2 and "missing.npz" in err


def test_lifelong_is_refused_without_online(mini, tmp_path, capsys):
    code, _, err = run_cli(capsys, "eval", str(mini), "--lifelong", "--out", str(tmp_path))
    assert code == 2 and "--lifelong goes with --online" in err


def test_short_streams_get_no_lifelong_figures_unless_asked(mini, tmp_path):
    from faultbed.detector.evaluation.online_eval import LIFELONG_FROM_H, evaluate_online

    assert LIFELONG_FROM_H == 1.0  # the mini streams last 0.06 h
    board = evaluate_online(mini, [EveryFiftieth], out=tmp_path, random_rows=False)
    assert all("lifelong" not in r for r in board.rows) and "lifelong" not in board.info
    assert not (tmp_path / "lifelong.png").exists()
