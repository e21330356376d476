"""The evaluation protocol of ``faultbed run``: one test seed's stream, every method.

What one seed is. The test scenario's missions, simulated at one seed, are replayed
one after another; so are their fault-free twins (same scenario and seed, faults
removed). The rules (docs/evaluation.md has the full protocol):

- **Mission boundaries.** Every mission starts its windows afresh: the Student's
  features, the naive baseline's rows and the Teacher's windows are computed mission
  by mission, so no window holds samples of two missions. The first ``L - 1`` steps
  of each mission have no full Student window; they are *not scored*: every method
  is evaluated, asks and is counted on the scored steps only (the same steps for
  every method). The head's learning carries across missions (the lifelong case).
- **VUS-PR** (TSB-AD 1.5's, :mod:`faultbed.detector.evaluation.vus`) with one window per seed,
chosen by
  TSB-AD's rule on the faulty stream's first channel: pooled over the seed's scored
  steps, and per mission (reported as the mean over missions).
- **Interventions** are answered questions. Uncertainty feedback asks when its
  uncertainty reaches tau and the operator is free (a late operator holds one
  question at a time; wishes while it is busy are counted as ``suppressed``).
  Random feedback at p asks exactly ``round(p * scored steps)`` questions, drawn
  without replacement among the scored steps whose answer can arrive before the
  stream ends, and its operator holds as many questions as it is asked, so every
  one is answered: answered = p x scored steps, whatever the operator.
- **Twins.** Each method runs the same way on the twin stream (the operator answers
  "nominal" there); its twin VUS-PR is scored against the faulty stream's labels.
  Questions asked on the twins are false asks.
- **Alarms.** Each method's alarm threshold is the 99.9 % quantile of its score on
  the nominal calibration missions (held out, fixed before any test mission is
  seen; adaptive methods use their offline head's). Detection delay is the time
  from a fault window's onset to the first alarm inside it; false alarms per hour
  count the alarm onsets on the twin stream.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from faultbed.detector.evaluation.streams import MissionSpan, SeedStream
from faultbed.detector.evaluation.vus import cumulative_vus_pr, vus_pr

__all__ = [
    "ALARM_QUANTILE",
    "EXTRA_STRATEGIES",
    "ONSET_WINDOW_S",
    "WINDUP_EDGES",
    "alarm_metrics",
    "answers_to_reach",
    "best_within",
    "envelope",
    "extra_strategy",
    "front_at",
    "gain_over_random",
    "method_metrics",
    "targeting",
    "windup",
]

#: quantile of a method's nominal calibration scores that sets its alarm threshold
ALARM_QUANTILE = 0.999


#: Rows per block when the uncertainty of a long series is computed: at k = 2,000 a
#: block's work space is ~3 MB (512 rows took 23 MB; 128 rows cost ~25 % more time,
#: each block recomputing the L - 1 rows of window before it).
UNCERTAINTY_ROWS = 128

#: A question within this many seconds of a fault window's onset (and inside the
#: window) covers that onset: the operator is asked while the fault is still news.
ONSET_WINDOW_S = 10.0


def training_uncertainty(student: Any, series: Sequence[np.ndarray]) -> np.ndarray:
    """The Student's offline uncertainty on every full window of ``series`` (nominal),
    each series starting its windows afresh."""
    out = [np.zeros(0)]
    for x in series:
        x = np.asarray(x)
        blocks = (x[a : a + UNCERTAINTY_ROWS] for a in range(0, x.shape[0], UNCERTAINTY_ROWS))
        out.append(uncertainty_along(student, blocks))
    return np.concatenate(out)


def uncertainty_along(
    student: Any, blocks: Iterable[np.ndarray], *, score: bool = False
) -> np.ndarray:
    """The Student's uncertainty (``score=True``: its score ``x^T w``) on every full
    window of one series given as consecutive row blocks (raw channel values, NaN
    where missing), in memory bounded by a block rather than by the series.

    The same values as on the whole series at once: each block is prefixed with the
    last ``L - 1`` rows before it, and a missing value is first replaced by its
    channel's last valid one (the fill rule of
    :class:`faultbed.models.preprocess.ChannelScaler`, carried across blocks), so
    every window sees what it would see in the whole series.
    """
    from faultbed.models.preprocess import forward_fill

    L = int(student.config.window)
    last: np.ndarray | None = None
    tail: np.ndarray | None = None
    out = [np.zeros(0)]
    for block in blocks:
        x = np.asarray(block, dtype=np.float64)
        if x.shape[0] == 0:
            continue
        if last is None:
            last = np.full(x.shape[1], np.nan)
            tail = x[:0]
        x = forward_fill(np.vstack([last[None, :], x]), fill=np.nan)[1:]
        last = x[-1]
        ctx = np.vstack([tail, x])
        f = student.stream_features(ctx)[tail.shape[0] :]
        ok = np.isfinite(f).all(axis=1)
        rows = f[ok].astype(np.float64)
        out.append(rows @ student.head.w if score else student.head.uncertainty_many(rows))
        tail = ctx[-(L - 1) :] if L > 1 else ctx[:0]
    return np.concatenate(out)


def _segments(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and ends (exclusive) of the runs of True in ``mask``."""
    m = np.r_[False, np.asarray(mask, dtype=bool), False].astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def alarm_metrics(
    score: np.ndarray,
    twin_score: np.ndarray,
    label: np.ndarray,
    scored: np.ndarray,
    missions: Sequence[MissionSpan],
    threshold: float,
    rate_hz: float,
) -> dict[str, float]:
    """Detection delay after onset and false alarms per hour on the twins.

    Returns ``detected`` (share of fault windows with an alarm inside), ``delay_s``
    (mean delay of the detected ones, NaN if none), ``false_alarms_per_h`` (alarm
    onsets on the twin's scored steps per hour of them), ``alarm_share`` (the share of
    the twin's scored steps in alarm: an alarm that never ends is one onset per
    mission, the share says how long the alarms last) and ``threshold``.
    """
    delays, n_windows = [], 0
    for sp in missions:
        sl = slice(sp.start, sp.end)
        lab = (np.asarray(label[sl]) > 0) & scored[sl]
        alarm = (np.asarray(score[sl]) >= threshold) & scored[sl]
        for a, b in zip(*_segments(lab), strict=True):
            n_windows += 1
            hit = np.flatnonzero(alarm[a:b])
            if hit.size:
                delays.append(hit[0] / rate_hz)
    onsets = in_alarm = 0
    for sp in missions:
        sl = slice(sp.start, sp.end)
        alarm = (np.asarray(twin_score[sl]) >= threshold) & scored[sl]
        onsets += _segments(alarm)[0].size
        in_alarm += int(alarm.sum())
    n = int(scored.sum())
    hours = n / rate_hz / 3600.0
    return {
        "threshold": float(threshold),
        "detected": len(delays) / n_windows if n_windows else float("nan"),
        "delay_s": float(np.mean(delays)) if delays else float("nan"),
        "false_alarms_per_h": onsets / hours if hours > 0 else float("nan"),
        "alarm_share": in_alarm / n if n else float("nan"),
    }


