"""Write a run's ``results.json``, ``report.md`` and PNG figures.

The input is the results dictionary built by :mod:`faultbed.detector.pipeline.run` (plain JSON
types; per Teacher, the per-seed results of :mod:`faultbed.detector.evaluation.protocol` and their
summary from :mod:`faultbed.detector.evaluation.summary`) and, for the stream plot, the first test
seed's arrays. Figures follow the
paper: cumulative VUS-PR over the replayed stream with a vertical line at each
mission change (its Figure 4), the Pareto front of final VUS-PR against operator
interventions over tau (Figure 5), the augmentation ablation (Figure 3), and a
stream plot of score, uncertainty, queries and ground truth. Every file is written
through a temporary file and a rename, so a reader never sees half a report.
"""

from __future__ import annotations

import io
import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.evaluation.protocol import EXTRA_STRATEGIES, ONSET_WINDOW_S
from faultbed.detector.evaluation.stats import UNIT
from faultbed.detector.evaluation.summary import METHODS
from faultbed.models.rls import VARIANTS

from faultbed.clock import SAMPLES_PER_S
from faultbed.files import write_bytes, write_text

#: results.json layout version (bump on any change of its keys)
SCHEMA_VERSION = 3

# The paper's figures (its robot was real, ours is simulated: a comparison in kind).
PAPER_VUS: dict[str, str] = {
    "teacher": "0.26",
    "static": "0.35",
    "uncertainty": "0.75",
    "random": "0.52",
    "naive_random": "0.41",
}
PAPER_INTERVENTIONS: dict[str, str] = {"random": "~12,000", "uncertainty": "1,224-1,833"}
COLORS: dict[str, str] = {
    "constant": "0.6",
    "teacher": "tab:purple",
    "static": "tab:blue",
    "uncertainty": "tab:green",
    "random": "tab:orange",
    "naive_uncertainty": "tab:red",
    "naive_random": "tab:brown",
    "oracle": "0.2",
    "relative": "tab:olive",
    "variable": "tab:pink",
    "randomized_variable": "tab:cyan",
    "split": "tab:gray",
    "margin": "gold",
    "novelty": "teal",
}
FIGURES = ("cumulative.png", "pareto.png", "windup.png", "ablation.png", "stream.png")
HEADLINE = (
    "constant",
    "teacher",
    "static",
    "uncertainty",
    *EXTRA_STRATEGIES,
    "random",
    "oracle",
    "naive_uncertainty",
    "naive_random",
)


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def _ci(c: Mapping[str, Any] | None, digits: int = 3) -> str:
    """``mean [lo, hi]`` (no interval below three seeds: stats.format_ci)."""
    from faultbed.detector.evaluation.stats import format_ci

    return format_ci(c, digits)


def _count(c: Mapping[str, Any] | None) -> str:
    """A mean count over seeds (one decimal when the seeds disagree)."""
    if not c or c.get("n", 0) == 0 or not math.isfinite(c.get("mean", float("nan"))):
        return "n/a"
    m = c["mean"]
    return f"{m:,.0f}" if float(m).is_integer() else f"{m:,.1f}"


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def _operator_text(op: Mapping[str, Any] | None) -> str:
    if not op:
        return "none"
    name = op.get("name", "?")
    if name == "late":
        return f"late (answers {op.get('delay_s', 0):g} s after each question)"
    if name == "noisy":
        return f"noisy (flips an answer with probability {op.get('flip_prob', 0):g})"
    return f"{name} (answers at once)"


