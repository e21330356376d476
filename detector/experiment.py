"""The paper's replay experiment, evaluated honestly against twins and a constant.

Protocol (DESIGN.md section 3, step 8): the ``paper_test_set`` missions are replayed
one after another as one stream; every method scores every step; VUS-PR is computed
cumulatively every ``every`` steps with one window chosen on the whole stream's first
channel (TSB-AD's ``find_length_rank`` rule), and operator interventions are counted.

Methods, all on the same stream: ``teacher`` (the Teacher alone, scoring each
mission offline), ``static`` (the distilled Student, never updated), ``uncertainty``
(the adaptive Student asking when its uncertainty >= tau), ``random`` (asking with
probability p per step) and ``naive_rls`` (an RLS head on the raw per-step channels,
no MiniRocket; see :mod:`detector.baselines`).

The twin comparison. The fault-free twins have no anomaly, so VUS-PR "on the twin"
against the twin's own labels is undefined. What we report instead, per method:

- ``twin``: VUS-PR of the method's scores **computed on the twin stream** (the same
  method run the same way; for adaptive methods the operator answers from the twin's
  own ground truth, i.e. "nominal"), evaluated against the **faulty stream's labels**.
  This is what the method's output earns on those labels when nothing happened; a
  method detects faults only where ``final`` stands clearly above ``twin``;
- ``separation``: (mean faulty score - mean twin score) over the fault samples,
  divided by the standard deviation of the twin's scores over the whole stream;
- ``win_rate``: the fraction of fault samples where the faulty stream's score is
  above the twin's at the same step (0.5: the fault did not move the score).

Beside them, ``constant``: the VUS-PR of a constant score (about the anomaly ratio).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from detector.vus import cumulative_vus_pr, vus_pr

METHOD_KEYS = ("teacher", "static", "uncertainty", "random", "naive_rls")


@dataclass
class MethodRun:
    """One method's output over a replayed stream.

    Attributes
    ----------
    score : (T,) float array
        Anomaly score per step (finite).
    uncertainty : (T,) float array or None
        The Student's uncertainty per step, where the method has one.
    asked : (T,) bool array
        Steps where the operator was asked (all False for static methods).
    """

    score: np.ndarray
    uncertainty: np.ndarray | None = None
    asked: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def interventions(self) -> int:
        """Number of operator answers the method asked for."""
        return int(np.count_nonzero(self.asked))


@dataclass(frozen=True)
class MissionSpan:
    """A mission's place in the replayed stream: steps ``[start, end)``."""

    name: str
    start: int
    end: int
    faults: str

    def to_dict(self, label: np.ndarray) -> dict[str, Any]:
        """JSON form with the mission's anomaly ratio."""
        seg = label[self.start : self.end]
        return {
            "name": self.name,
            "start": self.start,
            "end": self.end,
            "faults": self.faults,
            "ratio": float(seg.mean()) if seg.size else float("nan"),
        }


def finite_score(score: np.ndarray, what: str) -> np.ndarray:
    """Check a score array is 1-D and finite; ValueError naming ``what`` otherwise."""
    s = np.asarray(score, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"{what}: score must be 1-D, got shape {s.shape}")
    bad = ~np.isfinite(s)
    if bad.any():
        raise ValueError(f"{what}: {int(bad.sum())} non-finite scores (first at {np.argmax(bad)})")
    return s