def targeting(
    label: np.ndarray,
    scored: np.ndarray,
    asked: np.ndarray,
    missions: Sequence[MissionSpan],
    rate_hz: float,
) -> dict[str, float]:
    """Where one method's questions land, on the scored steps of one seed.

    Returns ``question_lift`` (share of questions inside fault windows over the
    anomaly ratio of the scored steps: 1 for questions placed at random, NaN with no
    question), ``onset_coverage`` (share of fault windows with a question within
    :data:`ONSET_WINDOW_S` of their onset), ``first_question_delay_s`` (mean delay
    from onset to the first question inside a window, over the windows that get one)
    and ``questions_per_h_fault`` / ``questions_per_h_nominal`` (questions per hour of
    scored fault steps and of scored nominal steps of the same stream).
    """
    lab = np.asarray(label) > 0
    sc = np.asarray(scored, dtype=bool)
    a = np.asarray(asked, dtype=bool) & sc
    ratio = float(lab[sc].mean()) if sc.any() else float("nan")
    share = float(lab[a].mean()) if a.any() else float("nan")
    near = round(ONSET_WINDOW_S * rate_hz)
    covered, delays, n_windows = 0, [], 0
    for sp in missions:
        sl = slice(sp.start, sp.end)
        in_window = lab[sl] & sc[sl]
        q = a[sl]
        for s0, s1 in zip(*_segments(in_window), strict=True):
            n_windows += 1
            hit = np.flatnonzero(q[s0:s1])
            if hit.size:
                delays.append(hit[0] / rate_hz)
                covered += int(hit[0] < near)
    h_fault = float((lab & sc).sum()) / rate_hz / 3600.0
    h_nom = float((~lab & sc).sum()) / rate_hz / 3600.0
    return {
        "question_lift": share / ratio if ratio > 0 else float("nan"),
        "onset_coverage": covered / n_windows if n_windows else float("nan"),
        "first_question_delay_s": float(np.mean(delays)) if delays else float("nan"),
        "questions_per_h_fault": float((a & lab).sum()) / h_fault if h_fault else float("nan"),
        "questions_per_h_nominal": float((a & ~lab).sum()) / h_nom if h_nom else float("nan"),
    }


#: Bins of the number of answers so far for :func:`windup`: [1, 2), [2, 4), ...
WINDUP_EDGES = (0, 1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192)


