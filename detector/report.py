"""Write a run's ``results.json``, ``report.md`` and PNG figures.

The input is the results dictionary built by :mod:`detector.experiment` (plain JSON
types) and, for the stream plot, the replayed stream's arrays. Figures follow the
paper: cumulative VUS-PR over the replayed stream with a vertical line at each
mission change (its Figure 4), the Pareto front of final VUS-PR against operator
interventions over tau (Figure 5), the augmentation ablation (Figure 3), and a
stream plot of score, uncertainty, queries and ground truth. Every file is written
through a temporary file and a rename, so a reader never sees half a report.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from detector.cache import atomic_write_bytes, atomic_write_text

# Method keys in display order, with their labels and the paper's figures (real robot).
METHODS: dict[str, str] = {
    "teacher": "Teacher alone",
    "static": "Static Student",
    "uncertainty": "Adaptive Student, uncertainty feedback",
    "random": "Adaptive Student, random feedback",
    "naive_rls": "Naive RLS on raw channels",
}
PAPER_VUS: dict[str, str] = {
    "teacher": "0.26",
    "static": "0.35",
    "uncertainty": "0.75",
    "random": "0.52",
    "naive_rls": "0.41",
}
PAPER_INTERVENTIONS: dict[str, str] = {"random": "~12,000", "uncertainty": "1,224-1,833*"}
COLORS: dict[str, str] = {
    "teacher": "tab:purple",
    "static": "tab:blue",
    "uncertainty": "tab:green",
    "random": "tab:orange",
    "naive_rls": "tab:red",
}
FIGURES = ("cumulative.png", "pareto.png", "ablation.png", "stream.png")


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


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def methods_rows(res: Mapping[str, Any]) -> list[list[Any]]:
    """Rows of the main table for one Teacher's results (used by the CLI summary too)."""
    const = res["constant"]["final"]
    rows = []
    for key, label in METHODS.items():
        m = res["methods"].get(key)
        if m is None:
            continue
        rows.append(
            [
                label,
                m["final"],
                m["twin"],
                m["separation"],
                const,
                m["interventions"],
                PAPER_VUS[key],
            ]
        )
    return rows


METHODS_HEADER = [
    "method",
    "VUS-PR",
    "VUS-PR on twins",
    "separation",
    "constant score",
    "interventions",
    "paper VUS-PR",
]


def claims(res: Mapping[str, Any]) -> list[tuple[str, bool | None, str]]:
    """The issue's expected ordering, checked on one Teacher's results.

    Returns (claim, holds, numbers) triples; ``holds`` is None when a method is missing.
    """
    m = res["methods"]
    out: list[tuple[str, bool | None, str]] = []

    def v(k: str) -> float:
        return float(m[k]["final"]) if k in m and m[k]["final"] is not None else float("nan")

    if not all(k in m for k in ("uncertainty", "static", "teacher", "random")):
        return [("adaptive Student beats the baselines", None, "a method is missing")]
    u, s, t, r = v("uncertainty"), v("static"), v("teacher"), v("random")
    nu, nr = m["uncertainty"]["interventions"], m["random"]["interventions"]
    out.append(("adaptive (uncertainty) > static Student", u > s, f"{_fmt(u)} vs {_fmt(s)}"))
    out.append(("adaptive (uncertainty) > Teacher alone", u > t, f"{_fmt(u)} vs {_fmt(t)}"))
    out.append(
        (
            "adaptive (uncertainty) >= random feedback",
            u >= r,
            f"{_fmt(u)} vs {_fmt(r)}",
        )
    )
    out.append(
        (
            "with at most a fifth of random's interventions",
            nu * 5 <= nr,
            f"{nu:,} vs {nr:,} (a fifth: {nr / 5:,.0f})",
        )
    )
    return out


def _operator_text(op: Mapping[str, Any] | None) -> str:
    if not op:
        return ""
    if op.get("name") == "late":
        return (
            f"; a late operator (answers after {op.get('delay_s', 0):g} s, one question at a time)"
        )
    if op.get("name") == "noisy":
        return f"; a noisy operator (answers flipped with probability {op.get('flip_prob'):g})"
    return "; an exact, immediate operator"