def _teacher_section(kind: str, res: Mapping[str, Any], primary: bool) -> list[str]:
    S = res["summary"]
    n = S["n_seeds"]
    out = [f"## Teacher `{kind}`", ""]
    val = res["validation"]
    out += [
        "### Settings chosen on the validation seeds",
        "",
        f"Validation seeds {', '.join(map(str, val['seeds']))} (never a test seed). Each "
        "tau point's gain is its VUS-PR minus random feedback's front at the same number "
        "of answers (n/a outside that front); random feedback at p = "
        f"{res['per_seed'][0]['methods']['random'].get('p', 0):g} is answered "
        f"{val['budget']:.0f} times. "
        f"Chosen RLS variant: **{val['chosen']}** ({val['why']}).",
        "",
    ]
    rows = []
    for v, info in val["variants"].items():
        front = ", ".join(
            f"{p['scale']:g}x: {p['answered']:.0f} / {p['vus_pr']:.3f} / "
            f"{_fmt(p.get('gain_over_random'), 3)}"
            for p in info["front"]
        )
        rows.append([v, info["gain_over_random"], f"{info['scale']:g}", info["tau"], front])
    out += [
        markdown_table(
            [
                "variant",
                "gain over random at equal answers",
                "tau scale chosen",
                "tau",
                "sweep (scale: answers / VUS-PR / gain)",
            ],
            rows,
        ),
        "",
    ]
    rows = []
    for name, info in val.get("strategies", {}).items():
        for v, g in info["variants"].items():
            front = ", ".join(
                f"{p['scale']:g}: {p['answered']:.0f} / {p['vus_pr']:.3f} / "
                f"{_fmt(p.get('gain_over_random'), 3)}"
                for p in g["front"]
            )
            chosen = " (chosen)" if v == info["variant"] else ""
            rows.append([name, v + chosen, g["gain_over_random"], f"{g['tau']:g}", front])
    if rows:
        out += [
            "The other strategies on the validation seeds (setting: relative's ratio; "
            "the budget per scored step of variable, randomized_variable, split and "
            "margin; novelty's tau scale):",
            "",
            markdown_table(
                [
                    "strategy",
                    "variant",
                    "gain over random at equal answers",
                    "setting chosen",
                    "sweep (setting: answers / VUS-PR / gain)",
                ],
                rows,
            ),
            "",
        ]
    aug = res.get("augmentation")
    if aug:
        out += [
            f"Augmentation: **{aug['chosen']}** ({aug['why']}).",
            "",
        ]
        if aug.get("candidates"):
            rows = [
                [
                    a,
                    _ci(_mc(v["vus_pr"], UNIT)),
                    _ci(_mc(v.get("spearman_heldout", []))),
                    # fault steps only, and a Student perfect there, blind elsewhere
                    *(
                        _ci(_mc([r[k] for r in v.get("ranking", [])]))
                        for k in ("fault", "nominal_blind")
                    ),
                    v.get("spearman_augmented"),
                ]
                for a, v in aug["candidates"].items()
            ]
            head = ["augmentation", "static Student VUS-PR, validation"]
            head += ["Spearman with Teacher, validation windows", "same, fault windows"]
            head += [
                "reference: perfect on faults, blind on nominal",
                "Spearman, augmented held-out",
            ]
            out += [
                markdown_table(head, rows),
                "",
            ]
    cal = res["calibration"]
    out += [
        f"Tau reference and alarm thresholds come from the calibration missions "
        f"({', '.join(cal['missions'])}) only: uncertainty median "
        f"{cal['uncertainty']['median']:.3g}, max {cal['uncertainty']['max']:.3g}; "
        "alarm threshold = the 99.9 % quantile of each method's calibration scores.",
        "",
        f"### Results on {n} test seed{'s' if n != 1 else ''} (mean [95 % interval])",
        "",
        f"Scored steps per seed: {_count(S['n_scored'])}; anomaly ratio {_ci(S['anomaly_ratio'])}. "
        "VUS-PR is pooled over a seed's scored steps; the mission mean is the mean of "
        'per-mission VUS-PR. "On twins" is the same method run on the fault-free twins, '
        'scored against the same labels. "Observable" is VUS-PR against the observable '
        "label (an injected step where some channel deviates 3 nominal spreads from the "
        "twin, docs/recording-format.md), the injected steps no channel shows left out.",
        "",
    ]
    out += [
        headline_table(S),
        "",
        "### Claims (paired differences over seeds)",
        "",
    ]
    out += [claims_table(S), ""]
    eb = S["equal_budget"]
    out += [
        "### Equal budgets",
        "",
        f"Uncertainty feedback answered {_ci(eb['budget'], 0)} questions for VUS-PR "
        f"{_ci(eb['uncertainty'])}; random feedback's front at that many answers gives "
        f"{_ci(eb['random_at_budget'])}, and it needs {_ci(eb['random_answers_to_match'], 0)} "
        "answers to reach the same VUS-PR (n/a where its front never does)"
        + (
            f"; the oracle's front (questions at the fault onsets first, read from the "
            f"labels, the rest spread over nominal steps) gives {_ci(eb['oracle_at_budget'])} "
            "at that many answers: what placing questions at onsets alone buys, not a "
            "ceiling"
            if "oracle_at_budget" in eb
            else ""
        )
        + f". Asks on the twins per ask on the faulty stream: {_ci(S['twin_ask_ratio'])}.",
        "",
        "### Which questions beat random ones",
        "",
    ]
    out += strategies_section(S, res)
    out += [
        "### Where the questions land",
        "",
        "Question lift: the share of questions inside fault windows over the anomaly "
        f"ratio ({_ci(S['anomaly_ratio'])}); random questions have 1. Onsets covered: "
        f"fault windows with a question within {ONSET_WINDOW_S:g} s of their onset. "
        "Questions per hour in the fault windows and on the nominal stretches of the "
        "same stream.",
        "",
    ]
    out += [targeting_table(S, res), "", "### Alarms", ""]
    out += [
        "Detection delay after onset, false alarms per hour on the twins (alarm onsets) "
        "and the share of the twins' scored steps in alarm (an alarm that never ends is "
        "one onset per mission: the share says how long the alarms last), at each "
        "method's calibrated threshold.",
        "",
    ]
    rows = []
    for m in HEADLINE:
        r = S["methods"].get(m)
        if r is None or m == "constant":
            continue
        rows.append(
            [
                METHODS[m],
                _ci(r["detected"]),
                _ci(r["delay_s"], 1),
                _ci(r["false_alarms_per_h"], 1),
                _ci(r["alarm_share"], 3) if "alarm_share" in r else "",
            ]
        )
    out += [
        markdown_table(
            [
                "method",
                "fault windows detected",
                "delay (s)",
                "false alarms / h (twins)",
                "twin steps in alarm",
            ],
            rows,
        ),
        "",
        "### Per fault kind (mission-mean VUS-PR; twin beside it)",
        "",
    ]
    kinds = sorted({k for m in S["per_kind"].values() for k in m})
    shown = [
        m
        for m in ("teacher", "static", "uncertainty", "random", "naive_uncertainty")
        if m in S["per_kind"]
    ]
    rows = []
    for k in kinds:
        row = [k]
        for m in shown:
            e = S["per_kind"][m].get(k)
            if e is None:
                row.append("n/a")
            else:
                verdict = e["minus_twin"]["verdict"]
                row.append(f"{_ci(e['vus_pr'])} / {_ci(e['twin'])} ({verdict})")
        rows.append(row)
    out += [
        markdown_table(["fault kind", *[METHODS[m] for m in shown]], rows),
        "",
        "Each cell: faulty / twin (verdict of faulty - twin).",
        "",
        "### The three RLS variants on the same stream",
        "",
    ]
    rows = []
    for v in VARIANTS:
        key = "uncertainty" if res["variant"] == v else f"uncertainty_{v}"
        r = S["methods"].get(key)
        if r is None:
            continue
        rows.append(
            [
                v + (" (chosen)" if res["variant"] == v else ""),
                f"{r.get('tau', float('nan')):.4g}",
                _ci(r["vus_pr"]),
                _ci(r["twin_vus_pr"]),
                _count(r["answered"]),
                _count(r["twin_asked"]),
                _ci(r["asked_in_fault"]),
                _ci(r.get("question_lift"), 2),
            ]
        )
    out += [
        markdown_table(
            [
                "variant",
                "tau",
                "VUS-PR",
                "on twins",
                "answered",
                "asked on twins",
                "questions in faults",
                "question lift",
            ],
            rows,
        ),
        "",
    ]
    if res.get("ablation"):
        out += ["### Augmentation ablation (static Student)", ""]
        rows = []
        for a in res["ablation"]:
            rows.append(
                [
                    a["n_aug"],
                    _ci(_mc(a["vus_pr"], UNIT)),
                    _ci(_mc(a["mission_mean"], UNIT)),
                    _ci(_mc(a["spearman_heldout"])),
                    a.get("spearman_augmented"),
                ]
            )
        out += [
            markdown_table(
                [
                    "n_aug",
                    "VUS-PR",
                    "mission mean",
                    "Spearman with Teacher, held-out validation windows",
                    "Spearman, augmented held-out windows",
                ],
                rows,
            ),
            "",
            _ablation_reading(res["ablation"]),
            "",
        ]
    if res.get("shift"):
        out += shift_section(res["shift"])
    if res.get("explain"):
        out += explain_section(res["explain"])
    return out


