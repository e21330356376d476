"""Whole jobs timed end to end: ``faultbed run`` on a preset from an empty cache, the
default test suite (``make test``'s pytest command), and ``faultbed check`` on the tiny
suite with the quick run's Student, each in a child process.

One measurement per call (a run of the default preset takes minutes): the row gives
its wall time and the peak resident memory of its largest process (``ru_maxrss`` of
the child and the workers it waited for, from ``os.wait4``; concurrent workers'
memory is not summed). :func:`faultbed.detector.bench.run.run_bench` keeps every
such measurement in a history, so BENCHMARKS.md shows how the budgets moved.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Budgets of the whole jobs on the 2-core reference machine (wall seconds, MB).
JOB_TARGETS = {
    "run-default": (300.0, 1500.0),
    "suite": (180.0, None),
    "check-student": (60.0, None),
}


def time_command(
    argv: list[str], *, cwd: Path | None = None, log: Path, timeout_s: float
) -> dict[str, float]:
    """Run ``argv`` to its end, its output into ``log``; wall seconds and peak RSS (MB).

    Raises ``RuntimeError`` naming the log when the command fails or runs too long.
    """
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(Path.cwd() / ".cache" / "numba"))
    with open(log, "wb") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, env=env)
        deadline = t0 + timeout_s
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                os.wait4(proc.pid, 0)
                raise RuntimeError(f"{' '.join(argv[:3])}: over {timeout_s:.0f} s (log {log})")
            time.sleep(0.2)
        seconds = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise RuntimeError(f"{' '.join(argv[:3])}: exit status {code} (log {log})")
    return {"seconds": seconds, "peak_rss_mb": usage.ru_maxrss / 1024.0}  # KiB on Linux


def bench_job(name: str, *, repo: Path | None = None, keep: Path | None = None) -> dict[str, Any]:
    """One whole job: ``run-quick``, ``run-default`` (``faultbed run --preset ...`` into
    a fresh cache) or ``suite`` (pytest on both cores, in the checkout ``repo``).

    ``keep`` is a folder for the job's log and, under ``keep/<job>/``, a run's output
    and cache (a temporary folder otherwise, deleted).
    """
    load = round(os.getloadavg()[0], 2)  # before the job adds its own
    with tempfile.TemporaryDirectory(prefix="faultbed-job-") as tmp:
        where = Path(keep) if keep is not None else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        log = where / f"{name}.log"
        if name in ("run-quick", "run-default"):
            preset = name.removeprefix("run-")
            argv = [sys.executable, "-m", "faultbed", "run", "--preset", preset]
            base = where / name if keep is not None else Path(tmp)
            if keep is not None and base.exists():
                raise FileExistsError(f"{base}: exists (the run must start from an empty cache)")
            argv += ["--out", str(base / "out"), "--cache", str(base / "cache")]
            what = f"faultbed run --preset {preset}, empty cache"
            r = time_command(argv, log=log, timeout_s=3600.0)
        elif name == "suite":
            root = Path(repo) if repo is not None else Path.cwd()
            if not (root / "tests").is_dir() or not (root / "pyproject.toml").is_file():
                raise RuntimeError(f"{root}: not a faultbed checkout (no tests/ here)")
            argv = [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "load"]
            what = "pytest -q -n 2 --dist load (make test)"
            r = time_command(argv, cwd=root, log=log, timeout_s=3600.0)
        elif name == "check-student":
            # The Student comes from a quick run (not timed); the check is timed from an
            # empty cache, the tiny suite's build included, as a CI job meets it.
            base = where / name if keep is not None else Path(tmp)
            if keep is not None and base.exists():
                raise FileExistsError(f"{base}: exists (the check must start from an empty cache)")
            run = [sys.executable, "-m", "faultbed", "run", "--preset", "quick", "-q",
                   "--out", str(base / "quick"), "--cache", str(base / "quick-cache")]  # fmt: skip
            time_command(run, log=where / f"{name}-quick.log", timeout_s=3600.0)
            res = json.loads((base / "quick" / "results.json").read_text())
            spec = json.loads((base / "quick" / "students" / f"{res['primary']}.json").read_text())
            gates = base / "gates.toml"
            gates.write_text("[gates]\nvus_pr = { min = 0.0 }\n")
            argv = [sys.executable, "-m", "faultbed", "check", "tiny", "--online", spec["online"],
                    "--gates", str(gates), "--out", str(base / "check"),
                    "--cache", str(base / "check-cache"), "-q"]  # fmt: skip
            what = f"faultbed check tiny with the quick run's {res['primary']} Student, empty cache"
            r = time_command(argv, log=log, timeout_s=3600.0)
        else:
            raise ValueError(f"unknown job {name!r} (run-quick, run-default, suite, check-student)")
    target = JOB_TARGETS.get(name)
    met = None
    if target is not None:
        met = r["seconds"] <= target[0] and (target[1] is None or r["peak_rss_mb"] <= target[1])
    text = f"{r['seconds']:.0f} s wall, largest process {r['peak_rss_mb']:.0f} MB"
    goal = ""
    if target is not None:
        goal = f"<= {target[0]:.0f} s" + (f", <= {target[1]:.0f} MB" if target[1] else "")
    return {
        "name": f"whole job: {what}",
        "job": name,
        "summary": text,
        "seconds": r["seconds"],
        "peak_rss_mb": r["peak_rss_mb"],
        "load_average": load,
        "target": goal,
        "met": met,
    }
