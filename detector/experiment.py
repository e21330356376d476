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
  divided by the standard deviation of both streams' scores pooled over all steps;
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
        (mean faulty - mean twin) over fault samples / the standard deviation of both
        streams' scores pooled over all steps (NaN without fault samples; 1 replaces
        a zero standard deviation).
    win_rate : float
        Fraction of fault samples where faulty > twin (ties count one half).

    Examples
    --------
    >>> lab = np.array([0, 1, 1, 0])
    >>> sep, win = separation(np.array([0.0, 2.0, 2.0, 0.0]), np.array([1.0, 0.0, 0.0, -1.0]), lab)
    >>> round(sep, 3), win
    (2.0, 1.0)
    """
    lab = np.asarray(label) > 0
    if not lab.any():
        return float("nan"), float("nan")
    f, t = np.asarray(faulty, float), np.asarray(twin, float)
    sd = float(np.concatenate([f, t]).std())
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


@dataclass
class Stream:
    """The replayed stream: the test missions one after another, and their twins.

    Attributes
    ----------
    data, twin : (T, C) float arrays
        Channels of the faulty missions and of their fault-free twins, concatenated.
    label : (T,) int8
        Ground truth of the faulty stream.
    missions : list of MissionSpan
        Where each mission lies.
    window : int
        The VUS-PR window, chosen once on the faulty stream's first channel (TSB-AD's
        ``find_length_rank`` rule) and used for every method and prefix.
    channels : tuple of str
    """

    data: np.ndarray
    twin: np.ndarray
    label: np.ndarray
    missions: list[MissionSpan]
    window: int
    channels: tuple[str, ...]

    @classmethod
    def from_recordings(
        cls,
        faulty: Sequence[Any],
        twins: Sequence[Any],
        names: Sequence[str],
        faults: Sequence[str],
    ) -> Stream:
        """Concatenate recordings (``scenarios.recording.Recording``) in order.

        Raises
        ------
        ValueError
            When a twin does not match its mission's length or channels.
        """
        from detector.vus import find_window

        if len(faulty) != len(twins) or not faulty:
            raise ValueError(f"{len(faulty)} missions but {len(twins)} twins")
        channels = tuple(faulty[0].channels)
        spans, start = [], 0
        for rec, tw, name, f in zip(faulty, twins, names, faults, strict=True):
            if tuple(rec.channels) != channels or tuple(tw.channels) != channels:
                raise ValueError(f"mission {name}: channels differ from the first mission's")
            if tw.data.shape != rec.data.shape:
                raise ValueError(
                    f"mission {name}: twin has shape {tw.data.shape}, mission {rec.data.shape}"
                )
            if np.any(np.asarray(tw.label) != 0):
                raise ValueError(f"mission {name}: its twin has fault labels")
            spans.append(MissionSpan(name, start, start + rec.n_samples, f))
            start += rec.n_samples
        data = np.concatenate([r.data for r in faulty])
        label = np.concatenate([np.asarray(r.label) for r in faulty]).astype(np.int8)
        if not label.any():
            raise ValueError("the replayed missions have no fault labels: nothing to detect")
        return cls(
            data=data,
            twin=np.concatenate([r.data for r in twins]),
            label=label,
            missions=spans,
            window=int(find_window(data)),
            channels=channels,
        )

    @property
    def n_steps(self) -> int:
        """Length of the stream."""
        return int(self.label.shape[0])

    def summary(self) -> dict[str, Any]:
        """JSON summary for the report."""
        return {
            "n_steps": self.n_steps,
            "missions": [m.to_dict(self.label) for m in self.missions],
            "anomaly_ratio": float(self.label.mean()),
            "vus_window": self.window,
            "channels": len(self.channels),
        }


def training_uncertainty(student: Any, series: Sequence[np.ndarray]) -> np.ndarray:
    """The Student's offline uncertainty on every full window of ``series`` (nominal)."""
    out = []
    for x in series:
        f = student.stream_features(x)
        ok = np.isfinite(f).all(axis=1)
        out.append(student.head.uncertainty_many(f[ok].astype(np.float64)))
    return np.concatenate(out)


def fill_warmup(score: np.ndarray) -> np.ndarray:
    """Replace the warm-up NaN (no full window yet) by the first finite score.

    A Student scores nothing before it has seen L samples; VUS-PR needs a value per
    step, and the first real score is the neutral choice (it neither raises nor
    lowers an alarm). An all-NaN score is an error.

    Examples
    --------
    >>> fill_warmup(np.array([np.nan, np.nan, 2.0, 3.0])).tolist()
    [2.0, 2.0, 2.0, 3.0]
    """
    s = np.array(score, dtype=np.float64)
    ok = np.isfinite(s)
    if not ok.any():
        raise ValueError("no finite score at all (the stream is shorter than the window?)")
    first = int(np.argmax(ok))
    s[:first] = s[first]
    if not np.isfinite(s).all():
        raise ValueError(f"{int((~np.isfinite(s)).sum())} non-finite scores after the warm-up")
    return s


def _fresh(student: Any) -> Any:
    """A shallow copy of a Student with its own copy of the head (replays update it)."""
    import copy

    from models.rls import RLSHead

    s = copy.copy(student)
    s.head = RLSHead.from_arrays(student.head.to_arrays())
    return s