def windup(
    uncertainty: np.ndarray,
    answer: np.ndarray,
    label: np.ndarray,
    scored: np.ndarray,
    edges: Sequence[int] = WINDUP_EDGES,
) -> list[float]:
    """Median uncertainty on the nominal scored steps against the answers so far.

    Entry i is the median of ``uncertainty`` over the scored steps with label 0 at
    which between ``edges[i]`` and ``edges[i + 1] - 1`` questions had been answered
    (counted at the step each was asked), NaN where the stream never was. A head
    whose P winds up shows it as a median that climbs with the answers.

    Examples
    --------
    >>> u = np.array([1.0, 1.0, 2.0, 4.0, 4.0, 8.0]); ans = np.array([0, 1, 0, 1, 0, 0.0])
    >>> ans[[0, 2, 4, 5]] = np.nan
    >>> windup(u, ans, np.zeros(6), np.ones(6, dtype=bool), edges=(0, 1, 2, 4))
    [1.0, 3.0, 6.0]
    """
    done = np.cumsum(np.isfinite(np.asarray(answer, float)))
    n_before = np.r_[0, done[:-1]]  # answers to questions asked before this step
    keep = np.asarray(scored, bool) & (np.asarray(label) == 0)
    u = np.asarray(uncertainty, float)
    out = []
    for lo, hi in itertools.pairwise(edges):
        m = keep & (n_before >= lo) & (n_before < hi) & np.isfinite(u)
        out.append(float(np.median(u[m])) if m.any() else float("nan"))
    return out


def method_metrics(
    stream: SeedStream,
    scored: np.ndarray,
    score: np.ndarray,
    twin_score: np.ndarray,
    *,
    asked: np.ndarray | None = None,
    answer: np.ndarray | None = None,
    answered: int | None = None,
    twin_asked: np.ndarray | None = None,
    suppressed: int = 0,
    threshold: float | None = None,
    every: int | None = None,
) -> dict[str, Any]:
    """Everything reported for one method on one seed.

    ``score`` / ``twin_score`` are (T,) with finite values on every scored step. The
    questions answered are ``answered`` when given (what the method received), else the
    finite entries of ``answer``, else every asked step; the rest are dropped.
    """
    lab = stream.label
    sc = scored
    s, tw = np.asarray(score, float), np.asarray(twin_score, float)
    for what, v in (("score", s), ("twin score", tw)):
        bad = ~np.isfinite(v[sc])
        if bad.any():
            raise ValueError(f"{what}: {int(bad.sum())} non-finite values on scored steps")
    w = stream.window
    out: dict[str, Any] = {
        "vus_pr": vus_pr(lab[sc], s[sc], w),
        "twin_vus_pr": vus_pr(lab[sc], tw[sc], w),
    }
    per, per_twin = [], []
    for sp in stream.missions:
        m = np.zeros(lab.size, dtype=bool)
        m[sp.start : sp.end] = True
        m &= sc
        per.append(vus_pr(lab[m], s[m], w, undefined="nan"))
        per_twin.append(vus_pr(lab[m], tw[m], w, undefined="nan"))
    out["per_mission"] = per
    out["per_mission_twin"] = per_twin
    obs = getattr(stream, "observable", None)
    if obs is not None:
        # Against the observable label: injected steps no channel shows are left out
        # (neither a miss nor a false alarm), the rest is scored as before.
        keep = sc & ~((lab > 0) & ~obs)
        o = obs[keep].astype(np.int8)
        out["vus_pr_observable"] = vus_pr(o, s[keep], w) if o.any() else float("nan")
        out["twin_vus_pr_observable"] = vus_pr(o, tw[keep], w) if o.any() else float("nan")
        out["observable_share"] = float(obs[sc].sum() / max(1, (lab[sc] > 0).sum()))
    out["mission_mean"] = float(np.nanmean(per)) if np.isfinite(per).any() else float("nan")
    out["mission_mean_twin"] = (
        float(np.nanmean(per_twin)) if np.isfinite(per_twin).any() else float("nan")
    )
    if asked is not None:
        a = np.asarray(asked, dtype=bool)
        if answered is None:
            answered = int(np.isfinite(answer).sum()) if answer is not None else int(a.sum())
        out["asked"] = int(a.sum())
        out["answered"] = int(answered)
        out["dropped"] = int(a.sum()) - answered
        out["suppressed"] = int(suppressed)
        out["twin_asked"] = int(np.count_nonzero(twin_asked)) if twin_asked is not None else 0
        out["asked_in_fault"] = float(lab[a & sc].mean()) if (a & sc).any() else float("nan")
        out.update(targeting(lab, sc, a, stream.missions, stream.rate_hz))
    else:
        out.update(asked=0, answered=0, dropped=0, suppressed=0, twin_asked=0)
        out["asked_in_fault"] = float("nan")
    if threshold is not None:
        out["alarms"] = alarm_metrics(s, tw, lab, sc, stream.missions, threshold, stream.rate_hz)
    if every:
        _, curve = cumulative_vus_pr(lab[sc], s[sc], w, every)
        out["curve"] = curve.tolist()
    return out


