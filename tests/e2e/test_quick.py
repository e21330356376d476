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

from detector.report import FIGURES

METHODS = ("teacher", "static", "uncertainty", "random", "naive_rls")
ROOT = Path(__file__).resolve().parents[2]


def _run(preset: str, tmp: Path, timeout: int) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp / "out"
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from detector.cli import main; main()",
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


def _check_results(out: Path, proc: subprocess.CompletedProcess) -> dict:
    res = json.loads((out / "results.json").read_text())
    assert res["primary"] == "tspulse"
    assert set(res["teachers"]) == {"tspulse", "pca"}
    n = res["stream"]["n_steps"]
    assert len(res["stream"]["missions"]) == 6
    assert 0 < res["stream"]["anomaly_ratio"] < 1
    for kind, r in res["teachers"].items():
        const = r["constant"]["final"]
        assert 0 < const < 1
        for m in METHODS:
            row = r["methods"][m]
            for col in ("final", "twin"):
                v = row[col]
                assert v is not None and math.isfinite(v) and 0 <= v <= 1, (kind, m, col, v)
            assert math.isfinite(row["separation"])
            assert len(row["curve"]) == len(res["curve_steps"])
            assert res["curve_steps"][-1] == n
        # interventions are counted, and follow the strategy
        assert r["methods"]["static"]["interventions"] == 0
        assert r["methods"]["teacher"]["interventions"] == 0
        assert r["methods"]["random"]["interventions"] > 0
        expected = r["random_p"] * n
        # one question at a time (the late operator) asks somewhat less than p per step
        assert 0.3 * expected < r["methods"]["random"]["interventions"] < 1.2 * expected
        assert len(r["tau_sweep"]) == (3 if kind == res["primary"] else 1)
        # the sweep's point at the main tau is the main uncertainty-feedback run
        main = [p for p in r["tau_sweep"] if p["tau"] == r["tau"]]
        assert len(main) == 1
        assert main[0]["interventions"] == r["methods"]["uncertainty"]["interventions"]
        assert main[0]["vus_pr"] == pytest.approx(r["methods"]["uncertainty"]["final"])
        assert [a["n_aug"] for a in r["ablation"]] == [0, 2]
    for f in FIGURES:
        assert (out / f).read_bytes().startswith(b"\x89PNG"), f
    report = (out / "report.md").read_text()
    assert "VUS-PR on twins" in report and "constant score" in report
    assert "report:" in proc.stdout and "Teacher tspulse" in proc.stdout
    return res


def test_quick_preset_end_to_end(tmp_path):
    proc, out = _run("quick", tmp_path, timeout=600)
    first = _check_results(out, proc)
    # A rerun finds every stage in the cache and gives the same numbers.
    _proc2, out2 = _run("quick", tmp_path, timeout=300)
    second = json.loads((out2 / "results.json").read_text())
    assert all(t["cached"] for t in second["timings"].values()), second["timings"]
    for kind in first["teachers"]:
        for m in METHODS:
            assert (
                first["teachers"][kind]["methods"][m]["final"]
                == second["teachers"][kind]["methods"][m]["final"]
            )


@pytest.mark.slow
def test_default_preset_end_to_end(tmp_path):
    _proc, out = _run("default", tmp_path, timeout=3600)
    res = json.loads((out / "results.json").read_text())
    for r in res["teachers"].values():
        for m in METHODS:
            assert 0 <= r["methods"][m]["final"] <= 1
        assert len(r["ablation"]) == 5
