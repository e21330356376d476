"""The `quick` preset end to end: `faultbed run --preset quick`, with real checks.

Runs the real chain (simulated missions, TSPulse and PCA Teachers, distillation, the
online replay of the paper's test set with every method, the report) into a
temporary cache, through the command line as a user would. Not marked slow: CI runs
it. The `default` preset (what `make run` does) is the slow case below.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from faultbed.detector.evaluation.report import FIGURES
from faultbed.detector.evaluation.stats import MIN_SEEDS

METHODS = ("constant", "teacher", "static", "uncertainty", "random")
METHODS += ("naive_uncertainty", "naive_random")
ROOT = Path(__file__).resolve().parents[2]


def _run(preset: str, tmp: Path, timeout: int) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp / "out"
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from faultbed.detector.cli import main; main()",
            "run",
            "--preset",
            preset,
            "--out",
            str(out),
            "--cache",
            str(tmp / "cache"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, out


def _finite01(v) -> bool:
    return v is not None and math.isfinite(v) and 0 <= v <= 1


def _check_results(out: Path, proc: subprocess.CompletedProcess) -> dict:
    res = json.loads((out / "results.json").read_text())
    assert res["schema_version"] >= 2 and res["version"] and res["commit"]
    # the splits: disjoint seed ranges, disjoint simulator seeds
    seeds = res["splits"]["seeds"]
    assert len(seeds["test"]) >= 2 and len(seeds["validation"]) >= 1
    sim = [s for v in res["splits"]["simulator_seeds"].values() for s in v]
    assert len(sim) == len(set(sim))
    cfg = res["config"]
    L = cfg["student"]["window"]
    for kind, r in res["teachers"].items():
        per_seed = r["per_seed"]
        assert len(per_seed) == len(seeds["test"])
        for s in per_seed:
            st = s["stream"]
            assert len(st["missions"]) == 6
            # no window across a seam: each mission loses exactly its own L - 1 steps
            assert st["n_scored"] == st["n_steps"] - len(st["missions"]) * (L - 1)
            M = s["methods"]
            for m in METHODS:
                assert _finite01(M[m]["vus_pr"]) and _finite01(M[m]["twin_vus_pr"]), (kind, m)
                assert M[m]["answered"] + M[m]["dropped"] == M[m]["asked"]
            assert M["static"]["asked"] == M["teacher"]["asked"] == 0
            for m in ("teacher", "static", "uncertainty", "random"):
                assert _finite01(M[m]["alarms"]["alarm_share"]), (kind, m)
            # random feedback at p: exactly p of the scored steps, all answered
            p = cfg["online"]["random_p"]
            assert M["random"]["answered"] == M["random"]["asked"] == round(p * st["n_scored"])
            assert M["naive_random"]["answered"] == M["random"]["answered"]
            assert M["naive_uncertainty"]["asked"] == M["uncertainty"]["asked"]
            for v in ("paper", "bounded", "directional"):
                key = "uncertainty" if r["variant"] == v else f"uncertainty_{v}"
                assert M[key]["variant"] == v
            # the oracle: random's number of questions, all answered, at the fault onsets
            assert M["oracle"]["answered"] == M["random"]["answered"]
            assert M["oracle"]["onset_coverage"] == 1.0
            assert len(s["fronts"]["oracle"]) == len(s["fronts"]["random"])
            fu = s["fronts"]["uncertainty"]
            assert len(fu) == 1 + len(cfg["online"]["tau_sweep_scales"])
            assert fu[0][0] == 0 and fu[0][1] == M["static"]["vus_pr"]
        S = r["summary"]
        # intervals: every headline figure has a mean and, from three seeds on, a 95 %
        # interval over seeds inside [0, 1]; below three, none (a t of 12.7 says nothing)
        for m in METHODS:
            ci = S["methods"][m]["vus_pr"]
            assert ci["n"] == len(seeds["test"])
            if ci["n"] >= MIN_SEEDS:
                assert 0 <= ci["lo"] <= ci["mean"] <= ci["hi"] <= 1
            else:
                assert ci["lo"] is None and ci["hi"] is None  # NaN is written as null
        verdicts = {c["name"]: c["verdict"] for c in S["claims"]}
        assert set(verdicts.values()) <= {"holds", "fails", "not resolved"}
        for name in (
            "adaptive-static",
            "adaptive-teacher",
            "uncertainty-random",
            "question-lift",
            "asks-in-faults",
        ):
            assert name in verdicts
        assert r["validation"]["chosen"] in ("paper", "bounded", "directional")
        assert r["validation"]["strategy"] in ("uncertainty", *cfg["online"]["strategies"])
        # every strategy of the preset replayed on each seed, within its budget
        for name in cfg["online"]["strategies"]:
            for s in per_seed:
                assert _finite01(s["methods"][name]["vus_pr"]), (kind, name)
        # the nominal-shift axis: each condition, the Teacher, the static Student and
        # the adaptive one, on the first mission of each fault kind of the test set
        sh = r["shift"]
        assert set(sh["summary"]) == set(cfg["shift"]["conditions"])
        assert sh["missions"] == ["power_drain-a", "overload-a", "gnss_jamming-a"]
        for cond, dets in sh["summary"].items():
            assert set(dets) == {"teacher", "static", "uncertainty"}
            for det in dets:
                assert dets[det]["false_alarms_per_h"]["mean"] >= 0, (cond, det)
                assert 0 <= dets[det]["alarm_share"]["mean"] <= 1, (cond, det)
                aurocs = dets[det]["auroc"]
                assert set(aurocs) == {"power_drain", "overload", "gnss_jamming"}
                assert all(_finite01(a["mean"]) for a in aurocs.values())
        # the explanations: per fault kind of the test set, the Student's occlusion and
        # head routes, the largest z, the Teacher's own attribution and their random
        # references, each with its hit rate and its attribution AUROC
        ex = r["explain"]["summary"]
        assert set(ex) == {"power_drain", "overload", "gnss_jamming"}
        routes = ("occlusion", "head", "uncertainty", "zscore", "teacher")
        for kind, d in ex.items():
            assert {*routes, "random", "teacher_random"} <= set(d), kind
            assert {f"{x}_auroc" for x in routes} <= set(d), kind
            assert all(_finite01(d[k]["mean"]) for k in d if k != "windows"), kind
            assert d["windows"] == 2 * len(seeds["test"])
        assert r["validation"]["seeds"] == seeds["validation"]
        assert [a["n_aug"] for a in r.get("ablation", [])] in ([], [0, 2])
    for f in FIGURES:
        assert (out / f).read_bytes().startswith(b"\x89PNG"), f
    report = (out / "report.md").read_text()
    assert "on twins" in report and "Constant score" in report and "verdict" in report
    assert "### Nominal shift" in report and "soc_low (battery_soc = [0.35, 0.45])" in report
    assert "adaptive Student (uncertainty feedback)" in report
    assert "### Which channels: explanations" in report
    assert "Attribution AUROC at the same probes" in report and "| Student, occlusion |" in report
    assert "report:" in proc.stdout and "Teacher tspulse" in proc.stdout
    # Each Teacher's Student, published with its validated variant and tau, runs as an
    # online method from the spec the run wrote.
    from faultbed.detector.evaluation.online_eval import parse_method

    for kind, r in res["teachers"].items():
        spec = json.loads((out / "students" / f"{kind}.json").read_text())
        assert spec["variant"] == r["variant"] and spec["tau"] == r["taus"][r["variant"]]
        cls, opts = parse_method(spec["online"])
        assert opts["student"] == str(out / "students" / f"{kind}.npz")
        method = cls(**opts)
        assert method.student.head.variant == r["variant"]
    return res


def test_quick_preset_end_to_end(tmp_path):
    proc, out = _run("quick", tmp_path, timeout=600)
    first = _check_results(out, proc)
    # A rerun finds every stage in the cache and gives the same numbers.
    _proc2, out2 = _run("quick", tmp_path, timeout=300)
    second = json.loads((out2 / "results.json").read_text())
    assert all(t["cached"] for t in second["timings"]), second["timings"]
    for kind in first["teachers"]:
        a = first["teachers"][kind]["summary"]["methods"]
        b = second["teachers"][kind]["summary"]["methods"]
        for m in METHODS:
            assert a[m]["vus_pr"] == b[m]["vus_pr"]


@pytest.mark.slow
def test_default_preset_end_to_end(tmp_path):
    _proc, out = _run("default", tmp_path, timeout=3600)
    res = json.loads((out / "results.json").read_text())
    assert list(res["teachers"]) == ["residual", "tspulse"]
    for kind, r in res["teachers"].items():
        assert len(r["per_seed"]) == 5
        for m in METHODS:
            assert _finite01(r["summary"]["methods"][m]["vus_pr"]["mean"])
        # the ablation covers the primary Teacher only
        assert len(r.get("ablation", [])) == (5 if kind == "residual" else 0)
