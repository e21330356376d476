"""Lifelong figures: learning, forgetting, questions over time and drift, on one stream.

A lifelong stream (scenarios/library/lifelong_8h.toml) is hours of missions in which a
fault kind comes back, new kinds appear late and the nominal behaviour drifts. The
figures here read one method's per-step output on one stream (its scores and questions
on the faulty stream and on the fault-free twins, and its alarm threshold) and say:

- **learning**: per occurrence of a fault kind (the 1st, 2nd, 3rd time it happens),
  whether an alarm fell inside it, the delay to the first alarm, its **recall** (the
  share of its scored steps at or above the threshold) and a local VUS-PR (the
  occurrence with as many nominal steps of its mission on either side as it is long);
- **forgetting**: each occurrence's recall against the hours since a question about
  the same kind was last answered (a forgetting curve, in bins), and one number, the
  **forgetting drop**: the recall over the rest of the occurrence in which the kind
  was first answered (after that answer: what was just learnt) minus the recall at
  the kind's next occurrence, hours later, averaged over kinds. A method that keeps
  what it learnt has a drop near or below 0; a head that forgets has a positive one;
- **questions over time**: questions per hour of stream, and question lift per hour
  (share of the hour's questions in fault windows over the hour's anomaly ratio);
- **drift**: false alarms (alarm onsets) and questions per hour on the twins, which
  hold the same nominal drift as the faulty stream and no fault; a method that takes
  drift for a fault alarms more in the last hours than in the first.

Everything is computed on the scored steps only (each mission's warm-up is left out),
and every figure is NaN where it is undefined (no answer about a kind, no question in
an hour), never 0. The functions are pure numpy, so they are checked by hand in
tests/detector/evaluation/test_lifelong.py.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FORGET_BINS_H", "Occurrence", "lifelong_metrics", "occurrences", "summarise_lifelong"]

#: Bins of hours since a kind was last answered, for the forgetting curve.
FORGET_BINS_H = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, float("inf"))


@dataclass(frozen=True)
class Occurrence:
    """One fault window in stream steps ``[start, end)``; ``index`` counts from 1 per kind."""

    kind: str
    name: str
    index: int
    start: int
    end: int
    mission: int

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "kind": self.kind,
            "name": self.name,
            "index": self.index,
            "start": self.start,
            "end": self.end,
            "mission": self.mission,
        }


def occurrences(
    windows: Sequence[Sequence[Mapping[str, Any]]],
    starts: Sequence[int],
    rate_hz: float,
) -> list[Occurrence]:
    """The stream's fault occurrences, in stream order, numbered per kind.

    Parameters
    ----------
    windows : sequence of sequences of dict
        Each mission's fault windows (a recording's ``fault_windows``: ``kind``,
        ``name``, ``start`` and ``end`` in mission seconds).
    starts : sequence of int
        Each mission's first step in the stream.
    rate_hz : float
        Sample rate.

    Examples
    --------
    >>> w = [[{"kind": "overload", "name": "a", "start": 1.0, "end": 2.0}], [],
    ...      [{"kind": "overload", "name": "b", "start": 0.5, "end": 1.0}]]
    >>> [(o.index, o.start, o.end) for o in occurrences(w, [0, 100, 200], 50.0)]
    [(1, 50, 100), (2, 225, 250)]
    """
    found = []
    for m, (ws, s0) in enumerate(zip(windows, starts, strict=True)):
        for w in ws:
            a = int(s0) + round(float(w["start"]) * rate_hz)
            b = int(s0) + round(float(w["end"]) * rate_hz)
            found.append((a, b, m, str(w["kind"]), str(w.get("name", w["kind"]))))
    found.sort()
    counts: dict[str, int] = {}
    out = []
    for a, b, m, kind, name in found:
        counts[kind] = counts.get(kind, 0) + 1
        out.append(Occurrence(kind, name, counts[kind], a, b, m))
    return out


def _onsets(mask: np.ndarray) -> np.ndarray:
    d = np.diff(np.r_[False, mask].astype(np.int8))
    return np.flatnonzero(d == 1)


def _bins(steps: np.ndarray, n: int, per_h: int) -> np.ndarray:
    """How many of ``steps`` fall in each hour of an ``n``-step stream (the last bin
    may be a part hour)."""
    bins = max(1, -(-n // per_h))
    return np.bincount(np.asarray(steps, dtype=np.int64) // per_h, minlength=bins)[:bins].astype(
        float
    )


def _max_per_bin(x: np.ndarray, scored: np.ndarray, size: int) -> list[float]:
    """The largest scored value in each bin of ``size`` steps (NaN where none)."""
    v = np.where(scored, x, -np.inf)
    pad = (-v.size) % size
    m = np.max(np.r_[v, np.full(pad, -np.inf)].reshape(-1, size), axis=1)
    return np.where(np.isfinite(m), m, np.nan).tolist()


def _share(mask: np.ndarray, scored: np.ndarray) -> float:
    """Share of the scored steps where ``mask`` holds (NaN with none scored)."""
    return float(mask[scored].mean()) if scored.any() else float("nan")


def lifelong_metrics(
    occ: Sequence[Occurrence],
    label: np.ndarray,
    scored: np.ndarray,
    mission_starts: Sequence[int],
    score: np.ndarray,
    asked: np.ndarray,
    twin_score: np.ndarray,
    twin_asked: np.ndarray,
    threshold: float,
    rate_hz: float,
    window: int,
) -> dict[str, Any]:
    """The lifelong figures of one method on one stream (module notes).

    Parameters
    ----------
    occ : sequence of Occurrence
        :func:`occurrences` of the stream.
    label, scored : (T,) arrays
        Fault label and the scored steps.
    mission_starts : sequence of int
        Each mission's first step (a local VUS-PR window stays in its mission).
    score, asked : (T,) arrays
        The method's scores and questions on the faulty stream.
    twin_score, twin_asked : (T,) arrays
        The same on the fault-free twins.
    threshold : float
        The alarm threshold.
    rate_hz : float
        Sample rate.
    window : int
        VUS-PR's buffer window.

    Returns
    -------
    dict
        ``occurrences`` (one dict each), ``by_index`` (means over kinds at the 1st,
        2nd, 3rd, ... occurrence), ``forgetting_curve`` (bins of hours since the kind
        was last answered: mean recall and count), ``forgetting_drop`` (NaN where no
        kind was answered and then recurred), ``score_max_per_min`` and
        ``twin_score_max_per_min`` (each minute's largest score: the stream at hour
        scale), and per hour of stream: ``asked_per_h``, ``lift_per_h``,
        ``twin_alarms_per_h``, ``twin_asked_per_h``, with ``twin_alarms_first_h`` and
        ``twin_alarms_last_h``.
    """
    from faultbed.detector.evaluation.vus import vus_pr

    label = np.asarray(label) > 0
    scored = np.asarray(scored, dtype=bool)
    score, twin_score = np.asarray(score, float), np.asarray(twin_score, float)
    asked = np.asarray(asked, dtype=bool) & scored
    twin_asked = np.asarray(twin_asked, dtype=bool) & scored
    n = label.size
    ends = [*list(mission_starts[1:]), n]
    alarm = (score >= threshold) & scored
    answered_steps = np.flatnonzero(asked & label)  # questions answered "fault"
    per_h = round(3600.0 * rate_hz)

    rows = []
    last_answer: dict[str, int] = {}
    learnt: dict[str, tuple[int, float]] = {}  # kind -> (its row, recall after the answer)
    for o in occ:
        sl = slice(o.start, o.end)
        sc = scored[sl]
        hit = np.flatnonzero(alarm[sl])
        m0, m1 = mission_starts[o.mission], ends[o.mission]
        pad = o.end - o.start
        lo, hi = max(m0, o.start - pad), min(m1, o.end + pad)
        keep = scored[lo:hi]
        lab = label[lo:hi][keep].astype(np.int8)
        local = vus_pr(lab, score[lo:hi][keep], window) if 0 < lab.sum() < lab.size else np.nan
        since = last_answer.get(o.kind)
        inside = answered_steps[(answered_steps >= o.start) & (answered_steps < o.end)]
        if inside.size and o.kind not in learnt:
            rest = slice(int(inside[0]) + 1, o.end)
            learnt[o.kind] = (len(rows), _share(alarm[rest], scored[rest]))
        rows.append(
            {
                **o.to_dict(),
                "detected": bool(hit.size),
                "delay_s": float(hit[0] / rate_hz) if hit.size else float("nan"),
                "recall": _share(alarm[sl], sc),
                "vus_pr": float(local),
                "asked": int(asked[sl].sum()),
                "answered_fault": int(inside.size),
                "since_answer_h": (
                    float((o.start - since) / rate_hz / 3600.0) if since is not None else np.nan
                ),
            }
        )
        if inside.size:
            last_answer[o.kind] = int(inside[-1])
    # the drop: recall after the kind's first answer, minus recall at its next occurrence
    drops = []
    for kind, (i, after) in learnt.items():
        later = [r for r in rows[i + 1 :] if r["kind"] == kind]
        if later and np.isfinite(after) and np.isfinite(later[0]["recall"]):
            drops.append(after - later[0]["recall"])
    by_index = {}
    for idx in sorted({r["index"] for r in rows}):
        rs = [r for r in rows if r["index"] == idx]
        by_index[str(idx)] = {
            k: _nanmean([float(r[k]) for r in rs])
            for k in ("detected", "delay_s", "recall", "vus_pr")
        }
        by_index[str(idx)]["n"] = len(rs)
    curve = []
    since = np.array([r["since_answer_h"] for r in rows], dtype=float)
    rec = np.array([r["recall"] for r in rows], dtype=float)
    for a, b in itertools.pairwise(FORGET_BINS_H):
        m = (since >= a) & (since < b) & np.isfinite(rec)
        curve.append({"from_h": a, "to_h": b, "recall": _nanmean(rec[m]), "n": int(m.sum())})

    hours = _bins(np.flatnonzero(scored), n, per_h) / per_h  # scored hours per bin
    with np.errstate(invalid="ignore", divide="ignore"):
        q = _bins(np.flatnonzero(asked), n, per_h) / hours
        qf = _bins(np.flatnonzero(asked & label), n, per_h) / hours
        ratio = _bins(np.flatnonzero(label & scored), n, per_h) / (hours * per_h)
        lift = np.where((q > 0) & (ratio > 0), (qf / q) / ratio, np.nan)
        tw_alarm = (twin_score >= threshold) & scored
        onsets = np.concatenate(
            [a + _onsets(tw_alarm[a:b]) for a, b in zip(mission_starts, ends, strict=True)]
        )
        tw_h = _bins(onsets.astype(np.int64), n, per_h) / hours
        tw_q = _bins(np.flatnonzero(twin_asked), n, per_h) / hours
    per_min = round(60.0 * rate_hz)
    return {
        "occurrences": rows,
        "score_max_per_min": _max_per_bin(score, scored, per_min),
        "twin_score_max_per_min": _max_per_bin(twin_score, scored, per_min),
        "by_index": by_index,
        "forgetting_curve": curve,
        "forgetting_drop": _nanmean(drops),
        "asked_per_h": q.tolist(),
        "lift_per_h": lift.tolist(),
        "twin_alarms_per_h": tw_h.tolist(),
        "twin_asked_per_h": tw_q.tolist(),
        "twin_alarms_first_h": float(tw_h[0]),
        "twin_alarms_last_h": float(tw_h[-1]),
    }


def _nanmean(values: Any) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def summarise_lifelong(per_stream: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means with 95 % intervals over streams of the headline lifelong figures.

    ``recall_1st``, ``recall_2nd``, ``recall_3rd`` (recall at each occurrence index),
    ``forgetting_drop``, ``asked_first_h`` / ``asked_last_h`` (questions per hour in
    the first and the last hour) and ``twin_alarms_first_h`` / ``twin_alarms_last_h``,
    each as :func:`~faultbed.detector.evaluation.stats.figure_ci` gives it.
    """
    from faultbed.detector.evaluation.stats import figure_ci

    def col(get) -> list[float]:
        out = []
        for r in per_stream:
            try:
                out.append(float(get(r)))
            except (KeyError, IndexError, TypeError):
                out.append(float("nan"))
        return out

    names = {"1": "recall_1st", "2": "recall_2nd", "3": "recall_3rd"}
    res = {
        name: figure_ci("recall", col(lambda r, i=i: r["by_index"][i]["recall"]))
        for i, name in names.items()
    }
    res["forgetting_drop"] = figure_ci("forgetting_drop", col(lambda r: r["forgetting_drop"]))
    for key, get in (
        ("asked_first_h", lambda r: r["asked_per_h"][0]),
        ("asked_last_h", lambda r: r["asked_per_h"][-1]),
        ("twin_alarms_first_h", lambda r: r["twin_alarms_first_h"]),
        ("twin_alarms_last_h", lambda r: r["twin_alarms_last_h"]),
    ):
        res[key] = figure_ci(key, col(get))
    return res
