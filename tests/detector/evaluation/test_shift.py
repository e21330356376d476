"""The nominal-shift axis: AUROC against the twin, false alarms, and their summary."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from faultbed.detector.evaluation.shift import auroc_against_twin, shift_metrics, summarise_shift
from faultbed.detector.evaluation.streams import MissionSpan


def test_auroc_equals_the_share_of_pairs_ranked_right_ties_half() -> None:
    rng = np.random.default_rng(0)
    f = np.round(rng.normal(0.5, 1.0, 60), 1)  # rounded: ties between the two sides
    t = np.round(rng.normal(0.0, 1.0, 60), 1)
    lab = np.zeros(60)
    lab[20:50] = 1
    f[25] = np.nan  # a step without a score on one side drops out of both
    pos = [a for a, b, y in zip(f, t, lab, strict=True) if y and np.isfinite(a) and np.isfinite(b)]
    neg = [b for a, b, y in zip(f, t, lab, strict=True) if y and np.isfinite(a) and np.isfinite(b)]
    pairs = [1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(pos, neg)]
    assert auroc_against_twin(f, t, lab) == pytest.approx(np.mean(pairs), abs=1e-12)
    assert np.isnan(auroc_against_twin(f, t, np.zeros(60)))


def _stream():
    # two missions of 100 steps: a power drain (window 40:80) and an overload (140:180)
    label = np.zeros(200)
    label[40:80] = 1
    label[140:180] = 1
    missions = [MissionSpan("a", 0, 100, "power_drain"), MissionSpan("b", 100, 200, "overload")]
    return SimpleNamespace(label=label, missions=missions, rate_hz=1.0, n_steps=200)


def test_shift_metrics_count_twin_alarms_and_separate_per_kind() -> None:
    st = _stream()
    scored = np.ones(200, bool)
    scored[:10] = scored[100:110] = False  # each mission's warm-up
    twin = np.zeros(200)
    twin[[20, 21, 30, 150]] = 5.0  # three alarm onsets on the twin's scored steps
    faulty = twin.copy()
    faulty[40:80] = 2.0  # the drain separates fully, the overload not at all
    m = shift_metrics(st, scored, {"teacher": (faulty, twin)}, {"teacher": 1.0})["teacher"]
    assert m["false_alarms_per_h"] == pytest.approx(3 / (180 / 3600))
    assert m["alarm_share"] == pytest.approx(4 / 180)  # four scored twin steps in alarm
    assert m["auroc"] == {"overload": 0.5, "power_drain": 1.0}
    # an alarm that never ends: one onset per mission, every scored step in alarm
    stuck = np.full(200, 5.0)
    s = shift_metrics(st, scored, {"t": (stuck, stuck)}, {"t": 1.0})["t"]
    assert s["false_alarms_per_h"] == pytest.approx(2 / (180 / 3600)) and s["alarm_share"] == 1.0


def test_summary_gives_intervals_and_the_alarm_ratio_to_the_reference() -> None:
    def row(ref_fa, cold_fa, auroc):
        return {
            "reference": {"teacher": {"false_alarms_per_h": ref_fa, "auroc": {"x": 0.9}}},
            "cold": {"teacher": {"false_alarms_per_h": cold_fa, "auroc": {"x": auroc}}},
        }

    S = summarise_shift([row(2.0, 4.0, 0.8), row(4.0, 6.0, 0.7), row(3.0, 8.0, 0.9)])
    cold = S["cold"]["teacher"]
    assert "alarm_share" not in cold  # results written before the share had none
    shares = [row(1.0, 1.0, 0.5) for _ in range(3)]
    for r, x in zip(shares, (0.1, 0.2, 0.6), strict=True):
        r["cold"]["teacher"]["alarm_share"] = x
        r["reference"]["teacher"]["alarm_share"] = 0.0
    share = summarise_shift(shares)["cold"]["teacher"]["alarm_share"]
    assert share["mean"] == pytest.approx(0.3) and 0.0 <= share["lo"] and share["hi"] <= 1.0
    assert cold["false_alarms_per_h"]["mean"] == pytest.approx(6.0)
    assert cold["alarm_ratio"] == pytest.approx(2.0)  # 6 / 3
    assert cold["alarm_increase"]["mean"] == pytest.approx(3.0)
    assert cold["alarm_increase"]["lo"] < 3.0 < cold["alarm_increase"]["hi"]
    assert cold["auroc"]["x"]["mean"] == pytest.approx(0.8) and cold["auroc"]["x"]["hi"] <= 1.0
    assert "alarm_ratio" not in S["reference"]["teacher"]
    # no reference alarm: no ratio when the condition has some, 1 when neither has
    none = summarise_shift([row(0.0, 1.0, 0.5)])["cold"]["teacher"]
    assert none["alarm_ratio"] is None
    assert summarise_shift([row(0.0, 0.0, 0.5)])["cold"]["teacher"]["alarm_ratio"] == 1.0