def separation(faulty: np.ndarray, twin: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """Score separation between the faulty and the twin stream on the fault samples.

    Returns
    -------
    sep : float
        (mean faulty - mean twin) over fault samples / std of the twin over all steps
        (NaN without fault samples; the std falls back to 1 for a constant twin score).
    win_rate : float
        Fraction of fault samples where faulty > twin (ties count one half).

    Examples
    --------
    >>> lab = np.array([0, 1, 1, 0])
    >>> sep, win = separation(np.array([0.0, 2.0, 2.0, 0.0]), np.array([1.0, 0.0, 0.0, -1.0]), lab)
    >>> round(sep, 3), win
    (2.828, 1.0)
    """
    lab = np.asarray(label) > 0
    if not lab.any():
        return float("nan"), float("nan")
    f, t = np.asarray(faulty, float), np.asarray(twin, float)
    sd = float(t.std())
    sd = sd if sd > 1e-12 else 1.0
    sep = float((f[lab].mean() - t[lab].mean()) / sd)
    diff = f[lab] - t[lab]
    win = float(((diff > 0).sum() + 0.5 * (diff == 0).sum()) / lab.sum())
    return sep, win


def pareto_flags(vus: Sequence[float], interventions: Sequence[int]) -> list[bool]:
    """True for the points no other point dominates (higher-or-equal VUS-PR with
    fewer-or-equal interventions, one of them strictly).

    Examples
    --------
    >>> pareto_flags([0.5, 0.6, 0.4], [10, 20, 30])
    [True, True, False]
    """
    v = np.asarray(vus, dtype=float)
    n = np.asarray(interventions, dtype=float)
    out = []
    for i in range(v.size):
        dom = (v >= v[i]) & (n <= n[i]) & ((v > v[i]) | (n < n[i]))
        out.append(bool(np.isfinite(v[i]) and not dom.any()))
    return out


def evaluate_methods(
    label: np.ndarray,
    faulty: Mapping[str, MethodRun],
    twin: Mapping[str, MethodRun],
    window: int,
    every: int,
    missions: Sequence[MissionSpan],
) -> dict[str, Any]:
    """VUS-PR (final and cumulative), twin figures, per-mission VUS-PR, interventions.

    Parameters
    ----------
    label : (T,) 0/1 array
        Ground truth of the replayed faulty stream.
    faulty, twin : mapping method -> MethodRun
        Each method's output on the faulty stream and on the twin stream.
    window : int
        VUS-PR window, fixed for every method and prefix.
    every : int
        Steps between cumulative VUS-PR points.
    missions : sequence of MissionSpan
        Where each mission lies in the stream.

    Returns
    -------
    dict
        ``methods`` (per method: final, twin, separation, win_rate, interventions,
        twin_interventions, curve, twin_curve), ``constant`` (final, curve),
        ``per_mission`` (method -> list), ``curve_steps``.
    """
    lab = (np.asarray(label) > 0).astype(np.int8)
    const = np.zeros(lab.size)
    steps, const_curve = cumulative_vus_pr(lab, const, window, every)
    out: dict[str, Any] = {
        "curve_steps": steps.tolist(),
        "constant": {"final": float(const_curve[-1]), "curve": const_curve.tolist()},
        "methods": {},
        "per_mission": {},
    }
    for key, run in faulty.items():
        s = finite_score(run.score, key)
        if s.size != lab.size:
            raise ValueError(f"{key}: {s.size} scores for a stream of {lab.size} steps")
        tw = finite_score(twin[key].score, f"{key} (twin)")
        _, curve = cumulative_vus_pr(lab, s, window, every)
        _, twin_curve = cumulative_vus_pr(lab, tw, window, every)
        sep, win = separation(s, tw, lab)
        out["methods"][key] = {
            "final": float(curve[-1]),
            "twin": float(twin_curve[-1]),
            "separation": sep,
            "win_rate": win,
            "interventions": run.interventions,
            "twin_interventions": twin[key].interventions,
            "curve": curve.tolist(),
            "twin_curve": twin_curve.tolist(),
        }
        out["per_mission"][key] = [
            vus_pr(lab[m.start : m.end], s[m.start : m.end], window, undefined="nan")
            for m in missions
        ]
    out["per_mission"]["constant"] = [
        vus_pr(lab[m.start : m.end], const[m.start : m.end], window, undefined="nan")
        for m in missions
    ]
    return out