def envelope(points: Sequence[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """The front's Pareto points: those no point with as few answers beats.

    ``points`` are (answers, VUS-PR); returns the Pareto points' answers (sorted)
    and VUS-PR (strictly increasing), NaN points left out. Linear interpolation
    between them is the front used for equal-budget comparisons.
    """
    pts = sorted((float(n), float(v)) for n, v in points if np.isfinite(v) and np.isfinite(n))
    keep: list[tuple[float, float]] = []
    for n, v in pts:
        if keep and n == keep[-1][0]:
            if v > keep[-1][1]:
                keep[-1] = (n, v)
            continue
        if not keep or v > keep[-1][1]:
            keep.append((n, v))
    n = np.array([p[0] for p in keep])
    v = np.array([p[1] for p in keep])
    return n, v


def front_at(points: Sequence[tuple[float, float]], budget: float) -> float:
    """VUS-PR along the front at ``budget`` answers (linear between points of its
    envelope; NaN outside the answers it covers).

    Examples
    --------
    >>> front_at([(0, 0.4), (100, 0.6), (200, 0.7)], 50)
    0.5
    >>> import math; math.isnan(front_at([(0, 0.4), (100, 0.6)], 150))
    True
    """
    n, v = envelope(points)
    if n.size == 0 or not n[0] <= budget:
        return float("nan")
    if budget > n[-1]:  # beyond its last Pareto point: only if a point reached that far
        far = max(float(p[0]) for p in points if np.isfinite(p[1]))
        return float(v[-1]) if budget <= far else float("nan")
    return float(np.interp(budget, n, v))


def best_within(points: Sequence[tuple[float, float]], budget: float) -> float:
    """Best VUS-PR reachable with at most ``budget`` answers (NaN if no point is).

    Examples
    --------
    >>> best_within([(0, 0.4), (100, 0.6), (300, 0.7)], 200)
    0.6
    """
    n, v = envelope(points)
    ok = n <= budget
    return float(v[ok][-1]) if ok.any() else float("nan")


def _random_front(row: Mapping[str, Any], variant: str) -> list[tuple[float, float]]:
    """Random feedback's (answers, VUS-PR) on one validation seed, from the static
    Student at 0 answers."""
    return [(0, row["static"]), *[(q[1], q[2]) for q in row["random"][variant]]]


def gain_over_random(
    rows: Sequence[Mapping[str, Any]],
    variants: Sequence[str],
    grid: Sequence[tuple[float, float]],
    strategy: str | None = None,
) -> dict[str, dict[str, Any]]:
    """The validation rule: each variant's tau point of greatest gain over random.

    ``rows`` are :func:`validate_seed`'s results, one per validation seed. A tau
    point's gain is its VUS-PR minus random feedback's front (same variant, starting
    at the static Student) at the same number of answers, averaged over the seeds;
    NaN when the point lies outside random's front on some seed. Per variant: the
    point of greatest gain (the fewest answers when none has one), its ``tau`` from
    ``grid``, its mean front, and ``rank`` (its gain, -inf without one) to compare
    variants by. ``strategy`` names one of :data:`EXTRA_STRATEGIES` (its fronts are
    ``row["extra"][strategy]``); None is uncertainty feedback.

    Examples
    --------
    >>> row = {"static": 0.3, "fronts": {"paper": [(1.0, 10, 0.5), (2.0, 40, 0.9)]},
    ...        "random": {"paper": [(0.01, 20, 0.5), (0.02, 50, 0.6)]}}
    >>> g = gain_over_random([row], ["paper"], [(1.0, 0.1), (2.0, 0.2)])["paper"]
    >>> g["scale"], g["tau"], round(g["gain_over_random"], 3)
    (2.0, 0.2, 0.333)
    """
    out: dict[str, dict[str, Any]] = {}
    for v in variants:
        fronts = [(r["fronts"] if strategy is None else r["extra"][strategy])[v] for r in rows]
        answers = np.array([[p[1] for p in f] for f in fronts], float)
        vus = np.array([[p[2] for p in f] for f in fronts], float)
        gain = np.array(
            [
                [p[2] - front_at(_random_front(r, v), p[1]) for p in f]
                for r, f in zip(rows, fronts, strict=True)
            ],
            float,
        ).mean(axis=0)  # NaN where some seed's point lies outside random's front
        scales = [p[0] for p in fronts[0]]
        mean_n, mean_v = answers.mean(axis=0), vus.mean(axis=0)
        ok = np.flatnonzero(np.isfinite(gain))
        pick = int(ok[np.argmax(gain[ok])]) if ok.size else int(np.argmin(mean_n))
        out[v] = {
            "gain_over_random": float(gain[pick]),
            "rank": float(gain[pick]) if ok.size else -math.inf,
            "tau_index": pick,
            "scale": scales[pick],
            "tau": float(grid[pick][1]),
            "front": [
                {
                    "scale": scales[i],
                    "answered": float(mean_n[i]),
                    "vus_pr": float(mean_v[i]),
                    "gain_over_random": float(gain[i]),
                }
                for i in range(len(scales))
            ],
        }
    return out


def answers_to_reach(points: Sequence[tuple[float, float]], target: float) -> float:
    """Fewest answers at which the front's envelope reaches ``target`` VUS-PR
    (linear between points; NaN if it never does).

    Examples
    --------
    >>> round(answers_to_reach([(0, 0.4), (100, 0.6), (200, 0.7)], 0.65), 6)
    150.0
    """
    n, v = envelope(points)
    if n.size == 0 or not np.isfinite(target) or v[-1] < target:
        return float("nan")
    if v[0] >= target:
        return float(n[0])
    j = int(np.argmax(v >= target))
    # v is non-decreasing: invert the segment [j - 1, j]
    v0, v1, n0, n1 = v[j - 1], v[j], n[j - 1], n[j]
    return float(n0 + (target - v0) / (v1 - v0) * (n1 - n0)) if v1 > v0 else float(n1)


def group_by_kind(missions: Sequence[MissionSpan], values: Sequence[float]) -> dict[str, float]:
    """Mean of per-mission values for each fault kind (missions' ``faults``)."""
    out: dict[str, list[float]] = {}
    for sp, v in zip(missions, values, strict=True):
        out.setdefault(sp.faults or "nominal", []).append(float(v))
    return {
        k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan") for k, v in out.items()
    }


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation (NaN for a constant input)."""
    from scipy.stats import spearmanr

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


# ---------------------------------------------------------------------------- replays
def with_variant(student: Any, variant: str) -> Any:
    """A shallow copy of a Student (or naive baseline) whose own head forgets by
    ``variant`` (:mod:`faultbed.models.rls`); the original is untouched."""
    import copy

    s = copy.copy(student)
    s.head = student.head.with_variant(variant)
    return s


def _operator(spec: Mapping[str, Any], seed: int, max_pending: int):
    from faultbed.detector.online.operators import make_operator

    spec = dict(spec)
    name = spec.pop("name")
    return make_operator(name, seed=seed, max_pending=max_pending, **spec)


def replay_strategy(
    student: Any,
    features: np.ndarray,
    labels: np.ndarray,
    strategy: Any,
    operator: Mapping[str, Any],
    seed: int,
    *,
    max_pending: int = 1,
    prior_q: np.ndarray | None = None,
) -> Any:
    """One replay from the Student's offline state (its head is copied first).

    ``prior_q`` is ``x^T P x`` of every row with the offline P
    (:func:`faultbed.detector.online.replay.quadratic_forms`), shared by the replays of
    a stream. Returns :class:`faultbed.detector.online.replay.ReplayResult`.
    """
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.detector.online.replay import replay

    s = with_variant(student, student.head.variant)  # a fresh head of the same kind
    op = _operator(operator, seed, max_pending)
    det = OnlineDetector(s, strategy, seed=seed, max_pending=op.max_pending)
    need = strategy.needs_uncertainty
    # the novelty's precision starts at the same P: the same prior quadratic forms
    shared = need or "novelty" in getattr(strategy, "reads", ())
    return replay(
        det, features, labels, op, with_uncertainty=need, prior_q=prior_q if shared else None
    )


#: The strategies the protocol replays beside uncertainty feedback, and what their
#: sweep's setting is: the ratio of relative uncertainty; the budget (questions per
#: scored step) of variable uncertainty, its randomised form, the split strategy and
#: the score margin; the scale of tau_ref at which novelty asks.
EXTRA_STRATEGIES = {
    "relative": "ratio",
    "variable": "budget",
    "randomized_variable": "budget",
    "split": "budget",
    "margin": "budget",
    "novelty": "scale",
}


def extra_strategy(
    name: str,
    setting: float,
    *,
    tau_ref: float,
    options: Mapping[str, float],
    rate_hz: float,
    seed: int = 0,
) -> Any:
    """One of :data:`EXTRA_STRATEGIES` at one setting of its sweep.

    ``options`` are the preset's fixed settings (``relative_half_life_s``,
    ``variable_step``, ``variable_window_s``, ``variable_delta``, ``split_share``)
    and the Student's alarm threshold (``score_threshold``, for the score margin).
    The variable strategies start their threshold at ``tau_ref`` (the calibration
    reference); novelty asks at ``setting x tau_ref``; ``seed`` drives the draws of
    the randomised and split strategies.
    """
    from faultbed.detector.online.strategies import (
        NoveltyFeedback,
        RandomizedVariableUncertainty,
        RelativeUncertainty,
        ScoreMargin,
        SplitStrategy,
        VariableUncertainty,
    )

    if name == "relative":
        return RelativeUncertainty(setting, float(options["relative_half_life_s"]) * rate_hz)
    if name == "novelty":
        return NoveltyFeedback(setting * tau_ref)
    if name not in EXTRA_STRATEGIES:
        raise ValueError(
            f"unknown strategy {name!r} (expected one of {', '.join(EXTRA_STRATEGIES)})"
        )
    window = max(1, round(float(options["variable_window_s"]) * rate_hz))
    step = float(options["variable_step"])
    if name == "variable":
        return VariableUncertainty(tau_ref, setting, step, window)
    if name == "randomized_variable":
        delta = float(options["variable_delta"])
        return RandomizedVariableUncertainty(tau_ref, setting, step, window, delta, seed)
    if name == "split":
        return SplitStrategy(tau_ref, setting, step, window, float(options["split_share"]), seed)
    threshold = float(options["score_threshold"])
    return ScoreMargin(threshold, ScoreMargin.start_for(threshold), setting, step, window)


def static_scores(student: Any, features: np.ndarray) -> np.ndarray:
    """``x' w`` of the offline head on every finite row (NaN elsewhere)."""
    X = np.asarray(features)
    out = np.full(X.shape[0], np.nan)
    w = np.asarray(student.head.w, dtype=np.float64)
    for s in range(0, X.shape[0], 8192):
        blk = X[s : s + 8192]
        ok = np.isfinite(blk).all(axis=1)
        out[s : s + 8192][ok] = blk[ok].astype(np.float64) @ w
    return out


def student_features(student: Any, stream: SeedStream, which: str = "faulty") -> np.ndarray:
    """The Student's features, mission by mission (NaN in each mission's warm-up)."""
    return stream.per_mission(student.stream_features, which)


def naive_features(naive: Any, stream: SeedStream, scored: np.ndarray, which: str) -> np.ndarray:
    """The naive baseline's raw rows, mission by mission, unscored where the Student
    is not (so both are scored, asked and counted on the same steps)."""
    X = stream.per_mission(naive.features, which).astype(np.float64, copy=True)
    X[~scored] = np.nan
    return X


def _suppressed(stats: Mapping[str, int]) -> int:
    return int(stats.get("refused_pending", 0)) + int(stats.get("refused_budget", 0))


def run_seed(
    stream: SeedStream,
    student: Any,
    naive: Any,
    teacher: Mapping[str, np.ndarray],
    *,
    variant: str,
    taus: Mapping[str, float],
    sweep: Sequence[tuple[float, float]],
    random_p: float,
    p_sweep: Sequence[float],
    operator: Mapping[str, Any],
    thresholds: Mapping[str, float],
    seed: int,
    every: int,
    keep_arrays: bool = False,
    extras: Mapping[str, Mapping[str, Any]] | None = None,
    extra_options: Mapping[str, float] | None = None,
    tau_ref: float | None = None,
) -> dict[str, Any]:
    """Every method on one seed's stream and its twins (module notes).

    Parameters
    ----------
    variant : str
        The RLS variant of the adaptive rows (``uncertainty``, ``random``).
    taus : mapping variant -> tau
        Tau of each variant's uncertainty row (all three are run on the same stream).
    sweep : sequence of (scale, tau)
        The tau sweep of ``variant`` (faulty stream only).
    random_p, p_sweep :
        Random feedback's share of answered scored steps, and its sweep.
    operator : mapping
        ``{"name": ..., **make_operator options}`` (without ``max_pending``).
    thresholds : mapping
        Alarm thresholds: ``teacher``, ``student`` (static and adaptive Student
        rows) and ``naive``.
    extras : mapping name -> {"variant", "setting"}, optional
        The strategies of :data:`EXTRA_STRATEGIES` to replay, each at its RLS variant
        and setting (both chosen on validation; their fronts are validation's), on
        the faulty stream and its twins; built by :func:`extra_strategy` from
        ``extra_options`` and ``tau_ref``.
    """
    from faultbed.detector.online.strategies import (
        ScheduledFeedback,
        UncertaintyFeedback,
        oracle_schedule,
        random_schedule,
    )

    L = int(student.config.window)
    scored = stream.scored(L)
    lab = stream.label.astype(np.float64)
    zeros = np.zeros_like(lab)
    delay = round(float(operator.get("delay_s", 0.0)) * stream.rate_hz)
    if operator["name"] != "late":
        delay = 0
    feats = student_features(student, stream, "faulty")
    twin_feats = student_features(student, stream, "twin")
    ok = np.isfinite(feats).all(axis=1)
    if not np.array_equal(ok, scored):
        raise ValueError("the Student's features are not finite exactly on the scored steps")
    from faultbed.detector.online.replay import quadratic_forms

    P0 = student.head.P  # every variant starts from the offline P
    q_f, q_t = quadratic_forms(P0, feats, scored), quadratic_forms(P0, twin_feats, scored)
    out: dict[str, Any] = {"stream": stream.summary(scored), "methods": {}, "fronts": {}}
    M = out["methods"]
    kw = {"every": every}

    def record(key, f_score, t_score, thr, run=None, twin_run=None):
        M[key] = method_metrics(
            stream,
            scored,
            f_score,
            t_score,
            asked=None if run is None else run.asked,
            answer=None if run is None else run.answer,
            twin_asked=None if twin_run is None else twin_run.asked,
            suppressed=0 if run is None else _suppressed(run.stats),
            threshold=thr,
            **kw,
        )

    record("constant", zeros, zeros, None)
    record("teacher", teacher["faulty"], teacher["twin"], thresholds["teacher"])
    st_f, st_t = static_scores(student, feats), static_scores(student, twin_feats)
    record("static", st_f, st_t, thresholds["student"])

    runs: dict[str, Any] = {}
    twin_runs: dict[str, Any] = {}
    for v, tau in taus.items():
        sv = with_variant(student, v)
        f = replay_strategy(sv, feats, lab, UncertaintyFeedback(tau), operator, seed, prior_q=q_f)
        t = replay_strategy(
            sv, twin_feats, zeros, UncertaintyFeedback(tau), operator, seed, prior_q=q_t
        )
        runs[v], twin_runs[v] = f, t
        key = "uncertainty" if v == variant else f"uncertainty_{v}"
        record(key, f.score, t.score, thresholds["student"], f, t)
        M[key]["tau"] = float(tau)
        M[key]["variant"] = v
        M[key]["windup"] = windup(f.uncertainty, f.answer, stream.label, scored)
        if v == variant and keep_arrays:
            out["arrays"] = {
                "label": stream.label,
                "scored": scored,
                "teacher": np.asarray(teacher["faulty"], float),
                "static": st_f,
                "score": f.score,
                "uncertainty": f.uncertainty,
                "asked": f.asked,
                "twin_uncertainty": t.uncertainty,
                "twin_asked": t.asked,
            }
    sv = with_variant(student, variant)
    n_q = int(scored.sum()) + 1

    def scheduled_run(s, X, labels, mask):
        return replay_strategy(
            s, X, labels, ScheduledFeedback(mask), operator, seed, max_pending=n_q
        )

    # Random feedback's questions: one draw of the scored steps, used by every row
    # that is answered "at random" (the Student's, its twin run, the naive baseline).
    mask = random_schedule(scored, random_p, delay, seed)
    rf, rt = scheduled_run(sv, feats, lab, mask), scheduled_run(sv, twin_feats, zeros, mask)
    record("random", rf.score, rt.score, thresholds["student"], rf, rt)
    M["random"]["p"] = float(random_p)

    # The oracle reads the labels: random's number of questions, at the fault onsets.
    def oracle(p):
        return oracle_schedule(stream.label, scored, round(p * int(scored.sum())), delay)

    om = oracle(random_p)
    of, ot = scheduled_run(sv, feats, lab, om), scheduled_run(sv, twin_feats, zeros, om)
    record("oracle", of.score, ot.score, thresholds["student"], of, ot)
    M["oracle"]["p"] = float(random_p)

    # The naive baseline, answered at random feedback's steps and at uncertainty's.
    nf = naive_features(naive, stream, scored, "faulty")
    nt = naive_features(naive, stream, scored, "twin")
    nv = with_variant(naive, variant)
    for key, fm, tm in (
        ("naive_random", mask, mask),
        ("naive_uncertainty", runs[variant].asked[scored], twin_runs[variant].asked[scored]),
    ):
        a, b = scheduled_run(nv, nf, lab, fm), scheduled_run(nv, nt, zeros, tm)
        record(key, a.score, b.score, thresholds["naive"], a, b)

    # Fronts (faulty stream): (answered, VUS-PR, setting), the static Student at 0.
    base = (0, M["static"]["vus_pr"], None)
    for name, spec in (extras or {}).items():
        se = with_variant(student, spec["variant"])

        def build(x, name=name):
            return extra_strategy(
                name,
                x,
                tau_ref=float(tau_ref),
                options=extra_options,
                rate_hz=stream.rate_hz,
                seed=seed,
            )

        f = replay_strategy(se, feats, lab, build(spec["setting"]), operator, seed, prior_q=q_f)
        t = replay_strategy(
            se, twin_feats, zeros, build(spec["setting"]), operator, seed, prior_q=q_t
        )
        record(name, f.score, t.score, thresholds["student"], f, t)
        M[name].update(variant=spec["variant"], setting=float(spec["setting"]))
        M[name]["windup"] = windup(f.uncertainty, f.answer, stream.label, scored)
    front = [base]
    for scale, tau in sweep:
        if np.isclose(tau, taus[variant], rtol=1e-12):
            r = runs[variant]
        else:
            r = replay_strategy(
                sv, feats, lab, UncertaintyFeedback(tau), operator, seed, prior_q=q_f
            )
        front.append(
            (
                int(np.isfinite(r.answer).sum()),
                vus_pr(stream.label[scored], r.score[scored], stream.window),
                scale,
            )
        )
    out["fronts"]["uncertainty"] = front
    front = [base]
    for p in p_sweep:
        if np.isclose(p, random_p):
            r = rf
        else:
            r = scheduled_run(sv, feats, lab, random_schedule(scored, p, delay, seed))
        front.append(
            (
                int(np.isfinite(r.answer).sum()),
                vus_pr(stream.label[scored], r.score[scored], stream.window),
                float(p),
            )
        )
    out["fronts"]["random"] = front
    front = [base]
    for p in p_sweep:
        r = of if np.isclose(p, random_p) else scheduled_run(sv, feats, lab, oracle(p))
        front.append(
            (
                int(np.isfinite(r.answer).sum()),
                vus_pr(stream.label[scored], r.score[scored], stream.window),
                float(p),
            )
        )
    out["fronts"]["oracle"] = front
    return out


def validate_seed(
    stream: SeedStream,
    student: Any,
    *,
    variants: Sequence[str],
    sweep: Sequence[tuple[float, float]],
    operator: Mapping[str, Any],
    seed: int,
    p_sweep: Sequence[float] = (),
    extras: Mapping[str, Sequence[float]] | None = None,
    extra_options: Mapping[str, float] | None = None,
    tau_ref: float | None = None,
) -> dict[str, Any]:
    """Each variant's uncertainty front on one validation seed (faulty stream), and
    random feedback's front along ``p_sweep`` with each variant (as the test seeds
    replay random feedback with the chosen variant).

    ``extras`` (name -> settings) adds each strategy of :data:`EXTRA_STRATEGIES`
    along its settings with every variant.

    Returns ``{"n_scored", "static", "fronts": {variant: [(scale, answered, vus)]},
    "random": {variant: [(p, answered, vus)]}, "extra": {name: {variant: [(setting,
    answered, vus)]}}}``.
    """
    from faultbed.detector.online.strategies import (
        ScheduledFeedback,
        UncertaintyFeedback,
        random_schedule,
    )

    L = int(student.config.window)
    scored = stream.scored(L)
    lab = stream.label.astype(np.float64)
    feats = student_features(student, stream, "faulty")
    from faultbed.detector.online.replay import quadratic_forms

    q0 = quadratic_forms(student.head.P, feats, scored)
    w = stream.window
    delay = 0
    if operator["name"] == "late":
        delay = round(float(operator.get("delay_s", 0.0)) * stream.rate_hz)
    out: dict[str, Any] = {
        "n_scored": int(scored.sum()),
        "static": vus_pr(stream.label[scored], static_scores(student, feats)[scored], w),
        "fronts": {},
        "random": {},
        "extra": {name: {} for name in extras or {}},
    }
    n_q = int(scored.sum()) + 1
    for v in variants:
        sv = with_variant(student, v)
        rows = []
        for scale, tau in sweep:
            r = replay_strategy(
                sv, feats, lab, UncertaintyFeedback(tau), operator, seed, prior_q=q0
            )
            vus = vus_pr(stream.label[scored], r.score[scored], w)
            rows.append((float(scale), int(np.isfinite(r.answer).sum()), vus))
        out["fronts"][v] = rows
        rows = []
        for p in p_sweep:
            mask = ScheduledFeedback(random_schedule(scored, p, delay, seed))
            r = replay_strategy(sv, feats, lab, mask, operator, seed, max_pending=n_q)
            vus = vus_pr(stream.label[scored], r.score[scored], w)
            rows.append((float(p), int(np.isfinite(r.answer).sum()), vus))
        out["random"][v] = rows
        for name, settings in (extras or {}).items():
            rows = []
            for x in settings:
                st = extra_strategy(
                    name,
                    x,
                    tau_ref=float(tau_ref),
                    options=extra_options,
                    rate_hz=stream.rate_hz,
                    seed=seed,
                )
                r = replay_strategy(sv, feats, lab, st, operator, seed, prior_q=q0)
                vus = vus_pr(stream.label[scored], r.score[scored], w)
                rows.append((float(x), int(np.isfinite(r.answer).sum()), vus))
            out["extra"][name][v] = rows
    return out