def render_markdown(results: Mapping[str, Any]) -> str:
    """The report's Markdown text (tables only; figures are referenced by file name)."""
    st = results["stream"]
    lines = [f"# faultbed run: {results.get('name', '')}", ""]
    lines.append(
        f"Replayed stream: {st['n_steps']:,} steps ({st['n_steps'] / 50 / 60:.1f} min at 50 Hz), "
        f"{len(st['missions'])} missions one after another, anomaly ratio "
        f"{_fmt(st['anomaly_ratio'])}, VUS-PR window {st['vus_window']}, cumulative "
        f"VUS-PR every {results['eval_every']} steps. Seed {results.get('seed', 0)}."
    )
    lines.append("")
    lines.append(
        markdown_table(
            ["#", "mission", "faults", "steps", "anomaly ratio"],
            [
                [i + 1, ms["name"], ms["faults"] or "none", ms["end"] - ms["start"], ms["ratio"]]
                for i, ms in enumerate(st["missions"])
            ],
        )
    )
    lines += [
        "",
        "How to read the columns. **VUS-PR** is the method's score on the replayed fault "
        "missions against their labels (TSB-AD 1.5's VUS-PR). **VUS-PR on twins** is the "
        "same method run the same way on the fault-free twins (same scenarios and seeds, "
        "faults removed; the operator answers from the twins' own ground truth, which is "
        "nominal everywhere), scored against the faulty missions' labels: what the "
        "method's output earns on those labels when there is nothing to detect. "
        "**separation** is the mean score on the faulty stream's fault samples minus the "
        "mean score on the twin at the same samples, in units of the standard deviation "
        "of both streams' scores (0: the fault changed nothing in the score). **constant "
        "score** is the VUS-PR of a constant output, about the anomaly ratio. A method is "
        "detecting faults only where its VUS-PR stands clearly above both.",
        "",
    ]
    for kind, res in results["teachers"].items():
        primary = " (primary)" if kind == results.get("primary") else ""
        lines += [f"## Teacher: {kind}{primary}", ""]
        lines.append(markdown_table(METHODS_HEADER, methods_rows(res)))
        rule = res.get("tau_rule")
        budget = res.get("budget")
        lines += [
            "",
            f"Uncertainty feedback with tau = {res['tau']:.4g}"
            + (f" ({rule})" if rule else "")
            + (f", operator budget {budget:,} answers" if budget else "")
            + _operator_text(res.get("operator"))
            + f"; random feedback with p = {res['random_p']:g} per step; the naive RLS "
            "learns from the same answers as random feedback. Paper figures are from a "
            "real robot and a different, longer stream: compare them in kind.",
            "",
        ]
        pm = res.get("per_mission")
        if pm:
            names = [ms["name"] for ms in st["missions"]]
            header = ["method", *names]
            rows = [[METHODS.get(k, k), *vals] for k, vals in pm.items()]
            lines += ["Per-mission VUS-PR (each mission's segment of the replay):", ""]
            lines += [markdown_table(header, rows), ""]
        cl = claims(res)
        lines += ["What the issue expects, checked on these numbers:", ""]
        for text, holds, nums in cl:
            mark = "holds" if holds else ("n/a" if holds is None else "does NOT hold")
            lines.append(f"- {text}: **{mark}** ({nums})")
        lines.append("")
        sweep = res.get("tau_sweep") or []
        if sweep:
            lines += ["Tau sweep (Pareto front of final VUS-PR against interventions):", ""]
            lines.append(
                markdown_table(
                    ["tau", "tau scale", "VUS-PR", "interventions", "on the Pareto front"],
                    [
                        [
                            f"{p['tau']:.4g}",
                            p.get("scale"),
                            p["vus_pr"],
                            p["interventions"],
                            p["pareto"],
                        ]
                        for p in sweep
                    ],
                )
            )
            lines.append("")
        abl = res.get("ablation") or []
        if abl:
            lines += ["Augmentation ablation (static Student distilled with n_aug copies):", ""]
            lines.append(
                markdown_table(
                    ["n_aug", "Student VUS-PR", "Teacher VUS-PR", "Student - Teacher"],
                    [
                        [a["n_aug"], a["student"], a["teacher"], a["student"] - a["teacher"]]
                        for a in abl
                    ],
                )
            )
            lines.append("")
    if results.get("notes"):
        lines += ["## Notes", ""] + [f"- {n}" for n in results["notes"]] + [""]
    if results.get("timings"):
        lines += ["## Stage times", ""]
        lines.append(
            markdown_table(
                ["stage", "seconds", "from cache"],
                [[k, v["seconds"], v["cached"]] for k, v in results["timings"].items()],
            )
        )
        lines.append("")
    lines += ["## Figures", ""]
    for f in FIGURES:
        lines.append(f"![{f}]({f})")
    lines.append("")
    return "\n".join(lines)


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


