"""``faultbed bench``: speed and memory of every part that has a budget, measured.

Rows (each with median, p99 and the ratio to a baseline measured in the same run):

- **Table 1** (the paper's, on a Jetson Orin Nano): per-step cost of the online
  Student (newest sample -> ring buffer -> streaming MiniRocket features -> score and
  uncertainty) at L = 100 and L = 512, against aeon's ``MiniRocket.transform`` on one
  window with the same fitted parameters; the Teacher scoring one window on the CPU.
  Peak memory of each in its own child process.
- **Table 2**: one RLS update against k = 100 ... 10,000, our head against the plain
  numpy formula (``g = P x / (lam + x' P x); P -= outer(g, P x); P /= lam``).
- Simulation speed (times real time), Teacher scoring throughput (channel-steps per
  second) and fit time, VUS-PR against TSB-AD 1.5 on 50,000 points, and the peak
  resident memory of an online-detector process with k = 2,000 that imports no torch.
- The peak resident memory of a whole `faultbed online` run at k = 2,000 against the
  stream's length, extrapolated to a 10-hour stream (:func:`bench_online_stream`).

``run_bench(only=...)`` measures some rows only; when ``benchmarks.json`` already sits
beside ``out``, those rows replace the ones of the same name there (the others are
kept, with the date of their own run) and both files are written again.

Every timing is taken after warm-up calls (numba compilation, caches), with
``time.perf_counter_ns`` around each call. The paper's Jetson figures sit in a column
beside ours; they are a different machine, so compare them in kind.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from faultbed.detector.bench.jobs import bench_job
from faultbed.detector.bench.rows import (
    TARGETS,
    BenchPlan,
    bench_explain,
    bench_memory,
    bench_online_stream,
    bench_pretrained,
    bench_replay,
    bench_residual,
    bench_river,
    bench_rls,
    bench_sim,
    bench_student,
    bench_teacher_throughput,
    bench_teacher_window,
    bench_vus,
    plan,
)
from faultbed.detector.bench.tools import machine_info
from threadpoolctl import threadpool_limits

from faultbed.files import write_text


def write_benchmarks(results: dict[str, Any], out_md: Path) -> tuple[Path, Path]:
    """Write ``BENCHMARKS.md`` and ``benchmarks.json`` (beside it)."""
    out_md = Path(out_md)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    js = out_md.with_name("benchmarks.json")
    write_text(js, json.dumps(results, indent=1, default=float))
    write_text(out_md, render_markdown(results))
    return out_md, js


def _ms(v: Any) -> str:
    if v is None:
        return "n/a"
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


def _ratio(r: dict) -> str:
    return f"{r['ratio']:.1f}x" if r.get("ratio") else "n/a"


def render_markdown(res: dict[str, Any]) -> str:
    """The BENCHMARKS.md text."""
    m = res["machine"]
    lines = ["# faultbed benchmarks", ""]
    lines += [
        f"Measured by `{res['command']}` on {res['date']} "
        f"({'quick' if res['quick'] else 'full'} run, {res['seconds']:.0f} s).",
        *[
            f"Measured again by `{u['command']}` on {u['date']} ({u['seconds']:.0f} s): "
            + "; ".join(u["rows"])
            + "."
            for u in res.get("updates", [])
        ],
        "",
        f"- CPU: {m['cpu']}; {m['usable_cores']} usable cores "
        f"({m['logical_cores']} logical, {m['physical_cores']} physical); "
        f"{m['memory_gb']} GB memory; {m['os']}; Python {m['python']}",
        "- versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
        "",
        "Times are per call after warm-up: median and 99th percentile over n calls; "
        "*ratio* is the baseline's median over ours, both measured in this run. The "
        "paper's figures were measured on an NVIDIA Jetson Orin Nano (ARM CPU), a "
        "different and slower machine: compare in kind. The Student and RLS rows run with "
        "BLAS limited to one thread (as the online detector should: these operations are "
        "too small to share, and spinning BLAS threads on a busy machine cost ~10x). "
        f"1-minute load average when the run started: {res.get('load_average_at_start', 'n/a')}"
        f" on {m['usable_cores']} cores.",
        "",
    ]
    t1 = res.get("table1", [])
    lines += ["## Table 1: inference per step", ""]
    lines += [
        "| model | context L | mean ms | median ms | p99 ms | n | peak memory MB | "
        "baseline | baseline median ms | ratio | paper mean / p99 ms | paper memory MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in t1:
        if "error" in r:
            lines.append(f"| {r['name']} | | not measured: {r['error']} |||||||||| ")
            continue
        b = r.get("baseline") or {}
        pm = r.get("paper")
        lines.append(
            f"| {r['name']} | {r['window']} | {_ms(r['mean_ms'])} | {_ms(r['median_ms'])} | "
            f"{_ms(r['p99_ms'])} | {r['n']} | {_ms(r.get('peak_rss_mb'))} | "
            f"{b.get('name', '')} | {_ms(b.get('median_ms'))} | {_ratio(r)} | "
            f"{f'{pm[0]} / {pm[1]}' if pm else ''} | {pm[2] if pm else ''} |"
        )
    for r in t1:
        if "features_only" not in r:
            continue
        f, u = r["features_only"], r.get("uncertainty_only")
        text = (
            f"Student, L = {r['window']} ({r.get('head_features', '?')} head features): "
            f"the feature stream alone (scaling + streaming MiniRocket + level block) "
            f"{f['median_ms']:.3f} ms median, {f['p99_ms']:.3f} ms p99"
        )
        if u:
            fac = r.get("factorisation") or {}
            text += (
                f"; the uncertainty alone (x' P x from the float32 factor, updated by the "
                f"features that changed) {u['median_ms']:.3f} ms median, "
                f"{u['p99_ms']:.3f} ms p99; one factorisation of P "
                f"{fac.get('median_ms', float('nan')):.0f} ms (after 32 updates, at most "
                f"once per 256 steps; once more after the first 512 steps, before the "
                f"{r.get('warm_steps', '?')} warm-up steps end)"
            )
        lines += ["", text + "."]
    lines += ["", "## Table 2: one RLS update against k (float64)", ""]
    lines += [
        "| k | mean ms | median ms | p99 ms | n | plain numpy median ms | ratio | paper ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in res.get("table2", []):
        if "error" in r:
            lines.append(f"| {r['name']} | not measured: {r['error']} |||||||")
            continue
        b = r["baseline"]
        lines.append(
            f"| {r['k']:,} | {_ms(r['mean_ms'])} | {_ms(r['median_ms'])} | {_ms(r['p99_ms'])} | "
            f"{r['n']} | "
            f"{_ms(b['median_ms'])} | {_ratio(r)} | {_ms(r.get('paper_ms'))} |"
        )
    if res.get("table2"):
        lines += [
            "",
            "The head applies its rank-one downdates to P eight at a time (models/rls.py): "
            "seven updates in eight read half of P once (one symv), the eighth also "
            "writes it (one rank-8 syrk). The mean and p99 include those.",
        ]
    lines += ["", "## Other budgets", ""]
    lines += [
        "| measurement | result | baseline | ratio | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for r in res.get("other", []):
        if "error" in r:
            lines.append(f"| {r['name']} | not measured: {r['error']} | | | | |")
            continue
        b = r.get("baseline") or {}
        base = f"{b['name']}: {_ms(b.get('median_ms'))} ms" if b else ""
        lines.append(
            f"| {r['name']} | {r['summary']} | {base} | {_ratio(r)} | {r.get('target', '')} | "
            f"{'' if r.get('met') is None else ('yes' if r['met'] else 'NO')} |"
        )
    hist = res.get("history", [])
    if hist:
        lines += ["", "## Whole jobs: history", ""]
        lines += [
            "Every measurement of `faultbed bench --only run-quick / run-default / suite / "
            "check-student`, "
            "oldest first: wall time from an empty cache (the run) or of the default test "
            "suite on both cores, and the peak memory of the largest process.",
            "",
            "| date | commit | job | seconds | largest process MB | load at start | CPU |",
            "|---|---|---|---|---|---|---|",
        ]
        for h in hist:
            lines.append(
                f"| {h['date']} | {h['commit']} | {h['job']} | {h['seconds']:.0f} | "
                f"{h['peak_rss_mb']:.0f} | {h['load_average']} | {h['cpu']} ({h['cores']} cores) |"
            )
    lines += ["", "## Budgets checked", ""]
    for c in res.get("checks", []):
        lines.append(f"- {c['what']}: {'met' if c['met'] else 'NOT met'} ({c['detail']})")
    lines.append("")
    return "\n".join(lines)


MEASUREMENTS = ("rls", "student", "teacher", "sim", "teacher-throughput", "residual")
MEASUREMENTS += ("replay", "vus", "memory", "online-stream", "river", "explain")
#: Whole jobs (minutes each): measured only when named with ``only``; every
#: measurement joins the history in benchmarks.json.
JOBS = ("run-quick", "run-default", "suite", "check-student")


def run_bench(
    quick: bool = False,
    *,
    out: str | Path = "BENCHMARKS.md",
    progress: Callable[[str], None] | None = None,
    seed: int = 0,
    command: str | None = None,
    only: tuple[str, ...] | None = None,
    bench_plan: BenchPlan | None = None,
    keep: Path | None = None,
) -> dict[str, Any]:
    """Run the benchmark and write ``out`` (Markdown) and ``benchmarks.json`` beside it.

    Parameters
    ----------
    quick : bool
        The ``--quick`` plan (fewer sizes and repeats).
    out : path
        Where to write BENCHMARKS.md.
    progress : callable, optional
        Called with a short line before each measurement.
    seed : int
        Seed of every random input.
    command : str, optional
        The command line to record (default: this process's argv).
    only : tuple of str, optional
        A subset of :data:`MEASUREMENTS` (all by default).
    bench_plan : BenchPlan, optional
        Sizes to use instead of :func:`plan` (tests use a tiny one).
    keep : path, optional
        Where the whole jobs keep their logs and a run its output
        (:func:`~faultbed.detector.bench.jobs.bench_job`).

    Returns
    -------
    dict
        What was written to ``benchmarks.json``.
    """
    say = progress or (lambda s: None)
    p = bench_plan or plan(quick)
    only = only or MEASUREMENTS
    unknown = sorted(set(only) - set(MEASUREMENTS) - set(JOBS))
    if unknown:
        raise ValueError(
            f"unknown measurement {unknown[0]!r}; choose from {', '.join(MEASUREMENTS + JOBS)}"
        )
    t_start = time.perf_counter()
    res: dict[str, Any] = {
        "command": command or " ".join(shlex.quote(a) for a in ["faultbed", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "quick": p.quick,
        # Other work on the cores skews every row: say how busy the machine was.
        "load_average_at_start": round(os.getloadavg()[0], 2),
        "machine": machine_info(),
        "plan": dataclasses.asdict(p),
        "table1": [],
        "table2": [],
        "other": [],
    }

    # The per-step rows run with BLAS on one thread, as the online detector should:
    # a symv/syr at k = 2,000 is too small to share, and on a busy machine OpenBLAS
    # threads that spin for each other make it an order of magnitude slower.
    def one_thread():
        return threadpool_limits(1, user_api="blas")

    with tempfile.TemporaryDirectory(prefix="faultbed-bench-") as tmp:
        if "rls" in only:
            say("RLS update against k")
            with one_thread():
                res["table2"] = _guard("RLS update", lambda: bench_rls(p, seed), many=True)
        if "student" in only:
            for L in p.student_windows:
                say(f"Student streaming step, L = {L}")
                with one_thread():
                    res["table1"].append(
                        _guard(
                            f"Student (MiniRocket), L = {L}",
                            lambda L=L: bench_student(p, L, Path(tmp), seed),
                        )
                    )
        if "teacher" in only:
            say("Teacher on the CPU")
            res["table1"].append(
                _guard("Teacher (TSPulse), CPU", lambda: bench_teacher_window(p, Path(tmp), seed))
            )
            say("pretrained TSPulse on the CPU")
            res["other"].append(
                _guard("Teacher (TSPulse, pretrained)", lambda: bench_pretrained(p, seed))
            )
        if "sim" in only:
            say("simulation speed")
            res["other"].append(_guard("simulation speed", lambda: bench_sim(p, seed)))
        if "teacher-throughput" in only:
            say("Teacher fit and scoring throughput")
            res["other"] += _guard(
                "Teacher fit / scoring", lambda: bench_teacher_throughput(p, seed), many=True
            )
        if "residual" in only:
            say("residual Teacher: fit and scoring")
            res["other"].append(_guard("residual Teacher", lambda: bench_residual(p, seed)))
        if "river" in only:
            say("river adapters: step time")
            res["other"] += _guard("river adapters", lambda: bench_river(p, seed), many=True)
        if "explain" in only:
            say("explanations: the head's contributions against occlusion")
            res["other"] += _guard("explanations", lambda: bench_explain(p, seed), many=True)
        if "replay" in only:
            say("uncertainty-feedback replay, k = 2,000")
            with one_thread():
                res["other"].append(_guard("replay", lambda: bench_replay(p, seed)))
        if "vus" in only:
            say("VUS-PR against TSB-AD")
            res["other"].append(_guard("VUS-PR", lambda: bench_vus(p, seed)))
        if "memory" in only:
            say("online detector process memory, k = 2,000")
            res["other"].append(_guard("memory", lambda: bench_memory(p, Path(tmp), seed)))
        if "online-stream" in only:
            say("online run memory against the stream's length, k = 2,000")
            res["other"].append(
                _guard("online, long stream", lambda: bench_online_stream(p, Path(tmp), seed))
            )
    for job in (j for j in JOBS if j in only):
        say(f"whole job {job} (minutes)")
        res["other"].append(_guard(f"whole job {job}", lambda job=job: bench_job(job, keep=keep)))
    res["seconds"] = time.perf_counter() - t_start
    previous = Path(out).with_name("benchmarks.json")
    old = json.loads(previous.read_text(encoding="utf-8")) if previous.exists() else {}
    history = list(old.get("history", []))
    commit = provenance_commit()
    for r in res["other"]:
        if "job" in r:
            history.append(
                {
                    "job": r["job"],
                    "date": res["date"],
                    "commit": commit,
                    "cpu": res["machine"]["cpu"],
                    "cores": res["machine"]["usable_cores"],
                    "load_average": r["load_average"],
                    "seconds": round(r["seconds"], 1),
                    "peak_rss_mb": round(r["peak_rss_mb"], 1),
                }
            )
    if set(only) != set(MEASUREMENTS) and old:
        res = merge_results(old, res, only)
    res["history"] = history
    res["checks"] = checks(res)
    write_benchmarks(res, Path(out))
    return res


def provenance_commit() -> str:
    """The checkout's commit (``unknown`` outside a git checkout)."""
    from faultbed.detector.evaluation.report import provenance

    return str(provenance()["commit"])


def merge_results(old: dict[str, Any], new: dict[str, Any], only: tuple[str, ...]) -> dict:
    """``old`` with the rows measured in ``new`` put in place of those of the same name
    (appended when new); the header stays the old run's, and the update is listed."""
    out = dict(old)
    names = []
    for sec in ("table1", "table2", "other"):
        rows = list(old.get(sec, []))
        for r in new.get(sec, []):
            names.append(r["name"])
            at = next((i for i, o in enumerate(rows) if o.get("name") == r["name"]), None)
            if at is None:
                rows.append(r)
            else:
                rows[at] = r
        out[sec] = rows
    update = {k: new[k] for k in ("command", "date", "quick", "seconds", "machine")}
    # An earlier update whose rows were all measured again no longer describes any row.
    kept = [u for u in old.get("updates", []) if not set(u.get("rows", ())) <= set(names)]
    out["updates"] = [*kept, {**update, "only": list(only), "rows": names}]
    return out


def _guard(name: str, fn: Callable[[], Any], many: bool = False) -> Any:
    """Run one measurement; a failure becomes a row that says why, not a crash."""
    try:
        return fn()
    except Exception as exc:  # a benchmark row must not take the others down
        row = {"name": name, "error": f"{type(exc).__name__}: {exc}".splitlines()[0][:200]}
        return [row] if many else row


def checks(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's budgets, each met or not, from the measured rows."""
    out = []
    for r in res.get("table1", []):
        if r.get("window") == 100 and r.get("kind") == "student" and "error" not in r:
            ok = r["mean_ms"] <= 0.2 and r["p99_ms"] <= 0.4 and (r.get("ratio") or 0) >= 4
            out.append(
                {
                    "what": "Student step at L = 100: " + TARGETS["student-100"],
                    "met": bool(ok),
                    "detail": f"mean {r['mean_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, "
                    f"{r.get('ratio', 0):.1f}x aeon",
                }
            )
    for r in res.get("table2", []):
        if r.get("k") == 2000 and "error" not in r:
            ok = r["median_ms"] <= 1.5 and r["ratio"] >= 6
            out.append(
                {
                    "what": "RLS update at k = 2,000: " + TARGETS["rls-2000"],
                    "met": bool(ok),
                    "detail": f"median {r['median_ms']:.3f} ms, {r['ratio']:.1f}x plain numpy",
                }
            )
    for r in res.get("other", []):
        if r.get("met") is not None and "error" not in r:
            out.append(
                {
                    "what": f"{r['name']}: {r['target']}",
                    "met": bool(r["met"]),
                    "detail": r["summary"],
                }
            )
    return out