def replay(
    student: Any,
    features: np.ndarray,
    labels: np.ndarray,
    strategy: str,
    *,
    tau: float = 0.01,
    p: float = 0.01,
    seed: int = 0,
    operator: str | Mapping[str, Any] = "oracle",
    budget: int | None = None,
) -> MethodRun:
    """One method over a stream of precomputed features, from the Student's offline state.

    The Student itself is not changed (the replay works on a copy of its head).
    ``operator`` is a name or a dict ``{"name": ..., **make_operator options}``;
    ``budget`` caps the operator's answers (None: no cap).
    """
    from detector.online import OnlineDetector
    from detector.operators import make_operator

    spec = {"name": operator} if isinstance(operator, str) else dict(operator)
    name = spec.pop("name")
    op = None if strategy == "none" else make_operator(name, seed=seed, budget=budget, **spec)
    det = OnlineDetector(_fresh(student), strategy, op, tau=tau, p=p, seed=seed)
    r = det.replay(features, None if op is None else labels)
    return MethodRun(fill_warmup(r.score), r.uncertainty, np.asarray(r.asked, dtype=bool))


def static_run(student: Any, features: np.ndarray) -> MethodRun:
    """The static Student: ``x' w`` of the offline head on every scored row (what a
    replay with no feedback gives, without computing uncertainties)."""
    X = np.asarray(features)
    ok = np.isfinite(X).all(axis=1)
    score = np.full(X.shape[0], np.nan)
    w = np.asarray(student.head.w, dtype=np.float64)
    for s in range(0, X.shape[0], 8192):
        blk = X[s : s + 8192]
        m = ok[s : s + 8192]
        score[s : s + 8192][m] = blk[m].astype(np.float64) @ w
    return MethodRun(fill_warmup(score), None, np.zeros(X.shape[0], dtype=bool))


def replay_methods(
    student: Any,
    naive: Any,
    feats: np.ndarray,
    twin_feats: np.ndarray,
    raw: np.ndarray,
    twin_raw: np.ndarray,
    label: np.ndarray,
    teacher_scores: Mapping[str, np.ndarray],
    *,
    tau: float,
    random_p: float,
    seed: int,
    operator: str | Mapping[str, Any] = "oracle",
    budget: int | None = None,
) -> tuple[dict[str, MethodRun], dict[str, MethodRun]]:
    """Every method on the faulty stream and on its twin.

    On the twin the operator answers from the twin's ground truth (all nominal).
    ``budget`` caps the answers of uncertainty feedback only (random feedback asks
    ``random_p`` of the steps by construction). The
    random strategy draws from the same seed on both streams and for the naive RLS,
    so they are asked at the same steps (the naive RLS's first ``L - 1`` raw feature
    rows are masked to match the Student's warm-up).
    """
    zeros = np.zeros_like(label)
    L = int(student.config.window)
    raw, twin_raw = raw.copy(), twin_raw.copy()
    raw[: L - 1] = np.nan
    twin_raw[: L - 1] = np.nan
    faulty: dict[str, MethodRun] = {}
    twin: dict[str, MethodRun] = {}
    faulty["teacher"] = MethodRun(np.asarray(teacher_scores["faulty"], float))
    twin["teacher"] = MethodRun(np.asarray(teacher_scores["twin"], float))
    kw = {"tau": tau, "p": random_p, "seed": seed, "operator": operator}
    # The static Student never updates: its score is the offline head on each row.
    faulty["static"] = static_run(student, feats)
    twin["static"] = static_run(student, twin_feats)
    for key, strategy in (("uncertainty", "uncertainty"), ("random", "random")):
        b = budget if strategy == "uncertainty" else None
        faulty[key] = replay(student, feats, label, strategy, budget=b, **kw)
        twin[key] = replay(student, twin_feats, zeros, strategy, budget=b, **kw)
    faulty["naive_rls"] = replay(naive, raw, label, "random", **kw)
    twin["naive_rls"] = replay(naive, twin_raw, zeros, "random", **kw)
    for runs in (faulty, twin):
        for run in runs.values():
            if run.asked.size == 0:
                run.asked = np.zeros(label.size, dtype=bool)
    return faulty, twin


def tau_sweep(
    student: Any,
    feats: np.ndarray,
    label: np.ndarray,
    window: int,
    taus: Sequence[float],
    *,
    seed: int,
    operator: str | Mapping[str, Any] = "oracle",
    scales: Sequence[float | None] | None = None,
    budget: int | None = None,
    known: Mapping[float, MethodRun] | None = None,
) -> list[dict[str, Any]]:
    """Final VUS-PR and interventions of uncertainty feedback for each tau, Pareto-flagged.

    ``scales`` (optional, one per tau) records the multiple of the training
    uncertainty each tau was set from; ``known`` holds runs already made with the same
    settings (the main run's tau), which are reused instead of replayed again.
    """
    rows = []
    qs = list(scales) if scales is not None else [None] * len(taus)
    known = dict(known or {})
    for t, q in zip(taus, qs, strict=True):
        run = known.get(float(t))
        if run is None:
            run = replay(
                student,
                feats,
                label,
                "uncertainty",
                tau=t,
                seed=seed,
                operator=operator,
                budget=budget,
            )
        rows.append(
            {
                "tau": float(t),
                "scale": q,
                "vus_pr": vus_pr(label, run.score, window),
                "interventions": run.interventions,
            }
        )
    flags = pareto_flags([r["vus_pr"] for r in rows], [r["interventions"] for r in rows])
    for r, f in zip(rows, flags, strict=True):
        r["pareto"] = f
    return rows