def plot_cumulative(results: Mapping[str, Any]) -> bytes:
    """Figure 4: cumulative VUS-PR every ``eval_every`` steps, twins dashed."""
    plt = _plt()
    kind = results["primary"]
    res = results["teachers"][kind]
    steps = np.asarray(results["curve_steps"], dtype=float)
    scale = 1 / 50 / 60  # steps -> minutes
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for key, label in METHODS.items():
        m = res["methods"].get(key)
        if m is None:
            continue
        c = COLORS[key]
        ax.plot(steps * scale, _nan(m["curve"]), color=c, lw=1.6, label=label)
        ax.plot(steps * scale, _nan(m["twin_curve"]), color=c, lw=0.9, ls="--", alpha=0.7)
    ax.plot(
        steps * scale,
        _nan(res["constant"]["curve"]),
        color="0.3",
        lw=1,
        ls="-.",
        label="constant score",
    )
    ax.plot([], [], color="0.4", ls="--", lw=0.9, label="same method on the twins")
    _mission_lines(ax, results["stream"]["missions"], scale, label_top=True)
    ax.set_xlabel("replayed stream (minutes)")
    ax.set_ylabel("cumulative VUS-PR")
    ax.set_ylim(0, 1)
    ax.set_title(f"Cumulative VUS-PR over the replayed missions (Teacher: {kind})", pad=14)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4)
    ax.grid(alpha=0.3)
    out = _png(fig)
    plt.close(fig)
    return out