#: The columns of the explanations table: (key in the summary, header).
EXPLAIN_COLUMNS = (
    ("occlusion", "Student, occlusion"),
    ("head", "Student, head contributions"),
    ("uncertainty", "Student, uncertainty"),
    ("zscore", "largest z"),
    ("random", "random"),
    ("teacher", "Teacher's attribution"),
    ("teacher_random", "random (all channels)"),
)


def explain_section(explain: Mapping[str, Any]) -> list[str]:
    """Which channels the explanations name in the test seeds' fault windows
    (:mod:`faultbed.detector.evaluation.explain`), per fault kind (markdown lines)."""
    S = explain["summary"]
    if not S:
        return []

    def table(suffix: str, lead: list[str]) -> str | None:
        """The figure ``<route><suffix>`` of every route present, a row per kind."""
        cols = [(k + suffix, h) for k, h in EXPLAIN_COLUMNS]
        cols = [(k, h) for k, h in cols if any(k in d for d in S.values())]
        if not cols:
            return None
        rows = [
            [kind, *([str(d["windows"])] if lead else []),
             *(_ci(d[k], 2) if k in d else "" for k, _ in cols)]
            for kind, d in S.items()
        ]  # fmt: skip
        return markdown_table(["fault kind", *lead, *(h for _, h in cols)], rows)

    out = [
        "### Which channels: explanations",
        "",
        f"At a probe every {explain['every_s']:g} s inside each fault window of the test "
        f"seeds, each attribution ranks the channels; a hit is a top-{explain['top']} "
        "channel the fault moved (the twin's truth; a duplicate channel counts as its "
        "sources). Share of probes that hit, mean over the seeds with its interval. The "
        "Student's routes rank its own channels, the Teacher's every channel of the "
        "recording, each beside a random ranking of as many channels (exact chance).",
        "",
        table("", ["windows"]),
        "",
    ]
    verdicts = explain_verdicts(S)
    if verdicts:
        out += [
            "Against the references an operator already has (the largest z, and a random "
            "ranking of as many channels), by hit rate: *beats* when the route's interval "
            "lies above both references' intervals, *above* when its mean is above both "
            "means but an interval overlaps, *does not beat* otherwise.",
            "",
            *(f"- {line}" for line in verdicts),
            "",
        ]
    auc = table("_auroc", [])
    if auc is not None:
        out += [
            "Attribution AUROC at the same probes: the chance that a channel the fault moved "
            "is ranked above one it did not (0.5 for a random ranking; a probe where every "
            "channel, or none, moved is left out).",
            "",
            auc,
            "",
        ]
    return out


#: The routes judged against the references, with the random reference each is drawn
#: against (the Student's routes rank its channels; the Teacher's every channel).
EXPLAIN_JUDGED = (
    ("occlusion", "random"),
    ("head", "random"),
    ("uncertainty", "random"),
    ("teacher", "teacher_random"),
)


