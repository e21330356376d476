"""Explanations scored against the truth: do a Student's top channels name what the
fault moved?

The twin knows which channels each fault moved (:mod:`faultbed.scenarios.truth`), so an
attribution (:mod:`faultbed.models.attribution`) can be checked instead of judged by
eye. At probe steps inside each fault window (every ``every_s`` seconds from the
window's first full Student window), each route ranks the Student's channels; a probe
is a **hit** when one of its top ``k`` channels is affected. Duplicate channels count
as their sources (:data:`GROUPS`): blaming ``wheel.fl.current`` for a moved
``wheel.fl.torque`` is not an error.

Two references come with every route: the largest-z channel (what an operator already
has) and a random ranking, whose hit rate is exact rather than drawn:
``1 - C(n - a, k) / C(n, k)`` for ``a`` affected of ``n`` channels.

Beside the hit rate, each route's **attribution AUROC** at every probe
(:func:`channel_auroc`): the chance that an affected channel is ranked above an
unaffected one (ties count half), so the whole ranking counts, not its top ``k``. A
random ranking's is 0.5 exactly. A probe where every channel, or none, is affected
has no AUROC and is left out of the mean.

With a Teacher, its own attribution (``channel_attribution``: the residuals'
exceedances spread over the channels each reads, or a reconstruction Teacher's
calibrated error per channel) is scored at the same probes, over the recording's
channels, with the random reference for that many channels (``teacher_random``).

Examples
--------
>>> round(random_hit_rate(47, 3, 3), 4)
0.1832
>>> channel_auroc(np.array([0.9, 0.1, 0.5, 0.5]), ["a", "b", "c", "d"], {"a", "c"})
0.875
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from math import comb
from typing import Any

import numpy as np

__all__ = [
    "GROUPS",
    "ROUTES",
    "channel_auroc",
    "explain_recording",
    "random_hit_rate",
    "summarise",
    "summarise_seeds",
]

_W = ("fl", "fr", "rl", "rr")
#: Duplicate channel -> the channels it is computed from (the Teachers' duplicates list).
GROUPS: dict[str, tuple[str, ...]] = {
    **{f"wheel.{w}.torque": (f"wheel.{w}.current",) for w in _W},
    "battery.power": ("battery.voltage", "battery.current"),
    "odom.v": tuple(f"wheel.{w}.speed" for w in _W),
    "odom.w": tuple(f"wheel.{w}.speed" for w in _W),
}
ROUTES = ("occlusion", "head", "uncertainty", "zscore")


def random_hit_rate(n: int, affected: int, k: int) -> float:
    """Chance that ``k`` channels drawn at random from ``n`` hold one of ``affected``."""
    if n <= 0 or affected <= 0:
        return 0.0
    k = min(k, n)
    return 1.0 - comb(n - affected, k) / comb(n, k)


def channel_auroc(attribution: np.ndarray, names: Sequence[str], blame: set[str]) -> float:
    """AUROC of one attribution over ``names`` against the channels to blame: the chance
    that a blamed channel outranks an unblamed one, ties half (NaN when all or none are
    to blame). NaN attributions rank as 0, as in the top-``k`` test."""
    from scipy.stats import rankdata

    pos = np.array([n in blame for n in names])
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if not n_pos or not n_neg:
        return float("nan")
    r = rankdata(np.nan_to_num(np.asarray(attribution, np.float64)))
    return float((r[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def _blamable(affected: Sequence[str]) -> set[str]:
    out = set(affected)
    for c in affected:
        out.update(GROUPS.get(c, ()))
    return out


def explain_recording(
    student: Any,
    faulty: Any,
    twin: Any,
    *,
    k: int = 3,
    every_s: float = 1.0,
    teacher: Any = None,
    teacher_rank: np.ndarray | None = None,
    routes: Sequence[str] = ROUTES,
) -> list[dict[str, Any]]:
    """One row per fault window: its kind, the probes, and each route's hit rate.

    ``student`` is a :class:`~faultbed.models.student.Student`; ``faulty`` and ``twin``
    are recordings of the same mission; ``teacher``, optional, a Teacher fitted on
    the recording's channels with a ``channel_attribution`` method, or instead
    ``teacher_rank``, the rank of each of the recording's channels in its attribution at
    every step ((T, channels): 1 for the most blamed, tied attributions share a rank, as
    ``faultbed run`` stores them); ``routes`` the
    Student's routes to score (a subset of :data:`ROUTES`). A window shorter than the
    Student's window has no probe (and no row).
    """
    bad = [r for r in routes if r not in ROUTES]
    if bad:
        raise ValueError(f"unknown attribution route {bad[0]!r}; choose from {ROUTES}")
    from faultbed.models.attribution import head, occlusion, uncertainty, zscore
    from faultbed.scenarios.truth import ground_truth

    truth = ground_truth(faulty, twin)
    cols = [list(faulty.channels).index(c) for c in student.channels]
    x = faulty.data[:, cols]
    L = student.config.window
    rate = float(faulty.sample_rate_hz)
    names = list(student.channels)
    t_att = None
    if teacher is not None and teacher_rank is not None:
        raise ValueError("give a teacher or its ranks, not both")
    if teacher_rank is not None:
        t_names = list(faulty.channels)
        t_rank = np.asarray(teacher_rank)
        if t_rank.shape != (faulty.n_samples, len(t_names)):
            raise ValueError(
                f"teacher_rank: expected ({faulty.n_samples}, {len(t_names)}), got {t_rank.shape}"
            )
    if teacher is not None:
        if not hasattr(teacher, "channel_attribution"):
            raise ValueError(f"a {teacher.kind} Teacher has no channel attribution")
        t_names = list(teacher.channels)
        lacking = [c for c in t_names if c not in faulty.channels]
        if lacking:
            raise ValueError(f"the recording lacks the Teacher's channel {lacking[0]!r}")
        t_cols = [list(faulty.channels).index(c) for c in t_names]
        t_att = np.asarray(teacher.channel_attribution(faulty.data[:, t_cols]), np.float64)
    rows = []
    for w in truth["windows"]:
        blame = _blamable(w["affected"])
        a0 = max(round(w["start"] * rate) + L - 1, L - 1)
        b0 = min(round(w["end"] * rate), faulty.n_samples)
        probes = list(range(a0, b0, max(1, round(every_s * rate))))
        if not probes:
            continue
        hits = {r: 0 for r in routes}
        aucs: dict[str, list[float]] = {r: [] for r in (*routes, "teacher")}
        t_hits = 0
        fns = {"occlusion": occlusion, "head": head, "uncertainty": uncertainty, "zscore": zscore}
        for s in probes:
            for route in routes:
                a = fns[route](student, x, s)
                hits[route] += _hit(a, names, blame, k)
                aucs[route].append(channel_auroc(a, names, blame))
            if t_att is not None:
                t_hits += _hit(t_att[s], t_names, blame, k)
                aucs["teacher"].append(channel_auroc(t_att[s], t_names, blame))
            elif teacher_rank is not None:
                # ties broken by channel order, as the attribution's own top k would be
                top = np.argsort(t_rank[s], kind="stable")[:k]
                t_hits += _blamed(top, t_names, blame)
                aucs["teacher"].append(channel_auroc(-t_rank[s], t_names, blame))
        n_aff = sum(1 for c in names if c in blame)
        row = {
            "window": w["name"],
            "kind": w["kind"],
            "probes": len(probes),
            "affected_student_channels": n_aff,
            **{r: hits[r] / len(probes) for r in routes},
            "random": random_hit_rate(len(names), n_aff, k),
            **{f"{r}_auroc": _mean(aucs[r]) for r in routes},
        }
        if t_att is not None or teacher_rank is not None:
            row["teacher"] = t_hits / len(probes)
            n_t = sum(1 for c in t_names if c in blame)
            row["teacher_random"] = random_hit_rate(len(t_names), n_t, k)
            if aucs["teacher"]:
                row["teacher_auroc"] = _mean(aucs["teacher"])
        rows.append(row)
    return rows


def _mean(values: Sequence[float]) -> float:
    """The mean of the defined values (NaN when none is)."""
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else float("nan")


def _hit(attribution: np.ndarray, names: Sequence[str], blame: set[str], k: int) -> bool:
    """Whether one of the ``k`` channels with the largest attribution is to blame."""
    order = np.argsort(-np.nan_to_num(np.asarray(attribution, np.float64)), kind="stable")
    return _blamed(order[:k], names, blame)


def _blamed(top: Sequence[int], names: Sequence[str], blame: set[str]) -> bool:
    """Whether one of the channels ``top`` (indices into ``names``) is to blame."""
    return any(names[i] in blame for i in top)


#: The figures of a row, in the order the report shows them.
FIGURES = (
    *ROUTES, "random", "teacher", "teacher_random", *(f"{r}_auroc" for r in (*ROUTES, "teacher"))
)  # fmt: skip


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """Hit rates and AUROCs per fault kind (probe-weighted means over the windows where
    each is defined) for every route and the references."""
    out: dict[str, dict[str, float]] = {}
    kinds = sorted({r["kind"] for r in rows})
    for kind in kinds:
        rs = [r for r in rows if r["kind"] == kind]
        keys = [key for key in FIGURES if key in rs[0]]
        out[kind] = {}
        for key in keys:
            ws = [(r[key], r["probes"]) for r in rs if key in r and not math.isnan(r[key])]
            n = sum(p for _, p in ws)
            out[kind][key] = sum(v * p for v, p in ws) / n if n else float("nan")
        out[kind]["windows"] = len(rs)
    return out


def summarise_seeds(per_seed: Sequence[Mapping[str, Mapping[str, float]]]) -> dict[str, Any]:
    """Means with intervals over seeds of :func:`summarise`'s hit rates: ``{kind:
    {route: mean_ci, ..., "windows": total}}`` (a kind absent from a seed counts as
    missing there, not as 0)."""
    from faultbed.detector.evaluation.stats import mean_ci

    kinds = sorted({k for s in per_seed for k in s})
    out: dict[str, Any] = {}
    for kind in kinds:
        rows = [s[kind] for s in per_seed if kind in s]
        keys = [key for key in rows[0] if key != "windows"]
        out[kind] = {
            key: mean_ci([r.get(key, float("nan")) for r in rows], bounds=(0.0, 1.0))
            for key in keys
        }
        out[kind]["windows"] = int(sum(r["windows"] for r in rows))
    return out
