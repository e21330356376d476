"""The summary and the report writer: intervals, verdicts, tables and figures, on
per-seed results built by the real metric code from synthetic scores."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faultbed.detector.evaluation.protocol import method_metrics
from faultbed.detector.evaluation.report import FIGURES, render_markdown, write_report
from faultbed.detector.evaluation.streams import MissionSpan, SeedStream
from faultbed.detector.evaluation.summary import summarise
from faultbed.detector.evaluation.vus import vus_pr

PNG = b"\x89PNG\r\n\x1a\n"
N = 4000


def _stream() -> SeedStream:
    label = np.zeros(N, dtype=np.int8)
    label[800:1200] = 1
    label[2600:3000] = 1
    missions = [
        MissionSpan("power_drain-a", 0, 2000, "power_drain"),
        MissionSpan("overload-a", 2000, 4000, "overload"),
    ]
    return SeedStream([np.zeros((2000, 1))] * 2, [np.zeros((2000, 1))] * 2, label, missions, 20)


def _seed(seed: int, good: bool) -> dict:
    """One seed's results: method m scores noise + strength * label."""
    rng = np.random.default_rng(seed)
    st = _stream()
    scored = st.scored(10)
    strength = {"constant": 0.0, "teacher": 0.3, "static": 0.5, "uncertainty": 3.0}
    strength |= {"random": 1.0, "naive_uncertainty": 0.2, "naive_random": 0.2}
    strength |= {"uncertainty_paper": 1.0, "uncertainty_directional": 1.5}
    if not good:
        strength["uncertainty"] = 0.0
    M = {}
    for k, s in strength.items():
        noise = np.zeros(N) if k == "constant" else rng.standard_normal(N)
        asked = np.zeros(N, dtype=bool)
        if k.startswith(("uncertainty", "random", "naive")):
            asked[rng.choice(np.flatnonzero(scored), 40, replace=False)] = True
        answer = np.where(asked, 1.0, np.nan)
        M[k] = method_metrics(
            st,
            scored,
            noise + s * st.label,
            noise,
            asked=asked,
            answer=answer,
            twin_asked=asked & (rng.random(N) < 0.2),
            threshold=1.5,
            every=500,
        )
        if k.startswith("uncertainty"):
            M[k]["variant"] = {"uncertainty": "bounded"}.get(k, k.split("_")[-1])
            M[k]["tau"] = 0.01
    M["random"]["p"] = 0.01
    static = M["static"]["vus_pr"]
    fronts = {
        "uncertainty": [
            (0, static, None),
            (20, static + 0.1, 2.0),
            (40, M["uncertainty"]["vus_pr"], 1.0),
        ],
        "random": [(0, static, None), (40, M["random"]["vus_pr"], 0.01), (80, 0.9, 0.02)],
    }
    return {"stream": st.summary(scored), "methods": M, "fronts": fronts}


def _results(good: bool = True, n_seeds: int = 4) -> dict:
    per_seed = [_seed(s, good) for s in range(n_seeds)]
    res = {
        "per_seed": per_seed,
        "variant": "bounded",
        "taus": {"paper": 0.01, "bounded": 0.01, "directional": 0.01},
        "calibration": {
            "missions": ["calib-00"],
            "uncertainty": {"median": 0.001, "max": 0.002},
            "thresholds": {},
        },
        "validation": {
            "seeds": [3000000],
            "budget": 40.0,
            "chosen": "bounded",
            "why": "best validation VUS-PR within 40 answers",
            "variants": {
                v: {
                    "gain_over_random": 0.01,
                    "scale": 1.0,
                    "tau": 0.01,
                    "front": [{"scale": 1.0, "answered": 40.0, "vus_pr": 0.5}],
                }
                for v in ("paper", "bounded", "directional")
            },
        },
        "ablation": [
            {
                "n_aug": a,
                "vus_pr": [0.4 + 0.01 * a + 0.01 * s for s in range(n_seeds)],
                "mission_mean": [0.4] * n_seeds,
                "spearman_heldout": [0.5] * n_seeds,
                "spearman_augmented": 0.7,
            }
            for a in (0, 2, 6)
        ],
    }
    res["summary"] = summarise(res)
    return {
        "name": "synthetic",
        "seed": 0,
        "primary": "pca",
        "eval_every": 500,
        "operator": {"name": "late", "delay_s": 2.0},
        "splits": {
            "seeds": {"train": [1], "calibration": [2], "validation": [3], "test": [4, 5]},
            "simulator_seeds": {
                "train": [1],
                "calibration": [2],
                "validation": [3],
                "test": [4, 5],
            },
        },
        "teachers": {"pca": res},
        "timings": {},
        "seconds": 1.0,
    }


