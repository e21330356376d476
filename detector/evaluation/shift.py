"""The nominal-shift axis: do the detectors hold when the robot leaves its training
conditions?

``faultbed run``'s ``[shift]`` runs some missions of the test scenario, each with its
fault-free twin, under nominal conditions outside the training missions' ranges (a
lower state of charge, a heavier payload, another ambient temperature, rougher
ground, worn tyres, a faster cruise), and once unshifted (the ``reference``
condition: the same routes and seeds). The Teachers and static Students are the
run's own; nothing is chosen here. Per seed, condition and detector:

- ``false_alarms_per_h``: alarm onsets on the twin's scored steps per hour of them,
  at the detector's alarm threshold from the calibration mission (as the test
  seeds' figure, :func:`~faultbed.detector.evaluation.protocol.alarm_metrics`). A
  detector that treats the shift itself as a fault alarms on the twins;
- ``alarm_share``: the share of the twin's scored steps in alarm at that threshold.
  Alarm onsets alone undercount a detector that the shift keeps in alarm: an alarm
  that never ends is one onset per mission, so the share says how long it lasts;
- ``auroc``: per fault kind, the AUROC of the scores on the fault window's scored
  steps against the twin's scores on the same steps (1: every faulty step above its
  twin; 0.5: no separation), pooled over the seed's missions of that kind.

:func:`summarise_shift` gives each a mean over the shift seeds with its 95 % interval
(:mod:`faultbed.detector.evaluation.stats`), and each condition's false alarms
against the reference's: the ratio of the means, and the difference seed by seed.

Examples
--------
>>> lab = np.r_[np.zeros(4), np.ones(4)]
>>> auroc_against_twin(np.r_[np.zeros(4), 2.0 * np.ones(4)], np.zeros(8), lab)
1.0
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from faultbed.detector.evaluation.stats import figure_ci, mean_ci

__all__ = ["auroc_against_twin", "shift_metrics", "summarise_shift"]


def auroc_against_twin(faulty: np.ndarray, twin: np.ndarray, label: np.ndarray) -> float:
    """AUROC of ``faulty`` on the labelled steps against ``twin`` on the same steps
    (ties count one half; NaN without a labelled finite step)."""
    from scipy.stats import rankdata

    lab = np.asarray(label) > 0
    pos, neg = np.asarray(faulty, float)[lab], np.asarray(twin, float)[lab]
    ok = np.isfinite(pos) & np.isfinite(neg)
    pos, neg = pos[ok], neg[ok]
    if pos.size == 0:
        return float("nan")
    r = rankdata(np.r_[pos, neg])
    n = pos.size
    return float((r[:n].sum() - n * (n + 1) / 2) / (n * neg.size))


def shift_metrics(
    stream: Any,
    scored: np.ndarray,
    scores: Mapping[str, tuple[np.ndarray, np.ndarray]],
    thresholds: Mapping[str, float],
) -> dict[str, dict[str, Any]]:
    """Per detector (``scores``: name -> (faulty, twin) per step of ``stream``, a
    :class:`~faultbed.detector.evaluation.streams.SeedStream`): false alarms per hour
    on the twins at ``thresholds[name]`` and the AUROC against the twin per fault kind
    (module notes). Only the ``scored`` steps count."""
    from faultbed.detector.evaluation.protocol import alarm_metrics

    out: dict[str, dict[str, Any]] = {}
    for name, (f, t) in scores.items():
        f, t = np.asarray(f, float), np.asarray(t, float)
        alarms = alarm_metrics(
            f, t, stream.label, scored, stream.missions, thresholds[name], stream.rate_hz
        )
        by_kind: dict[str, list[int]] = {}
        for i, sp in enumerate(stream.missions):
            if sp.faults:
                by_kind.setdefault(sp.faults, []).append(i)
        auroc = {}
        for kind, idx in sorted(by_kind.items()):
            m = np.zeros(stream.n_steps, bool)
            for i in idx:
                m[stream.missions[i].start : stream.missions[i].end] = True
            m &= scored
            auroc[kind] = auroc_against_twin(f[m], t[m], stream.label[m])
        out[name] = {
            "false_alarms_per_h": alarms["false_alarms_per_h"],
            "alarm_share": alarms["alarm_share"],
            "auroc": auroc,
        }
    return out


def adaptive_scores(
    student: Any,
    stream: Any,
    features: tuple[np.ndarray, np.ndarray],
    *,
    variant: str,
    tau: float,
    operator: Mapping[str, Any],
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The adaptive Student's scores under uncertainty feedback on a stream and on its
    twins, replayed as on a test seed (:func:`~faultbed.detector.evaluation.protocol.run_seed`'s
    ``uncertainty`` row): from the Student's offline state, at RLS ``variant`` and
    ``tau``; the operator answers the stream's labels, and "nominal" on the twins.
    ``features`` are the Student's features of the stream and of its twins."""
    from faultbed.detector.evaluation.protocol import replay_strategy, with_variant
    from faultbed.detector.online.strategies import UncertaintyFeedback

    sv = with_variant(student, variant)
    labels = (np.asarray(stream.label, np.float64), np.zeros(stream.n_steps))
    runs = [
        replay_strategy(sv, x, y, UncertaintyFeedback(tau), operator, seed)
        for x, y in zip(features, labels, strict=True)
    ]
    return runs[0].score, runs[1].score


def summarise_shift(
    per_seed: Sequence[Mapping[str, Mapping[str, Mapping[str, Any]]]], reference: str = "reference"
) -> dict[str, Any]:
    """Means with intervals over the shift seeds: ``{condition: {detector:
    {"false_alarms_per_h", "alarm_share", "alarm_ratio", "auroc": {kind: ...}}}}``.

    ``alarm_ratio`` is the condition's mean false alarms per hour over the
    reference's (None where the reference has none and the condition some; 1 where
    neither has any), ``alarm_increase`` their difference seed by seed with its
    interval; both absent for the reference itself or without one.
    """
    if not per_seed:
        return {}
    out: dict[str, Any] = {}
    for cond in per_seed[0]:
        out[cond] = {}
        for det in per_seed[0][cond]:
            rows = [s[cond][det] for s in per_seed]
            fa = [r["false_alarms_per_h"] for r in rows]
            entry: dict[str, Any] = {"false_alarms_per_h": figure_ci("false_alarms_per_h", fa)}
            if all("alarm_share" in r for r in rows):  # absent from older results
                entry["alarm_share"] = figure_ci("alarm_share", [r["alarm_share"] for r in rows])
            if cond != reference and reference in per_seed[0]:
                ref = [s[reference][det]["false_alarms_per_h"] for s in per_seed]
                # the ratio of the means: a seed without reference alarms has no ratio
                a, b = float(np.nanmean(fa)), float(np.nanmean(ref))
                entry["alarm_ratio"] = a / b if b > 0 else (None if a > 0 else 1.0)
                entry["alarm_increase"] = mean_ci([x - y for x, y in zip(fa, ref, strict=True)])
            kinds = sorted({k for r in rows for k in r["auroc"]})
            entry["auroc"] = {
                k: mean_ci([r["auroc"].get(k, math.nan) for r in rows], bounds=(0.0, 1.0))
                for k in kinds
            }
            out[cond][det] = entry
    return out
