"""Means with 95 % intervals over seeds, paired differences, and the verdict rule.

Every figure ``faultbed run`` reports is a mean over test seeds with a Student-t 95 %
interval (scipy's t quantile; seeds are the independent units, missions within a
seed are not). Every claim is a paired difference, seed by seed, with its own
interval, and it is decided by that interval alone:

- ``holds``: the interval lies above zero;
- ``fails``: the interval lies below zero;
- ``not resolved``: it contains zero, or there are fewer than two seeds.

Examples
--------
>>> m = mean_ci([0.5, 0.6, 0.7])
>>> round(m["mean"], 3), round(m["lo"], 3), round(m["hi"], 3), m["n"]
(0.6, 0.352, 0.848, 3)
>>> claim([0.6, 0.7, 0.65], [0.5, 0.52, 0.49])["verdict"]
'holds'
>>> claim([0.6, 0.4], [0.5, 0.5])["verdict"]
'not resolved'
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats as _st

__all__ = ["VERDICTS", "claim", "mean_ci", "verdict"]

VERDICTS = ("holds", "fails", "not resolved")


def mean_ci(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Mean and two-sided t interval of ``values`` (NaN entries are left out).

    Returns ``{"mean", "lo", "hi", "sd", "n"}``; with one value the interval is that
    value's point (lo = hi = NaN), with none everything is NaN.
    """
    v = np.asarray([float(x) for x in values], dtype=np.float64)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"mean": float("nan"), "lo": float("nan"), "hi": float("nan"), "sd": 0.0, "n": 0}
    mean = float(v.mean())
    if n == 1:
        return {"mean": mean, "lo": float("nan"), "hi": float("nan"), "sd": 0.0, "n": 1}
    sd = float(v.std(ddof=1))
    half = float(_st.t.ppf(0.5 + level / 2, n - 1)) * sd / float(np.sqrt(n))
    return {"mean": mean, "lo": mean - half, "hi": mean + half, "sd": sd, "n": n}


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