def test_summary_means_and_intervals_follow_the_seeds():
    r = _results()
    S = r["teachers"]["pca"]["summary"]
    seeds = r["teachers"]["pca"]["per_seed"]
    v = [s["methods"]["uncertainty"]["vus_pr"] for s in seeds]
    assert S["methods"]["uncertainty"]["vus_pr"]["mean"] == pytest.approx(np.mean(v))
    assert S["n_seeds"] == 4
    kinds = S["per_kind"]["uncertainty"]
    assert set(kinds) == {"power_drain", "overload"}
    # a per-kind value is the mean over seeds of that mission's VUS-PR
    pm = [s["methods"]["uncertainty"]["per_mission"][0] for s in seeds]
    assert kinds["power_drain"]["vus_pr"]["mean"] == pytest.approx(np.mean(pm))
    # equal budget: random's front at uncertainty's 40 answers is its 40-answer point
    rnd = [s["methods"]["random"]["vus_pr"] for s in seeds]
    assert S["equal_budget"]["random_at_budget"]["mean"] == pytest.approx(np.mean(rnd))
    # the constant score's VUS-PR is about the anomaly ratio
    c = S["methods"]["constant"]["vus_pr"]["mean"]
    assert c == pytest.approx(vus_pr(_stream().label, np.zeros(N), 20), abs=0.05)


def test_verdicts_follow_the_data():
    good = {c["name"]: c["verdict"] for c in _results(True)["teachers"]["pca"]["summary"]["claims"]}
    bad = {c["name"]: c["verdict"] for c in _results(False)["teachers"]["pca"]["summary"]["claims"]}
    assert good["adaptive-static"] == "holds" and good["adaptive-teacher"] == "holds"
    assert bad["adaptive-static"] == "fails" and bad["adaptive-teacher"] == "fails"
    assert good["uncertainty-twin"] == "holds" and bad["uncertainty-twin"] == "not resolved"
    one = {
        c["name"]: c["verdict"] for c in _results(True, 1)["teachers"]["pca"]["summary"]["claims"]
    }
    assert set(one.values()) == {"not resolved"}  # one seed decides nothing


@pytest.mark.exact
def test_write_report_writes_every_file(tmp_path):
    r = _results()
    seed0 = r["teachers"]["pca"]["per_seed"][0]
    n = seed0["stream"]["n_steps"]
    arrays = {
        "label": _stream().label,
        "scored": np.ones(n, bool),
        "teacher": np.zeros(n),
        "static": np.zeros(n),
        "score": np.zeros(n),
        "uncertainty": np.full(n, 0.001),
        "asked": np.zeros(n, bool),
        "twin_uncertainty": np.full(n, 0.001),
        "twin_asked": np.zeros(n, bool),
    }
    path = write_report(r, tmp_path, arrays)
    for f in FIGURES:
        assert (tmp_path / f).read_bytes().startswith(PNG), f
    text = path.read_text()
    for needle in (
        "verdict",
        "Constant score",
        "on twins",
        "Per fault kind",
        "Equal budgets",
        "Chosen RLS variant: **bounded**",
        "power_drain",
        "Augmentation ablation",
    ):
        assert needle in text, needle
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["schema_version"] >= 2 and "commit" in saved and "version" in saved
    assert "NaN" not in (tmp_path / "results.json").read_text()  # strict JSON


def test_report_without_stream_arrays_skips_only_the_stream_plot(tmp_path):
    write_report(_results(), tmp_path, None)
    assert not (tmp_path / "stream.png").exists()
    assert (tmp_path / "pareto.png").is_file()
    assert "not resolved" in render_markdown(_results(True, 1))


