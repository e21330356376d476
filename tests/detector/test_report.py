"""The report writer: results.json, report.md tables and the four PNG figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from detector.experiment import MethodRun, MissionSpan, evaluate_methods, pareto_flags
from detector.report import FIGURES, claims, render_markdown, write_report

PNG = b"\x89PNG\r\n\x1a\n"


def synthetic_results(good: bool = True) -> tuple[dict, dict]:
    """Results built by the real evaluation on a synthetic 4,000-step stream."""
    rng = np.random.default_rng(0)
    n = 4000
    label = np.zeros(n, dtype=np.int8)
    label[800:1200] = 1
    label[2600:3000] = 1
    missions = [
        MissionSpan("power_drain-a", 0, 2000, "power_drain"),
        MissionSpan("overload-a", 2000, 4000, "overload"),
    ]
    strength = {"teacher": 0.3, "static": 0.5, "uncertainty": 4.0, "random": 1.0, "naive_rls": 0.2}
    if not good:
        strength["uncertainty"] = 0.1
    faulty, twin = {}, {}
    for k, s in strength.items():
        noise = rng.standard_normal(n)
        asked = np.zeros(n, dtype=bool)
        if k == "random":
            asked[rng.random(n) < 0.05] = True
        if k == "uncertainty":
            asked[[810, 2610, 2620]] = True
        faulty[k] = MethodRun(noise + s * label, rng.random(n), asked)
        twin[k] = MethodRun(noise, rng.random(n), np.zeros(n, dtype=bool))
    ev = evaluate_methods(label, faulty, twin, window=20, every=500, missions=missions)
    sweep_v, sweep_n = [0.4, 0.6, 0.5], [10, 40, 80]
    res = {
        **ev,
        "tau": 0.01,
        "random_p": 0.05,
        "tau_sweep": [
            {"tau": t, "vus_pr": v, "interventions": i, "pareto": p}
            for t, v, i, p in zip(
                [0.1, 0.01, 0.001], sweep_v, sweep_n, pareto_flags(sweep_v, sweep_n), strict=True
            )
        ],
        "ablation": [{"n_aug": a, "student": 0.3 + 0.05 * a, "teacher": 0.35} for a in (0, 2, 6)],
    }
    results = {
        "name": "synthetic",
        "seed": 0,
        "primary": "pca",
        "eval_every": 500,
        "curve_steps": ev["curve_steps"],
        "teachers": {"pca": res},
        "stream": {
            "n_steps": n,
            "missions": [m.to_dict(label) for m in missions],
            "anomaly_ratio": float(label.mean()),
            "vus_window": 20,
        },
        "timings": {"teacher pca: fit": {"seconds": 1.5, "cached": False}},
        "notes": ["a note"],
    }
    stream = {
        "label": label,
        "score": faulty["uncertainty"].score,
        "static_score": faulty["static"].score,
        "uncertainty": faulty["uncertainty"].uncertainty,
        "asked": faulty["uncertainty"].asked,
    }
    return results, stream


def test_write_report_writes_every_file(tmp_path):
    results, stream = synthetic_results()
    report = write_report(results, tmp_path / "out", stream)
    assert report == tmp_path / "out" / "report.md"
    for f in FIGURES:
        data = (tmp_path / "out" / f).read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, f
    back = json.loads((tmp_path / "out" / "results.json").read_text())
    # NaN (the first cumulative point, before any fault) becomes null in strict JSON.
    curve = back["teachers"]["pca"]["methods"]["static"]["curve"]
    assert curve[0] is None and curve[-1] is not None
    text = report.read_text()
    for col in ("VUS-PR on twins", "constant score", "interventions", "separation"):
        assert col in text
    assert "Adaptive Student, uncertainty feedback" in text
    assert "Tau sweep" in text and "Augmentation ablation" in text
    assert not list((tmp_path / "out").glob(".*tmp*"))  # atomic writes left nothing behind


def test_report_without_stream_arrays_skips_only_the_stream_plot(tmp_path):
    results, _ = synthetic_results()
    write_report(results, tmp_path, None)
    assert not (tmp_path / "stream.png").exists()
    assert (tmp_path / "cumulative.png").exists()


def test_evaluation_numbers_follow_the_scores():
    results, _ = synthetic_results()
    m = results["teachers"]["pca"]["methods"]
    const = results["teachers"]["pca"]["constant"]["final"]
    ratio = results["stream"]["anomaly_ratio"]
    # A strong detector beats its twin, the twin is near the constant score.
    assert m["uncertainty"]["final"] > 0.9 > m["uncertainty"]["twin"]
    assert abs(m["uncertainty"]["twin"] - const) < 0.15
    assert ratio <= const < ratio + 0.1
    # shift 4 on 20 % of the steps: pooled std sqrt(1 + 16 * 0.1 * 0.9) = 1.56 -> 2.56
    assert m["uncertainty"]["separation"] == pytest.approx(4.0 / np.sqrt(1 + 1.44), abs=0.2)
    assert m["uncertainty"]["win_rate"] > 0.9
    assert m["random"]["interventions"] > 100 and m["uncertainty"]["interventions"] == 3
    assert len(m["static"]["curve"]) == len(results["curve_steps"]) == 8


def test_claims_report_what_holds_and_what_does_not():
    good, _ = synthetic_results(good=True)
    assert all(h for _, h, _ in claims(good["teachers"]["pca"]))
    bad, _ = synthetic_results(good=False)
    held = {c: h for c, h, _ in claims(bad["teachers"]["pca"])}
    assert held["adaptive (uncertainty) > static Student"] is False
    assert "does NOT hold" in render_markdown(bad)


def test_pareto_flags_against_brute_force():
    rng = np.random.default_rng(1)
    v = rng.random(30).round(1)
    n = rng.integers(0, 10, 30)
    flags = pareto_flags(v, n)
    for i in range(30):
        dominated = any(
            v[j] >= v[i] and n[j] <= n[i] and (v[j] > v[i] or n[j] < n[i]) for j in range(30)
        )
        assert flags[i] == (not dominated)
