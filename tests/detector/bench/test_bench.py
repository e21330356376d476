"""``faultbed bench``: the harness, the child-process memory probe and a tiny real run.

No assertion here is about speed: only that each row is measured, well formed and
written (timings depend on the machine and on what else runs on it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from faultbed.detector.bench.rows import BenchPlan
from faultbed.detector.bench.run import MEASUREMENTS, render_markdown, run_bench
from faultbed.detector.bench.tools import machine_info, run_child, time_calls, timing_stats

TINY = BenchPlan(
    quick=True,
    n_channels=4,
    student_windows=(20,),
    student_kernels=84,
    student_steps=40,
    aeon_repeats=3,
    rls_ks=(50, 100),
    rls_repeats=5,
    sim_seconds=1.0,
    teacher_fit_budget_s=1.0,
    teacher_steps=256,
    teacher_repeats=1,
    vus_points=3000,
    vus_repeats=1,
    memory_steps=40,
)


def test_timing_stats_and_calls():
    s = timing_stats(np.array([0.001] * 99 + [0.1]))
    assert s["median_ms"] == pytest.approx(1.0) and s["n"] == 100
    assert s["p99_ms"] > s["median_ms"]
    calls = []
    out = time_calls(lambda: calls.append(1), repeats=7, warmup=2)
    assert out.shape == (7,) and len(calls) == 9 and np.all(out >= 0)
    with pytest.raises(ValueError, match="no samples"):
        timing_stats(np.array([]))


def test_child_reports_peak_memory_and_torch_import():
    r = run_child("import numpy as np\nx = np.ones(10_000_000)\nRESULT = {'sum': float(x.sum())}")
    assert r["sum"] == 1e7
    assert r["peak_rss_mb"] > 70  # 80 MB array
    assert r["torch_imported"] is False
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        run_child("1 / 0")


def test_machine_info_names_the_cpu_and_versions():
    m = machine_info()
    assert m["cpu"] and m["usable_cores"] >= 1
    assert m["versions"]["numpy"] == np.__version__


def test_tiny_bench_writes_well_formed_files(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    res = run_bench(out=out, command="faultbed bench --test", only=("rls", "vus"), bench_plan=TINY)
    back = json.loads((tmp_path / "benchmarks.json").read_text())
    assert back["command"] == "faultbed bench --test" and back["machine"]["cpu"]
    rows = back["table2"]
    assert [r["k"] for r in rows] == [50, 100], rows
    for r in rows:
        assert r["median_ms"] > 0 and r["p99_ms"] >= r["median_ms"] and r["ratio"] > 0
        assert r["baseline"]["name"] == "plain numpy"
    vus = back["other"][0]
    assert vus["abs_diff"] < 1e-9 and vus["ratio"] > 0
    text = out.read_text()
    assert "Table 2" in text and "| 100 |" in text and "0.06" in text  # paper column
    assert "TSB-AD" in text
    assert res["seconds"] > 0


def test_failed_row_says_why_and_the_rest_is_written(tmp_path):
    bad = BenchPlan(**{**TINY.__dict__, "rls_ks": (-1,)})
    res = run_bench(out=tmp_path / "B.md", command="x", only=("rls",), bench_plan=bad)
    assert "error" in res["table2"][0]
    assert "not measured" in (tmp_path / "B.md").read_text()


def test_unknown_measurement_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown measurement 'gpu'"):
        run_bench(out=tmp_path / "B.md", only=("gpu",), bench_plan=TINY)
    assert set(MEASUREMENTS) >= {"rls", "student", "memory"}


def test_render_markdown_handles_every_section():
    res = {
        "command": "c",
        "date": "d",
        "quick": True,
        "seconds": 1.0,
        "machine": machine_info(),
        "table1": [{"name": "Student", "error": "boom"}],
        "table2": [],
        "other": [{"name": "sim", "summary": "150x", "target": ">= 100x", "met": True}],
        "checks": [{"what": "sim", "met": True, "detail": "150x"}],
    }
    text = render_markdown(res)
    assert "not measured: boom" in text and "150x" in text and "- sim: met" in text


def test_only_rows_replace_theirs_and_keep_the_rest(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    first = run_bench(out=out, command="faultbed bench", only=("rls", "vus"), bench_plan=TINY)
    again = run_bench(out=out, command="faultbed bench --only vus", only=("vus",), bench_plan=TINY)
    back = json.loads((tmp_path / "benchmarks.json").read_text())
    # The rls rows of the first run are kept, the vus row is the new one, once.
    assert [r["k"] for r in back["table2"]] == [50, 100]
    assert back["table2"] == first["table2"]
    assert [r["name"] for r in back["other"]] == [first["other"][0]["name"]]
    assert back["other"][0] == again["other"][0]
    assert back["command"] == "faultbed bench"  # the header stays the full run's
    assert back["updates"][0]["only"] == ["vus"] and back["updates"][0]["rows"]
    assert "Measured again by `faultbed bench --only vus`" in out.read_text()
    # measured a third time: the second update no longer describes a row, and goes
    run_bench(out=out, command="faultbed bench --only vus -q", only=("vus",), bench_plan=TINY)
    back = json.loads((tmp_path / "benchmarks.json").read_text())
    assert [u["command"] for u in back["updates"]] == ["faultbed bench --only vus -q"]
    assert out.read_text().count("Measured again") == 1


def test_bench_only_refuses_an_unknown_row_in_one_line(tmp_path, capsys):
    from faultbed.detector.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["bench", "--only", "gpu", "--out", str(tmp_path / "B.md")])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "unknown measurement 'gpu'" in err and "\n" not in err
    assert not (tmp_path / "B.md").exists()


@pytest.mark.slow
def test_online_stream_row_measures_two_lengths_and_the_final_stage(tmp_path):
    plan = BenchPlan(
        **{**TINY.__dict__, "stream_steps": (400, 1200), "stream_target_steps": 30_000}
    )
    res = run_bench(out=tmp_path / "B.md", only=("online-stream",), bench_plan=plan)
    (row,) = res["other"]
    assert "error" not in row, row
    assert row["steps"] == [400, 1200] and row["target_steps"] == 30_000
    assert len(row["peak_rss_mb_runs"]) == 2 and min(row["peak_rss_mb_runs"]) > 50
    assert row["final_stage_child"]["steps"] == 30_000
    # Checkpoints every 1,000 steps of the traced run, the last one at its end.
    assert [s for s, _ in row["live_mb_at_checkpoints"]] == [1000, 1200]
    assert row["extrapolated"] is True and row["torch_imported"] is False
    assert row["peak_rss_mb"] >= row["peak_rss_mb_runs"][1]
    assert 0 < row["after_loop_rss_mb"] and row["end_mb_at_target"] <= row["peak_rss_mb"]
    assert "extrapolated to 30,000 steps" in row["summary"]


def test_time_command_measures_wall_time_and_the_largest_process(tmp_path):
    from faultbed.detector.bench.jobs import time_command

    # 300 MB, every page touched, for 0.3 s
    code = "import time; b = bytearray(300 << 20); b[::4096] = b'x' * (75 << 10); time.sleep(0.3)"
    r = time_command([sys.executable, "-c", code], log=tmp_path / "a.log", timeout_s=60)
    assert r["seconds"] >= 0.3 and r["peak_rss_mb"] >= 300
    with pytest.raises(RuntimeError, match="exit status 3"):
        time_command(
            [sys.executable, "-c", "raise SystemExit(3)"], log=tmp_path / "b.log", timeout_s=60
        )
    with pytest.raises(RuntimeError, match="over 1 s"):
        time_command(
            [sys.executable, "-c", "import time; time.sleep(5)"],
            log=tmp_path / "c.log",
            timeout_s=1,
        )


def test_the_suite_job_needs_a_checkout(tmp_path):
    from faultbed.detector.bench.jobs import bench_job

    with pytest.raises(RuntimeError, match="not a faultbed checkout"):
        bench_job("suite", repo=tmp_path)


def test_a_kept_run_writes_its_output_under_keep_and_never_into_an_old_one(tmp_path, monkeypatch):
    import faultbed.detector.bench.jobs as jobs

    seen = []

    def fake_time(argv, **kw):
        seen.append((argv, kw["log"]))
        return {"seconds": 1.0, "peak_rss_mb": 1.0}

    monkeypatch.setattr(jobs, "time_command", fake_time)
    jobs.bench_job("run-quick", keep=tmp_path / "k")
    argv, log = seen[0]
    assert argv[argv.index("--out") + 1] == str(tmp_path / "k" / "run-quick" / "out")
    assert argv[argv.index("--cache") + 1] == str(tmp_path / "k" / "run-quick" / "cache")
    assert log == tmp_path / "k" / "run-quick.log"
    (tmp_path / "k" / "run-quick").mkdir()
    with pytest.raises(FileExistsError, match="run-quick: exists"):
        jobs.bench_job("run-quick", keep=tmp_path / "k")
    assert len(seen) == 1


def test_the_check_job_gates_the_quick_runs_primary_student_from_an_empty_cache(
    tmp_path, monkeypatch
):
    import faultbed.detector.bench.jobs as jobs

    seen = []

    def fake_time(argv, **kw):
        seen.append(argv)
        if "run" in argv:  # the quick run: what faultbed run writes for the next step
            out = Path(argv[argv.index("--out") + 1])
            (out / "students").mkdir(parents=True)
            (out / "results.json").write_text('{"primary": "tspulse"}')
            (out / "students" / "tspulse.json").write_text('{"online": "m:C(student=s.npz)"}')
        return {"seconds": 1.0, "peak_rss_mb": 1.0}

    monkeypatch.setattr(jobs, "time_command", fake_time)
    row = jobs.bench_job("check-student", keep=tmp_path / "k")
    run, check = seen
    assert run[run.index("--preset") + 1] == "quick"
    assert check[check.index("check") + 1] == "tiny"
    assert check[check.index("--online") + 1] == "m:C(student=s.npz)"
    assert not Path(check[check.index("--cache") + 1]).exists()  # the build is timed too
    assert row["job"] == "check-student" and row["target"] == "<= 60 s" and row["met"] is True
    assert "tspulse Student" in row["name"]


def test_whole_jobs_join_the_history_run_after_run(tmp_path, monkeypatch):
    import faultbed.detector.bench.run as bench_run

    calls = []

    def fake(job, keep=None):
        assert keep == tmp_path / "kept"
        calls.append(job)
        return {"name": f"whole job: {job}", "job": job, "summary": "s",
                "seconds": 10.0 * len(calls), "peak_rss_mb": 100.0, "load_average": 0.1,
                "target": "", "met": None}  # fmt: skip

    monkeypatch.setattr(bench_run, "bench_job", fake)
    out = tmp_path / "BENCHMARKS.md"
    kw = {"bench_plan": TINY, "keep": tmp_path / "kept"}
    run_bench(out=out, command="a", only=("vus",), **kw)  # no job: no history
    assert calls == [] and json.loads((tmp_path / "benchmarks.json").read_text())["history"] == []
    run_bench(out=out, command="b", only=("suite",), **kw)
    run_bench(out=out, command="c", only=("run-quick", "suite"), **kw)
    back = json.loads((tmp_path / "benchmarks.json").read_text())
    assert [(h["job"], h["seconds"]) for h in back["history"]] == [
        ("suite", 10.0), ("run-quick", 20.0), ("suite", 30.0)
    ]  # fmt: skip
    assert all(h["commit"] and h["cpu"] for h in back["history"])
    text = out.read_text()
    assert "Whole jobs: history" in text and text.count("| suite |") == 2


def test_river_rows_time_each_adapter_against_a_running_z_score(tmp_path):
    res = run_bench(out=tmp_path / "B.md", only=("river",), bench_plan=TINY)
    rows = res["other"]
    assert [r["name"].split(" (")[0] for r in rows] == [
        "river HalfSpaceTrees",
        "river logistic regression on answers",
    ]
    for r in rows:
        assert "error" not in r, r
        assert r["n"] == 47 and r["median_ms"] > 0 and r["p99_ms"] >= r["median_ms"]
        assert r["baseline"]["name"].startswith("running z-score")
        assert r["ratio"] == pytest.approx(r["baseline"]["median_ms"] / r["median_ms"])
    assert "river HalfSpaceTrees (river adapter)" in (tmp_path / "B.md").read_text()


def test_explain_row_times_the_head_route_against_occlusion(tmp_path):
    res = run_bench(out=tmp_path / "B.md", only=("explain",), bench_plan=TINY)
    row, unc = res["other"]
    assert "error" not in row, row
    assert unc["name"].startswith("explanation of one question, the uncertainty's terms")
    assert unc["median_ms"] > 0 and unc["baseline"]["name"] == "occlusion, 4 + 1 windows"
    assert row["name"].startswith("explanation of one question, head contributions")
    assert row["baseline"]["name"] == "occlusion, 4 + 1 windows"
    assert row["median_ms"] > 0 and row["ratio"] == pytest.approx(
        row["baseline"]["median_ms"] / row["median_ms"]
    )
    assert isinstance(row["met"], bool) and row["target"] == "median <= 1 ms per question"
    assert any(c["what"].startswith("explanation of one question") for c in res["checks"])