def test_augmentation_table_shows_fault_window_ranking():
    r = _results()
    rank = {"all": 0.3, "fault": 0.62, "nominal": 0.05, "top_auroc": 0.9, "nominal_blind": 0.6}
    r["teachers"]["pca"]["augmentation"] = {
        "chosen": "both",
        "why": "best mean static-Student VUS-PR on the validation seeds",
        "candidates": {
            "both": {"vus_pr": [0.5], "spearman_heldout": [0.3], "ranking": [rank]},
            # an entry cached before the ranking split existed still renders
            "statistical": {
                "vus_pr": [0.4],
                "spearman_heldout": [0.04],
                "spearman_augmented": 0.27,
            },
        },
    }
    text = render_markdown(r)
    assert "same, fault windows" in text
    row = next(line for line in text.splitlines() if line.startswith("| both |"))
    assert "0.620" in row and "0.600" in row
    row = next(line for line in text.splitlines() if line.startswith("| statistical |"))
    assert row.count("n/a") == 2


@pytest.mark.exact
def test_figures_have_one_panel_per_teacher(tmp_path):
    """With two Teachers the fronts are side by side and the cumulative curves one
    above the other: the figures grow by a panel's width and height."""
    import struct

    def size(path):
        return struct.unpack(">II", path.read_bytes()[16:24])  # the PNG header's IHDR

    one = _results()
    two = {
        **one,
        "teachers": {"pca": one["teachers"]["pca"], "residual": _results(False)["teachers"]["pca"]},
    }
    write_report(one, tmp_path / "one", None)
    write_report(two, tmp_path / "two", None)
    (w1, h1), (w2, h2) = size(tmp_path / "one/pareto.png"), size(tmp_path / "two/pareto.png")
    assert w2 > 1.5 * w1 and abs(h2 - h1) < 0.1 * h1
    (w1, h1), (w2, h2) = (size(tmp_path / f"{n}/cumulative.png") for n in ("one", "two"))
    assert h2 > 1.4 * h1 and abs(w2 - w1) < 0.1 * w1
    assert "Teacher `residual`" in (tmp_path / "two/report.md").read_text()


def test_the_shift_table_shows_how_long_the_twins_stay_in_alarm():
    """An alarm that never ends is one onset per mission: the share column tells it
    from a detector that the shift leaves alone."""
    from faultbed.detector.evaluation.report import shift_section
    from faultbed.detector.evaluation.shift import summarise_shift

    def det(fa, share):
        return {"false_alarms_per_h": fa, "alarm_share": share, "auroc": {"overload": 0.9}}

    rows = [
        {"reference": {"teacher": det(10.0, 0.01)}, "hot": {"teacher": det(5.0, 1.0)}}
        for _ in range(3)
    ]
    shift = {
        "summary": summarise_shift(rows),
        "seeds": [1, 2, 3],
        "missions": ["overload-a"],
        "conditions": {"reference": {}, "hot": {"ambient_temp_c": 35.0}},
    }
    text = "\n".join(shift_section(shift))
    assert "twin steps in alarm" in text
    hot = next(line for line in text.splitlines() if line.startswith("| hot"))
    cells = [c.strip() for c in hot.strip("|").split("|")]
    assert cells[:5] == [
        "hot (ambient_temp_c = 35.0)",
        "Teacher",
        "5.0 [5.0, 5.0]",
        "0.50",
        "1.00 [1.00, 1.00]",
    ]


def test_the_explanations_say_per_kind_whether_each_route_beats_both_references():
    from faultbed.detector.evaluation.report import explain_section, explain_verdicts

    def ci(mean, lo, hi):
        return {"mean": mean, "lo": lo, "hi": hi, "sd": 0.1, "n": 5}

    summary = {
        "power_drain": {
            "occlusion": ci(0.9, 0.85, 0.95), "head": ci(0.5, 0.3, 0.7),
            "zscore": ci(0.6, 0.5, 0.7), "random": ci(0.2, 0.2, 0.2),
            "teacher": ci(0.65, 0.4, 0.9), "teacher_random": ci(0.1, 0.1, 0.1),
            "head_auroc": ci(0.7, 0.6, 0.8), "windows": 10,
        },
    }  # fmt: skip
    (line,) = explain_verdicts(summary)
    assert line == (
        "power_drain: Student, occlusion beats; Student, head contributions does not beat; "
        "Teacher's attribution above"
    )
    text = "\n".join(explain_section({"summary": summary, "every_s": 2, "top": 3}))
    assert "- " + line in text
    assert "Attribution AUROC at the same probes" in text and "0.70 [0.60, 0.80]" in text
