"""Per-seed results of ``faultbed run`` turned into means, intervals and verdicts.

Input: the per-seed dictionaries of :func:`faultbed.detector.evaluation.protocol.run_seed`. Output:
every
method's figures as mean and 95 % interval over test seeds
(:mod:`faultbed.detector.evaluation.stats`),
per fault kind, the targeting figures, the equal-budget comparison of uncertainty and
random feedback along their fronts, and the paper's claims as paired differences,
each with its verdict (``holds`` / ``fails`` / ``not resolved``).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from faultbed.detector.evaluation.protocol import EXTRA_STRATEGIES, answers_to_reach, front_at
from faultbed.detector.evaluation.stats import claim, figure_ci

__all__ = ["METHODS", "summarise"]

#: rows of the headline table, in order, with the name a reader sees
METHODS = {
    "constant": "Constant score",
    "teacher": "Teacher alone",
    "static": "Static Student",
    "uncertainty": "Adaptive Student, uncertainty feedback",
    "random": "Adaptive Student, random feedback",
    "relative": "Adaptive Student, relative uncertainty",
    "variable": "Adaptive Student, variable uncertainty",
    "randomized_variable": "Adaptive Student, randomised variable uncertainty",
    "split": "Adaptive Student, split strategy",
    "margin": "Adaptive Student, score margin",
    "novelty": "Adaptive Student, novelty",
    "naive_uncertainty": "Naive RLS on raw channels, uncertainty's answers",
    "naive_random": "Naive RLS on raw channels, random's answers",
    "oracle": "Oracle questions (reads the labels), random's number",
    "uncertainty_paper": "Uncertainty feedback, RLS variant paper",
    "uncertainty_bounded": "Uncertainty feedback, RLS variant bounded",
    "uncertainty_directional": "Uncertainty feedback, RLS variant directional",
}

_FIELDS = (
    "vus_pr",
    "twin_vus_pr",
    "vus_pr_observable",
    "twin_vus_pr_observable",
    "observable_share",
    "mission_mean",
    "mission_mean_twin",
    "asked",
    "answered",
    "dropped",
    "suppressed",
    "twin_asked",
    "asked_in_fault",
    "question_lift",
    "onset_coverage",
    "first_question_delay_s",
    "questions_per_h_fault",
    "questions_per_h_nominal",
)


#: The figures of a method's ``alarms`` (protocol.alarm_metrics).
ALARM_FIELDS = ("detected", "delay_s", "false_alarms_per_h", "alarm_share")


def _col(seeds: Sequence[Mapping[str, Any]], method: str, field: str) -> list[float]:
    out = []
    for s in seeds:
        m = s["methods"].get(method)
        if m is None:
            out.append(float("nan"))
        elif field in ALARM_FIELDS:
            out.append(float(m.get("alarms", {}).get(field, float("nan"))))
        else:
            out.append(float(m.get(field, float("nan"))))
    return out


def _pts(front: Sequence[Sequence[Any]]) -> list[tuple[float, float]]:
    return [(float(p[0]), float(p[1])) for p in front]


def summarise(res: Mapping[str, Any], cfg: Any = None) -> dict[str, Any]:
    """Aggregate one Teacher's per-seed results (``res["per_seed"]``)."""
    seeds = res["per_seed"]
    n = len(seeds)
    methods = [m for m in METHODS if m in seeds[0]["methods"]]
    out: dict[str, Any] = {"n_seeds": n, "methods": {}, "per_kind": {}, "claims": []}
    out["anomaly_ratio"] = figure_ci("anomaly_ratio", [s["stream"]["anomaly_ratio"] for s in seeds])
    out["n_scored"] = figure_ci("n_scored", [s["stream"]["n_scored"] for s in seeds])
    for m in methods:
        row = {f: figure_ci(f, _col(seeds, m, f)) for f in _FIELDS}
        for f in ALARM_FIELDS:
            row[f] = figure_ci(f, _col(seeds, m, f))
        first = seeds[0]["methods"][m]
        for k in ("tau", "variant", "p", "setting"):
            if k in first:
                row[k] = first[k]
        if all("windup" in s["methods"][m] for s in seeds):
            arr = np.asarray([s["methods"][m]["windup"] for s in seeds], float)
            with warnings.catch_warnings():  # bins no seed reached are NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                row["windup"] = np.nanmedian(arr, axis=0).tolist()
        curves = [s["methods"][m].get("curve") for s in seeds]
        if all(c is not None for c in curves) and len({len(c) for c in curves}) == 1:
            arr = np.asarray(curves, float)
            with warnings.catch_warnings():  # prefixes before the first fault are NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                row["curve_mean"] = np.nanmean(arr, axis=0).tolist() if arr.size else []
        out["methods"][m] = row
        kinds: dict[str, list[list[float]]] = {}
        for s in seeds:
            per = s["methods"][m]["per_mission"]
            per_t = s["methods"][m]["per_mission_twin"]
            by: dict[str, list[tuple[float, float]]] = {}
            for sp, v, vt in zip(s["stream"]["missions"], per, per_t, strict=True):
                by.setdefault(sp["faults"] or "nominal", []).append((v, vt))
            for k, vals in by.items():
                kinds.setdefault(k, [[], []])
                kinds[k][0].append(float(np.nanmean([a for a, _ in vals])))
                kinds[k][1].append(float(np.nanmean([b for _, b in vals])))
        out["per_kind"][m] = {
            k: {
                "vus_pr": figure_ci("vus_pr", a),
                "twin": figure_ci("twin", b),
                "minus_twin": claim(a, b),
            }
            for k, (a, b) in kinds.items()
        }
    # Fronts and the equal-budget comparison, seed by seed.
    fronts = {
        k: [s["fronts"][k] for s in seeds]
        for k in seeds[0]["fronts"]
        if all(k in s["fronts"] for s in seeds)
    }
    out["fronts"] = {}
    for k, fs in fronts.items():
        # every seed's front has the same settings in the same order
        out["fronts"][k] = [
            {
                "setting": fs[0][i][2],
                "answered": figure_ci("answered", [f[i][0] for f in fs]),
                "vus_pr": figure_ci("vus_pr", [f[i][1] for f in fs]),
            }
            for i in range(len(fs[0]))
        ]
    unc_n = _col(seeds, "uncertainty", "answered")
    unc_v = _col(seeds, "uncertainty", "vus_pr")
    rnd_at = [front_at(_pts(f), b) for f, b in zip(fronts["random"], unc_n, strict=True)]
    rnd_need = [answers_to_reach(_pts(f), v) for f, v in zip(fronts["random"], unc_v, strict=True)]
    out["equal_budget"] = {
        "budget": figure_ci("budget", unc_n),
        "uncertainty": figure_ci("uncertainty", unc_v),
        "random_at_budget": figure_ci("random_at_budget", rnd_at),
        **(
            {}
            if "oracle" not in fronts
            else {
                "oracle_at_budget": figure_ci(
                    "oracle_at_budget",
                    [front_at(_pts(f), b) for f, b in zip(fronts["oracle"], unc_n, strict=True)],
                )
            }
        ),
        "random_answers_to_match": figure_ci("random_answers_to_match", rnd_need),
        "random_answers_to_match_per_seed": rnd_need,
    }
    # The other strategies against random's front at their own answers.
    out["strategies"] = {}
    for k in [m for m in methods if m in EXTRA_STRATEGIES]:
        n_k, v_k = _col(seeds, k, "answered"), _col(seeds, k, "vus_pr")
        out["strategies"][k] = {
            "budget": figure_ci("budget", n_k),
            "vus_pr": figure_ci("vus_pr", v_k),
            "random_at_budget": figure_ci(
                "random_at_budget",
                [front_at(_pts(f), b) for f, b in zip(fronts["random"], n_k, strict=True)],
            ),
        }
        if "oracle" in fronts:
            out["strategies"][k]["oracle_at_budget"] = figure_ci(
                "oracle_at_budget",
                [front_at(_pts(f), b) for f, b in zip(fronts["oracle"], n_k, strict=True)],
            )
    out["chosen_strategy"] = res.get("validation", {}).get("strategy", "uncertainty")
    twin_ratio = [
        t / a if a > 0 else float("nan")
        for t, a in zip(
            _col(seeds, "uncertainty", "twin_asked"),
            _col(seeds, "uncertainty", "asked"),
            strict=True,
        )
    ]
    out["twin_ask_ratio"] = figure_ci("twin_ask_ratio", twin_ratio)

    def add(name: str, text: str, a: list[float], b: list[float]) -> None:
        out["claims"].append({"name": name, "claim": text, **claim(a, b)})

    v = {m: _col(seeds, m, "vus_pr") for m in methods}
    add(
        "adaptive-static",
        "Adaptive Student (uncertainty feedback) above the static Student",
        v["uncertainty"],
        v["static"],
    )
    add(
        "adaptive-teacher",
        "Adaptive Student (uncertainty feedback) above the Teacher alone",
        v["uncertainty"],
        v["teacher"],
    )
    add(
        "uncertainty-random",
        "Uncertainty feedback above random feedback at the same number of answers",
        unc_v,
        rnd_at,
    )
    add(
        "adaptive-naive",
        "Adaptive Student above the naive RLS given the same answers",
        v["uncertainty"],
        v["naive_uncertainty"],
    )
    lift = _col(seeds, "uncertainty", "question_lift")
    add(
        "question-lift",
        "Uncertainty feedback's questions land in fault windows more than random ones "
        "(question lift above 1)",
        lift,
        [1.0] * len(lift),
    )
    add(
        "asks-in-faults",
        "Uncertainty feedback asks more per hour in fault windows than on the nominal "
        "stretches of the same stream",
        _col(seeds, "uncertainty", "questions_per_h_fault"),
        _col(seeds, "uncertainty", "questions_per_h_nominal"),
    )
    for k in out["strategies"]:
        n_k = _col(seeds, k, "answered")
        add(
            f"{k}-random",
            f"{METHODS[k]} above random feedback at the same number of answers",
            v[k],
            [front_at(_pts(f), b) for f, b in zip(fronts["random"], n_k, strict=True)],
        )
        lift_k = _col(seeds, k, "question_lift")
        add(
            f"{k}-lift",
            f"{METHODS[k]}: questions land in fault windows more than random ones "
            "(question lift above 1)",
            lift_k,
            [1.0] * len(lift_k),
        )
    for m in methods:
        if m == "constant":
            continue
        add(
            f"{m}-twin",
            f"{METHODS[m]} scores the faulty stream above its twins",
            v[m],
            _col(seeds, m, "twin_vus_pr"),
        )
    return out
