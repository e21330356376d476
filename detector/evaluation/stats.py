"""Means with 95 % intervals over seeds, paired differences, and the verdict rule.

Every figure ``faultbed run`` and ``faultbed eval`` report is a mean over test seeds
with a Student-t 95 % interval (scipy's t quantile; seeds are the independent units,
missions within a seed are not), cut to the range the figure can take (``bounds``:
VUS-PR and shares in [0, 1], counts, delays and rates at least 0). The true mean lies
in that range, so the cut interval covers it as often as the whole one does. With
fewer than :data:`MIN_SEEDS` seeds there is no interval: a t interval on two values
has t = 12.7 and tells nothing, so it is not printed ("2 seeds: no interval").

Every claim is a paired difference, seed by seed, with its own interval, and it is
decided by that interval alone:

- ``holds``: the interval lies above zero;
- ``fails``: the interval lies below zero;
- ``not resolved``: it contains zero, or there are fewer than :data:`MIN_SEEDS` seeds.

Examples
--------
>>> m = mean_ci([0.5, 0.6, 0.7])
>>> round(m["mean"], 3), round(m["lo"], 3), round(m["hi"], 3), m["n"]
(0.6, 0.352, 0.848, 3)
>>> m = mean_ci([0.9, 0.99, 1.0], bounds=UNIT)  # VUS-PR cannot exceed 1
>>> round(m["lo"], 3), m["hi"]
(0.827, 1.0)
>>> format_ci(mean_ci([0.91, 0.95]))
'0.930 (2 seeds: no interval)'
>>> claim([0.6, 0.7, 0.65], [0.5, 0.52, 0.49])["verdict"]
'holds'
>>> claim([0.6, 0.4], [0.5, 0.5])["verdict"]
'not resolved'
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats as _st

__all__ = [
    "FIGURE_BOUNDS",
    "MIN_SEEDS",
    "NON_NEGATIVE",
    "UNIT",
    "VERDICTS",
    "claim",
    "figure_ci",
    "format_ci",
    "mean_ci",
    "verdict",
]

VERDICTS = ("holds", "fails", "not resolved")

#: Seeds needed for an interval (and so for a verdict).
MIN_SEEDS = 3
#: The range of VUS-PR, shares and ratios in [0, 1].
UNIT = (0.0, 1.0)
#: The range of counts, delays and rates.
NON_NEGATIVE = (0.0, math.inf)

#: The range of each figure ``faultbed run`` and ``faultbed eval`` report, by name.
FIGURE_BOUNDS: dict[str, tuple[float, float]] = {
    **dict.fromkeys(
        ("vus_pr", "twin_vus_pr", "mission_mean", "mission_mean_twin", "detected",
         "anomaly_ratio", "twin", "uncertainty", "random_at_budget", "oracle_at_budget",
         "asked_in_fault", "onset_coverage", "vus_pr_observable", "twin_vus_pr_observable",
         "observable_share", "recall", "recall_1st", "recall_2nd", "recall_3rd",
         "alarm_share"),
        UNIT,
    ),
    # recall right after learning minus recall at the next occurrence
    "forgetting_drop": (-1.0, 1.0),
    **dict.fromkeys(
        ("asked", "answered", "dropped", "suppressed", "twin_asked", "delay_s",
         "false_alarms_per_h", "n_scored", "budget", "random_answers_to_match",
         "twin_ask_ratio", "question_lift", "first_question_delay_s",
         "questions_per_h_fault", "questions_per_h_nominal", "asked_first_h",
         "asked_last_h", "twin_alarms_first_h", "twin_alarms_last_h"),
        NON_NEGATIVE,
    ),
}  # fmt: skip


def figure_ci(name: str, values: Sequence[float]) -> dict[str, float]:
    """:func:`mean_ci` of the figure ``name``, cut to its range in :data:`FIGURE_BOUNDS`."""
    return mean_ci(values, bounds=FIGURE_BOUNDS[name])


def mean_ci(
    values: Sequence[float],
    level: float = 0.95,
    bounds: tuple[float, float] = (-math.inf, math.inf),
) -> dict[str, float]:
    """Mean and two-sided t interval of ``values`` (NaN entries are left out), the
    interval cut to ``bounds`` (the range the figure can take: :data:`UNIT`,
    :data:`NON_NEGATIVE`).

    Returns ``{"mean", "lo", "hi", "sd", "n"}``; with fewer than :data:`MIN_SEEDS`
    values there is no interval (lo = hi = NaN), with none everything is NaN.
    """
    v = np.asarray([float(x) for x in values], dtype=np.float64)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"mean": float("nan"), "lo": float("nan"), "hi": float("nan"), "sd": 0.0, "n": 0}
    mean = float(v.mean())
    sd = float(v.std(ddof=1)) if n > 1 else 0.0
    if n < MIN_SEEDS:
        return {"mean": mean, "lo": float("nan"), "hi": float("nan"), "sd": sd, "n": n}
    half = float(_st.t.ppf(0.5 + level / 2, n - 1)) * sd / float(np.sqrt(n))
    lo, hi = max(mean - half, bounds[0]), min(mean + half, bounds[1])
    return {"mean": mean, "lo": lo, "hi": hi, "sd": sd, "n": n}


def format_ci(c: Mapping[str, Any] | None, digits: int = 3) -> str:
    """``mean [lo, hi]``; ``mean (2 seeds: no interval)`` below :data:`MIN_SEEDS`
    seeds (just the mean with one); ``n/a`` without a value."""
    if not c or not c.get("n") or not math.isfinite(c.get("mean", math.nan)):
        return "n/a"
    m = f"{c['mean']:.{digits}f}"
    lo, hi = c.get("lo"), c.get("hi")
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        n = int(c["n"])
        return m if n == 1 else f"{m} ({n} seeds: no interval)"
    return f"{m} [{lo:.{digits}f}, {hi:.{digits}f}]"


def verdict(ci: dict[str, float]) -> str:
    """``holds`` / ``fails`` / ``not resolved`` for the interval of a difference."""
    lo, hi = ci["lo"], ci["hi"]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "not resolved"
    if lo > 0:
        return "holds"
    if hi < 0:
        return "fails"
    return "not resolved"


def claim(a: Sequence[float], b: Sequence[float], level: float = 0.95) -> dict[str, object]:
    """The paired difference ``a - b`` over seeds (same order), its interval and verdict.

    Seeds where either side is NaN are left out of the pairs.
    """
    x = np.asarray([float(v) for v in a], dtype=np.float64)
    y = np.asarray([float(v) for v in b], dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired values differ in number: {x.size} and {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    d = mean_ci(x[ok] - y[ok], level)
    return {**d, "verdict": verdict(d), "diffs": (x - y).tolist()}