def explain_verdicts(summary: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Per fault kind, whether each judged route beats both references by hit rate
    (the report's words: ``beats``, ``above``, ``does not beat``), as one line each."""
    names = dict(EXPLAIN_COLUMNS)

    def word(route: Mapping[str, Any], refs: list[Mapping[str, Any]]) -> str:
        m, lo = route.get("mean", math.nan), route.get("lo", math.nan)
        if not all(math.isfinite(r.get("mean", math.nan)) for r in refs) or not math.isfinite(m):
            return "n/a"
        if all(m > r["mean"] for r in refs):
            his = [r.get("hi", math.nan) for r in refs]
            if math.isfinite(lo) and all(math.isfinite(h) and lo > h for h in his):
                return "beats"
            return "above"
        return "does not beat"

    lines = []
    for kind, d in summary.items():
        parts = []
        for route, rnd in EXPLAIN_JUDGED:
            if route in d and "zscore" in d and rnd in d:
                parts.append(f"{names[route]} {word(d[route], [d['zscore'], d[rnd]])}")
        if parts:
            lines.append(f"{kind}: " + "; ".join(parts))
    return lines


#: What the figure columns of a nominal-shift table hold (the report's and the
#: leaderboard's of ``faultbed eval``), and their headers before the AUROC columns.
SHIFT_FIGURES = (
    "False alarms per hour on the twins at each detector's alarm threshold, their ratio "
    "to the reference's (ratio of the means; 'none' where the reference has none), the "
    "share of the twins' scored steps in alarm (an alarm that never ends is one onset "
    "per mission: the share says how long it lasts), and the AUROC of the fault-window "
    "steps against the same steps of the twin, per fault kind."
)
SHIFT_COLUMNS = ("false alarms / h (twins)", "x reference", "twin steps in alarm")
#: The detectors of a run's shift axis, in the report's order, with their names there.
SHIFT_DETECTORS = {
    "teacher": "Teacher",
    "static": "static Student",
    "uncertainty": "adaptive Student (uncertainty feedback)",
}


def shift_cells(
    d: Mapping[str, Any], kinds: Sequence[str], ci: Callable[..., str] = _ci
) -> list[str]:
    """One detector's figures under one condition (:func:`summarise_shift`'s entry):
    the cells under :data:`SHIFT_COLUMNS`, then its AUROC per fault kind of ``kinds``."""
    ratio = d.get("alarm_ratio", "")
    ratio = "none" if ratio is None else (f"{ratio:.2f}" if ratio != "" else "")
    share = ci(d["alarm_share"], 2) if "alarm_share" in d else ""  # older results: none
    return [
        ci(d["false_alarms_per_h"], 1),
        ratio,
        share,
        *(ci(d["auroc"].get(k), 2) for k in kinds),
    ]


def shift_section(shift: Mapping[str, Any]) -> list[str]:
    """The nominal-shift axis (:mod:`faultbed.detector.evaluation.shift`): per condition,
    the false alarms on the twins of the Teacher, the static Student and the adaptive
    Student (uncertainty feedback), and their AUROC against the twin per fault kind
    (markdown lines)."""
    S = shift["summary"]
    if not S:
        return []
    n = len(shift["seeds"])
    out = [
        "### Nominal shift",
        "",
        f"The missions {', '.join(shift['missions']) or '(all)'} of the test scenario and "
        f"their twins, at {n} seed(s) of their own, under nominal conditions outside the "
        f"training missions' ('reference': unshifted, the same routes). {SHIFT_FIGURES}",
        "",
    ]
    kinds = sorted({k for c in S.values() for d in c.values() for k in d["auroc"]})
    rows = []
    for cond, dets in S.items():
        fields = shift["conditions"].get(cond, {})
        what = ", ".join(f"{k} = {v}" for k, v in fields.items()) or "unshifted"
        for det, name in SHIFT_DETECTORS.items():
            d = dets.get(det)
            if d is None:
                continue
            rows.append(
                [
                    f"{cond} ({what})" if det == "teacher" else "",
                    name,
                    *shift_cells(d, kinds),
                ]
            )
    out += [
        markdown_table(
            ["condition", "detector", *SHIFT_COLUMNS, *(f"AUROC {k}" for k in kinds)], rows
        ),
        "",
    ]
    return out


def strategies_section(S: Mapping[str, Any], res: Mapping[str, Any]) -> list[str]:
    """Each strategy's VUS-PR against random's and the oracle's fronts at its own
    answers, and the two verdicts of the one chosen on validation."""
    val = res.get("validation", {})
    tau = res.get("taus", {}).get(res.get("variant"))
    info = {"uncertainty": {"variant": res.get("variant"), "setting": tau}}
    info |= val.get("strategies", {})
    eb = S["equal_budget"]
    per = {
        "uncertainty": {
            "budget": eb["budget"],
            "vus_pr": eb["uncertainty"],
            "random_at_budget": eb["random_at_budget"],
            "oracle_at_budget": eb.get("oracle_at_budget"),
        },
        **S.get("strategies", {}),
    }
    verdicts = {c["name"]: c for c in S["claims"]}
    claim_of = {"uncertainty": ("uncertainty-random", "question-lift")}
    rows = []
    for k, e in per.items():
        c_r, c_l = claim_of.get(k, (f"{k}-random", f"{k}-lift"))
        setting = info.get(k, {}).get("setting")
        rows.append(
            [
                METHODS[k] + (" (chosen)" if S.get("chosen_strategy") == k else ""),
                info.get(k, {}).get("variant", ""),
                "" if setting is None else f"{setting:g}",
                _count(e["budget"]),
                _ci(e["vus_pr"]),
                _ci(e["random_at_budget"]),
                _ci(e.get("oracle_at_budget")),
                f"{_ci(verdicts[c_r])} ({verdicts[c_r]['verdict']})" if c_r in verdicts else "",
                f"{_ci(S['methods'][k]['question_lift'], 2)} ({verdicts[c_l]['verdict']})"
                if c_l in verdicts
                else "",
            ]
        )
    chosen = S.get("chosen_strategy", "uncertainty")
    return [
        f"Validation chose **{METHODS[chosen]}** (greatest gain over random feedback's "
        "front at equal answers, docs/evaluation.md). Each strategy at its own validation "
        "choice, against random feedback's and the oracle's fronts at the same number "
        "of answers:",
        "",
        markdown_table(
            [
                "strategy",
                "variant",
                "setting",
                "answered",
                "VUS-PR",
                "random at these answers",
                "oracle at these answers",
                "minus random (verdict)",
                "question lift (verdict)",
            ],
            rows,
        ),
        "",
    ]


def targeting_table(S: Mapping[str, Any], res: Mapping[str, Any]) -> str:
    """Where each adaptive method's questions land (markdown)."""
    keys = ["uncertainty", *EXTRA_STRATEGIES, "random", "oracle"]
    keys += [f"uncertainty_{v}" for v in VARIANTS if v != res.get("variant")]
    rows = []
    for m in keys:
        r = S["methods"].get(m)
        if r is None or "question_lift" not in r:
            continue
        rows.append(
            [
                METHODS[m],
                _count(r["answered"]),
                _ci(r["asked_in_fault"]),
                _ci(r["question_lift"], 2),
                _ci(r["onset_coverage"], 2),
                _ci(r["first_question_delay_s"], 1),
                _ci(r["questions_per_h_fault"], 0),
                _ci(r["questions_per_h_nominal"], 0),
            ]
        )
    return markdown_table(
        [
            "method",
            "answered",
            "questions in faults",
            "question lift",
            "onsets covered",
            "first question after onset (s)",
            "questions / h in faults",
            "questions / h nominal",
        ],
        rows,
    )


def headline_table(S: Mapping[str, Any]) -> str:
    """The main table of a Teacher's summary: every method, mean [95 % interval]."""
    rows = []
    for m in HEADLINE:
        r = S["methods"].get(m)
        if r is None:
            continue
        adaptive = m not in ("constant", "teacher", "static")
        asks = (
            f"{_count(r['asked'])} / {_count(r['answered'])} / {_count(r['dropped'])}"
            if adaptive
            else "0"
        )
        rows.append(
            [
                METHODS[m],
                _ci(r["vus_pr"]),
                _ci(r["twin_vus_pr"]),
                _ci(r.get("vus_pr_observable", {})),
                _ci(r["mission_mean"]),
                asks,
                _count(r["twin_asked"]) if adaptive else "0",
                PAPER_VUS.get(m, ""),
            ]
        )
    header = ["method", "VUS-PR", "on twins", "observable", "mission mean"]
    header.append("asked / answered / dropped")
    return markdown_table([*header, "asked on twins", "paper"], rows)


def claims_table(S: Mapping[str, Any]) -> str:
    """The claims of a Teacher's summary with their paired intervals and verdicts."""
    rows = [[c["claim"], _ci(c), c["verdict"]] for c in S["claims"]]
    return markdown_table(["claim", "difference [95 % interval]", "verdict"], rows)


def _mc(values, bounds: tuple[float, float] = (-math.inf, math.inf)):
    from faultbed.detector.evaluation.stats import mean_ci

    return mean_ci([v if v is not None else float("nan") for v in values], bounds=bounds)


def _ablation_reading(rows: list[Mapping[str, Any]]) -> str:
    """One paragraph reading the ablation from its own numbers, across seeds."""
    from faultbed.detector.evaluation.stats import claim

    if len(rows) < 2:
        return ""
    first, last = rows[0], rows[-1]
    d = claim(last["vus_pr"], first["vus_pr"])
    steps = [claim(b["vus_pr"], a["vus_pr"]) for a, b in itertools.pairwise(rows)]
    resolved = [
        f"{a['n_aug']} -> {b['n_aug']} ({c['verdict']}, {_ci(c)})"
        for (a, b), c in zip(itertools.pairwise(rows), steps, strict=True)
        if c["verdict"] != "not resolved"
    ]
    rho = [
        float(np.nanmean([v for v in r["spearman_heldout"] if v is not None]))
        if any(v is not None for v in r["spearman_heldout"])
        else float("nan")
        for r in rows
    ]
    best = max(rho, key=lambda v: -1 if not math.isfinite(v) else v)
    text = (
        f"From n_aug = {first['n_aug']} to {last['n_aug']} the static Student's VUS-PR "
        f"changes by {_ci(d)} ({d['verdict']}). Step by step, the changes that the "
        "seeds resolve: " + ("; ".join(resolved) if resolved else "none") + ". "
        f"At every n_aug the Student's rank agreement with its Teacher on held-out, "
        f"unaugmented validation windows stays at or below {best:.2f} (Spearman), "
    )
    if math.isfinite(best) and best < 0.3:
        text += (
            "so the ablation's shape measures which directions the ridge head happens to "
            "pick from the augmented corpus, not how much of the Teacher's ranking it keeps: "
            "augmented copies teach the Student the injected spikes, cutoffs, drifts and "
            "noise, which are not the physical faults of the test set."
        )
    else:
        text += "which is how much of the Teacher's ranking the Student keeps."
    return text


def render_markdown(results: Mapping[str, Any]) -> str:
    """The report as markdown."""
    lines = [
        f"# faultbed run: {results['name']}",
        "",
        f"faultbed {results.get('version', '?')} (commit {results.get('commit', 'unknown')}), "
        f"{results.get('seconds', 0):.0f} s. Teacher(s): {', '.join(results['teachers'])}; "
        f"the first is the primary one. Operator: {_operator_text(results.get('operator'))}.",
        "",
        "## Protocol",
        "",
        "Training, calibration, validation and test missions come from disjoint seed "
        "ranges (their simulator seeds are checked disjoint). Only training missions "
        "reach a fit, only calibration missions reach tau and the alarm thresholds, only "
        "validation missions reach a selection. No window crosses a mission boundary; "
        "the first L - 1 steps of every mission are not scored, for any method. Every "
        "value is a mean over test seeds with its 95 % t interval, and every claim a "
        "paired difference: it holds when its interval lies above zero, fails when "
        "below, and is not resolved otherwise.",
        "",
    ]
    sp = results["splits"]["seeds"]
    lines += [
        markdown_table(
            ["split", "seeds", "missions"],
            [
                [k, f"{v[0]}..{v[-1]}" if v else "-", len(results["splits"]["simulator_seeds"][k])]
                for k, v in sp.items()
            ],
        ),
        "",
    ]
    for i, (kind, res) in enumerate(results["teachers"].items()):
        lines += _teacher_section(kind, res, i == 0)
    lines += ["## Figures", ""]
    lines += [f"![{f}]({f})" for f in FIGURES]
    return "\n".join(lines) + "\n"


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _mission_lines(ax, missions: list[dict], scale: float, label_top: bool = False) -> None:
    for i, ms in enumerate(missions):
        if i:
            ax.axvline(ms["start"] * scale, color="0.5", lw=0.8, ls=":")
        if label_top:
            mid = (ms["start"] + ms["end"]) / 2 * scale
            ax.text(
                mid,
                1.01,
                ms["faults"] or "nominal",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
            )


def _primary(results: Mapping[str, Any]) -> Mapping[str, Any]:
    return results["teachers"][results["primary"]]


def plot_cumulative(results: Mapping[str, Any]) -> bytes:
    """Cumulative VUS-PR over the replayed stream, mean over test seeds, per method:
    one panel per Teacher, in the run's order."""
    plt = _plt()
    kinds = list(results["teachers"])
    fig, axes = plt.subplots(
        len(kinds), 1, figsize=(9, 1.2 + 3.2 * len(kinds)), sharex=True, squeeze=False
    )
    every = results["eval_every"]
    for ax, kind in zip(axes[:, 0], kinds, strict=True):
        res = results["teachers"][kind]
        S = res["summary"]
        first = res["per_seed"][0]["stream"]
        for m in ("teacher", "static", "uncertainty", "random", "naive_uncertainty", "constant"):
            r = S["methods"].get(m)
            if r is None or "curve_mean" not in r:
                continue
            y = _nan(r["curve_mean"])
            x = np.minimum(np.arange(1, y.size + 1) * every, first["n_scored"])
            ax.plot(
                x / SAMPLES_PER_S / 60,
                y,
                color=COLORS.get(m, "k"),
                lw=1.2,
                label=METHODS[m],
                ls="--" if m == "constant" else "-",
            )
        ax.set_ylabel("cumulative VUS-PR")
        ax.set_ylim(0, 1)
        ax.set_title(
            f"Cumulative VUS-PR, mean over {S['n_seeds']} test seeds ({kind} Teacher)",
            fontsize=10,
        )
    axes[-1, 0].set_xlabel("scored steps of the replayed stream (minutes)")
    # one legend for every panel, below them: inside a panel it hides curves
    handles, labels = axes[0, 0].get_legend_handles_labels()
    axes[-1, 0].legend(
        handles, labels, fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.18)
    )
    out = _png(fig)
    plt.close(fig)
    return out


def _nan(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def plot_pareto(results: Mapping[str, Any]) -> bytes:
    """VUS-PR against answered interventions: the tau sweep and the p sweep, with
    95 % intervals over test seeds (symlog axis: 0 answers is the static Student); one
    panel per Teacher, in the run's order, on a shared VUS-PR axis."""
    plt = _plt()
    kinds = list(results["teachers"])
    fig, axes = plt.subplots(
        1, len(kinds), figsize=(1.5 + 6 * len(kinds), 4.5), sharey=True, squeeze=False
    )
    for ax, kind in zip(axes[0], kinds, strict=True):
        _pareto_panel(ax, results["teachers"][kind]["summary"])
        ax.set_title(f"{kind} Teacher", fontsize=10)
    axes[0, 0].set_ylabel("VUS-PR")
    fig.suptitle("VUS-PR against operator answers (mean, 95 % interval)")
    out = _png(fig)
    plt.close(fig)
    return out


def _pareto_panel(ax: Any, S: Mapping[str, Any]) -> None:
    """One Teacher's fronts (its run summary ``S``) into ``ax``."""
    names = {
        "uncertainty": "uncertainty feedback (tau sweep)",
        "relative": "relative uncertainty (validation's ratio)",
        "variable": "variable uncertainty (validation's budget)",
        "randomized_variable": "randomised variable uncertainty (validation's budget)",
        "split": "split strategy (validation's budget)",
        "margin": "score margin (validation's budget)",
        "novelty": "novelty (validation's tau scale)",
        "random": "random feedback (p sweep)",
        "oracle": "oracle: asks at fault onsets (reads labels)",
    }
    for key, color, what in (
        ("uncertainty", COLORS["uncertainty"], "tau"),
        ("random", COLORS["random"], "p"),
        ("oracle", COLORS["oracle"], "p"),
    ):
        if key not in S["fronts"]:
            continue
        pts = S["fronts"][key]
        x = np.array([p["answered"]["mean"] for p in pts])
        y = np.array([p["vus_pr"]["mean"] for p in pts])
        lo = np.array(
            [p["vus_pr"]["lo"] if p["vus_pr"]["lo"] is not None else np.nan for p in pts], float
        )
        hi = np.array(
            [p["vus_pr"]["hi"] if p["vus_pr"]["hi"] is not None else np.nan for p in pts], float
        )
        o = np.argsort(x)
        yerr = np.vstack([y - lo, hi - y])
        yerr = np.where(np.isfinite(yerr), yerr, 0)
        name = names[key]
        ax.errorbar(
            x[o],
            y[o],
            yerr=yerr[:, o],
            color=color,
            marker="o",
            ms=4,
            capsize=3,
            lw=1.2,
            ls="--" if key == "oracle" else "-",
            label=name,
        )
        for p, xx, yy in zip(pts, x, y, strict=True):
            if p["setting"] is not None and key in ("uncertainty", "random"):
                txt = f"{p['setting']:g}x" if what == "tau" else f"{100 * p['setting']:g}%"
                ax.annotate(
                    txt,
                    (xx, yy),
                    textcoords="offset points",
                    xytext=(4, -10 if key == "random" else 5),
                    fontsize=6,
                    color=color,
                )
    for key in EXTRA_STRATEGIES:  # one point each: their fronts are validation's
        r = S["methods"].get(key)
        if r is None:
            continue
        y, lo, hi = (r["vus_pr"].get(q) for q in ("mean", "lo", "hi"))
        err = [[y - lo], [hi - y]] if lo is not None and hi is not None else None
        ax.errorbar(
            [r["answered"]["mean"]],
            [y],
            yerr=err,
            color=COLORS[key],
            marker="s",
            ms=6,
            capsize=3,
            ls="none",
            label=names[key],
        )
    t = S["methods"]["teacher"]["vus_pr"]["mean"]
    c = S["methods"]["constant"]["vus_pr"]["mean"]
    ax.axhline(t, color=COLORS["teacher"], ls="--", lw=0.8, label="Teacher alone")
    ax.axhline(c, color="0.5", ls=":", lw=0.8, label="constant score")
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlim(left=-1)
    ax.set_xlabel("answered interventions per test seed (0 = static Student)")
    ax.legend(fontsize=7, loc="best")


def plot_windup(results: Mapping[str, Any]) -> bytes:
    """The covariance wind-up: median uncertainty on nominal scored steps, over tau,
    against the answers so far (median over test seeds), per RLS variant; one panel per
    Teacher. Above 1 the Student asks on nominal data."""
    from faultbed.detector.evaluation.protocol import WINDUP_EDGES

    plt = _plt()
    kinds = list(results["teachers"])
    fig, axes = plt.subplots(
        1, len(kinds), figsize=(1.5 + 5 * len(kinds), 4), sharey=True, squeeze=False
    )
    x = np.array(WINDUP_EDGES[:-1], float)
    styles = dict(zip(VARIANTS, ("-", "--", ":"), strict=False))
    for ax, kind in zip(axes[0], kinds, strict=True):
        res = results["teachers"][kind]
        for v in VARIANTS:
            key = "uncertainty" if res["variant"] == v else f"uncertainty_{v}"
            r = res["summary"]["methods"].get(key)
            if r is None or "windup" not in r:
                continue
            y = _nan(r["windup"]) / float(r["tau"])
            ok = np.isfinite(y) & (y > 0)
            name = v + (" (chosen)" if res["variant"] == v else "")
            ax.plot(x[ok] + 1, y[ok], marker="o", ms=3, ls=styles[v], color="tab:green", label=name)
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="tau")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("answers so far + 1")
        ax.set_title(f"{kind} Teacher", fontsize=10)
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("median nominal uncertainty / tau")
    fig.suptitle("Covariance wind-up: nominal uncertainty against answers (median over seeds)")
    out = _png(fig)
    plt.close(fig)
    return out


def plot_ablation(results: Mapping[str, Any]) -> bytes:
    """Static Student VUS-PR and its rank agreement with the Teacher, per n_aug."""
    plt = _plt()
    res = _primary(results)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    rows = res.get("ablation") or []
    if rows:
        n = [r["n_aug"] for r in rows]
        for key, color, name in (
            ("vus_pr", COLORS["static"], "static Student VUS-PR"),
            ("spearman_heldout", "tab:gray", "Spearman with Teacher (held-out)"),
        ):
            cis = [_mc(r[key], UNIT if key == "vus_pr" else (-1.0, 1.0)) for r in rows]
            y = np.array([c["mean"] for c in cis])
            lo = np.array([c["lo"] for c in cis], float)
            hi = np.array([c["hi"] for c in cis], float)
            err = np.where(np.isfinite(np.vstack([y - lo, hi - y])), np.vstack([y - lo, hi - y]), 0)
            ax.errorbar(n, y, yerr=err, marker="o", capsize=3, color=color, label=name)
        ax.axhline(
            res["summary"]["methods"]["teacher"]["vus_pr"]["mean"],
            color=COLORS["teacher"],
            ls="--",
            lw=0.8,
            label="Teacher VUS-PR",
        )
        ax.axhline(
            res["summary"]["methods"]["constant"]["vus_pr"]["mean"],
            color="0.5",
            ls=":",
            lw=0.8,
            label="constant score",
        )
    ax.set_xlabel("augmented copies per training recording (n_aug)")
    ax.set_ylabel("value")
    ax.set_title("Augmentation ablation (mean, 95 % interval over test seeds)")
    if rows:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no ablation in this run", ha="center", transform=ax.transAxes)
    out = _png(fig)
    plt.close(fig)
    return out


def plot_stream(results: Mapping[str, Any], stream: Mapping[str, np.ndarray]) -> bytes:
    """The first test seed: scores, uncertainty against tau on the faulty stream and
    on its twins, and where the operator was asked."""
    plt = _plt()
    res = _primary(results)
    label = np.asarray(stream["label"], dtype=float)
    n = label.shape[0]
    tmin = np.arange(n) / SAMPLES_PER_S / 60
    missions = res["per_seed"][0]["stream"]["missions"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for ax in axes:
        ax.fill_between(
            tmin,
            0,
            1,
            where=label > 0,
            color="tab:red",
            alpha=0.15,
            lw=0,
            transform=ax.get_xaxis_transform(),
        )
        _mission_lines(ax, missions, 1 / SAMPLES_PER_S / 60, label_top=ax is axes[0])
    ax = axes[0]
    ax.plot(tmin, stream["score"], color=COLORS["uncertainty"], lw=0.6, label="adaptive Student")
    ax.plot(
        tmin, stream["static"], color=COLORS["static"], lw=0.6, alpha=0.7, label="static Student"
    )
    ax.set_ylabel("Student score")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    tau = res["taus"][res["variant"]]
    for key, color, name in (
        ("uncertainty", "tab:gray", "faulty stream"),
        ("twin_uncertainty", "tab:cyan", "twins"),
    ):
        u = np.asarray(stream[key], dtype=float)
        ax.plot(tmin, np.where(u > 0, u, np.nan), color=color, lw=0.5, label=name, alpha=0.8)
    ax.axhline(tau, color="k", ls="--", lw=0.8, label=f"tau = {tau:.3g}")
    ax.set_yscale("log")
    ax.set_ylabel("uncertainty")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[2]
    ax.step(tmin, label, where="post", color="tab:red", lw=0.8, label="ground truth")
    for key, y, color, name in (
        ("asked", 0.6, "k", "questions"),
        ("twin_asked", 0.4, "tab:cyan", "questions on twins"),
    ):
        a = np.flatnonzero(np.asarray(stream[key], dtype=bool))
        ax.scatter(
            tmin[a], np.full(a.size, y), marker="|", s=60, color=color, label=f"{name} ({a.size:,})"
        )
    ax.set_ylim(-0.1, 1.1)
    ax.set_ylabel("label / questions")
    ax.set_xlabel("replayed stream (minutes)")
    ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"First test seed, {res['variant']} RLS (fault windows shaded)", pad=14)
    out = _png(fig)
    plt.close(fig)
    return out


def write_report(
    results: Mapping[str, Any],
    out_dir: str | Path,
    stream: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write ``results.json``, ``report.md`` and the figures into ``out_dir``.

    Parameters
    ----------
    results : mapping
        The experiment's results (JSON types only).
    out_dir : path
        Output directory (created).
    stream : mapping of arrays, optional
        Arrays for the stream plot (see :func:`plot_stream`); without them the stream
        plot is not drawn.

    Returns
    -------
    Path
        The path of ``report.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {"schema_version": SCHEMA_VERSION, **provenance(), **results}
    text = json.dumps(_clean(results), indent=1, allow_nan=False)
    write_text(out / "results.json", text)
    write_bytes(out / "cumulative.png", plot_cumulative(results))
    write_bytes(out / "pareto.png", plot_pareto(results))
    write_bytes(out / "windup.png", plot_windup(results))
    write_bytes(out / "ablation.png", plot_ablation(results))
    if stream is not None:
        write_bytes(out / "stream.png", plot_stream(results, stream))
    return write_text(out / "report.md", render_markdown(results))


def provenance() -> dict[str, Any]:
    """The faultbed version, from a git checkout its commit ("unknown" else), and the
    numerical kernels of this process (:func:`faultbed.kernels.kernel_identity`), so
    that two results from two machines can be told apart."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("faultbed")
    except PackageNotFoundError:
        ver = "unknown"
    commit = "unknown"
    try:
        r = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if r.returncode == 0 and r.stdout.strip():
            commit = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    from faultbed.kernels import kernel_identity

    return {"version": ver, "commit": commit, "kernels": kernel_identity()}


def _clean(obj: Any) -> Any:
    """JSON types only; NaN and infinities become null (strict JSON has no NaN)."""
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_clean(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