def _nan(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def plot_pareto(results: Mapping[str, Any]) -> bytes:
    """Figure 5: final VUS-PR against interventions over the tau sweep."""
    plt = _plt()
    kind = results["primary"]
    res = results["teachers"][kind]
    sweep = res.get("tau_sweep") or []
    fig, ax = plt.subplots(figsize=(6, 4.2))
    if sweep:
        x = np.array([max(p["interventions"], 1) for p in sweep], dtype=float)
        y = _nan([p["vus_pr"] for p in sweep])
        ax.scatter(x, y, color="tab:green", zorder=3, label="uncertainty feedback (tau)")
        for p, xi, yi in zip(sweep, x, y, strict=True):
            ax.annotate(
                f"{p['tau']:.3g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7
            )
        front = sorted((p for p in sweep if p["pareto"]), key=lambda p: p["interventions"])
        if front:
            ax.plot(
                [max(p["interventions"], 1) for p in front],
                [p["vus_pr"] for p in front],
                color="tab:green",
                lw=1,
                label="Pareto front",
            )
    rnd = res["methods"].get("random")
    if rnd:
        ax.scatter(
            [max(rnd["interventions"], 1)],
            [rnd["final"]],
            marker="s",
            color=COLORS["random"],
            label="random feedback",
        )
    st = res["methods"].get("static")
    if st and st["final"] is not None:
        ax.axhline(st["final"], color=COLORS["static"], ls="--", lw=1, label="static Student")
    ax.axhline(res["constant"]["final"], color="0.3", ls="-.", lw=1, label="constant score")
    ax.set_xscale("log")
    ax.set_xlabel("operator interventions")
    ax.set_ylabel("final VUS-PR")
    ax.set_ylim(0, 1)
    ax.set_title(f"Pareto front over tau (Teacher: {kind})")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    out = _png(fig)
    plt.close(fig)
    return out


def plot_ablation(results: Mapping[str, Any]) -> bytes:
    """Figure 3: static Student VUS-PR against n_aug, each Teacher's VUS-PR beside it."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    colors = ["tab:blue", "tab:brown", "tab:cyan"]
    for (kind, res), c in zip(results["teachers"].items(), colors, strict=False):
        abl = res.get("ablation") or []
        if not abl:
            continue
        n = [a["n_aug"] for a in abl]
        ax.plot(
            n,
            _nan([a["student"] for a in abl]),
            marker="o",
            color=c,
            label=f"Student ({kind} Teacher)",
        )
        ax.axhline(abl[0]["teacher"], color=c, ls="--", lw=1, label=f"Teacher {kind}")
    first = next(iter(results["teachers"].values()))
    ax.axhline(first["constant"]["final"], color="0.3", ls="-.", lw=1, label="constant score")
    ax.set_xlabel("n_aug (augmented copies per training mission)")
    ax.set_ylabel("VUS-PR on the replayed missions")
    ax.set_ylim(0, 1)
    ax.set_title("Augmentation ablation")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    out = _png(fig)
    plt.close(fig)
    return out


def plot_stream(results: Mapping[str, Any], stream: Mapping[str, np.ndarray]) -> bytes:
    """Score, uncertainty, queries and ground truth of the adaptive Student over the stream.

    ``stream`` holds equal-length arrays: ``label``, ``score`` (adaptive, uncertainty
    feedback), ``static_score``, ``uncertainty``, ``asked`` (bool) and optionally
    ``teacher_score``.
    """
    plt = _plt()
    label = np.asarray(stream["label"], dtype=float)
    n = label.shape[0]
    tmin = np.arange(n) / 50 / 60
    fig, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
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
        _mission_lines(ax, results["stream"]["missions"], 1 / 50 / 60)
    ax = axes[0]
    ax.plot(tmin, stream["score"], color=COLORS["uncertainty"], lw=0.6, label="adaptive")
    if "static_score" in stream:
        ax.plot(
            tmin, stream["static_score"], color=COLORS["static"], lw=0.6, alpha=0.7, label="static"
        )
    ax.set_ylabel("Student score")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    u = np.asarray(stream["uncertainty"], dtype=float)
    u = np.where(u > 0, u, np.nan)  # the warm-up has no uncertainty
    ax.plot(tmin, u, color="tab:gray", lw=0.6)
    tau = results["teachers"][results["primary"]]["tau"]
    ax.axhline(tau, color="k", ls="--", lw=0.8, label=f"tau = {tau:.3g}")
    ax.set_yscale("log")
    ax.set_ylabel("uncertainty")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[2]
    asked = np.flatnonzero(np.asarray(stream["asked"], dtype=bool))
    ax.step(tmin, label, where="post", color="tab:red", lw=0.8, label="ground truth")
    ax.scatter(
        tmin[asked],
        np.full(asked.size, 0.5),
        marker="|",
        s=60,
        color="k",
        label=f"operator queries ({asked.size:,})",
    )
    ax.set_ylim(-0.1, 1.1)
    ax.set_ylabel("label / queries")
    ax.set_xlabel("replayed stream (minutes)")
    ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title("Adaptive Student on the replayed stream (fault windows shaded)")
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
    text = json.dumps(_clean(results), indent=1, allow_nan=False)
    atomic_write_text(out / "results.json", text)
    atomic_write_bytes(out / "cumulative.png", plot_cumulative(results))
    atomic_write_bytes(out / "pareto.png", plot_pareto(results))
    atomic_write_bytes(out / "ablation.png", plot_ablation(results))
    if stream is not None:
        atomic_write_bytes(out / "stream.png", plot_stream(results, stream))
    return atomic_write_text(out / "report.md", render_markdown(results))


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
