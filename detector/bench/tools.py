"""Measurement helpers for ``faultbed bench``: timers, statistics, machine facts, and
the peak resident memory of a child Python process.

Examples
--------
>>> s = timing_stats(np.array([0.001, 0.002, 0.003]))
>>> round(s["median_ms"], 3), s["n"]
(2.0, 3)
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import metadata
from typing import Any

import numpy as np

from faultbed.kernels import cpu_model, kernel_identity

VERSIONED = ("faultbed", "numpy", "numba", "scipy", "aeon", "mujoco", "dm-control", "torch")
VERSIONED += ("granite-tsfm", "TSB-AD")


def time_calls(
    fn: Callable[[], Any],
    *,
    repeats: int,
    warmup: int = 3,
    max_seconds: float | None = None,
) -> np.ndarray:
    """Wall time of each of ``repeats`` calls of ``fn`` (seconds), after ``warmup`` calls.

    ``max_seconds`` stops early (keeping at least 5 samples) so a slow case cannot
    blow the benchmark's budget; the number of samples is reported with the result.
    """
    for _ in range(warmup):
        fn()
    out = np.empty(repeats, dtype=np.float64)
    start = time.perf_counter()
    n = 0
    for n in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        out[n] = (time.perf_counter_ns() - t0) * 1e-9
        if max_seconds is not None and n >= 4 and time.perf_counter() - start > max_seconds:
            break
    return out[: n + 1]


def timing_stats(samples_s: np.ndarray) -> dict[str, float]:
    """Mean, median, p99 (milliseconds) and count of a sample of durations."""
    s = np.asarray(samples_s, dtype=np.float64) * 1e3
    if s.size == 0:
        raise ValueError("timing_stats: no samples")
    return {
        "mean_ms": float(s.mean()),
        "median_ms": float(np.median(s)),
        "p99_ms": float(np.percentile(s, 99)),
        "n": int(s.size),
    }


def machine_info() -> dict[str, Any]:
    """CPU model, cores available to us, memory, OS, Python and package versions.

    Package versions come from installed metadata, so nothing heavy is imported.
    """
    import psutil

    versions = {}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        usable = os.cpu_count() or 1
    return {
        "cpu": cpu_model(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "physical_cores": psutil.cpu_count(logical=False),
        "memory_gb": round(psutil.virtual_memory().total / 2**30, 1),
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "versions": versions,
        "kernels": kernel_identity(),
    }


# Prepended to a child's code: it dies with the bench; appended: it reports (both in
# faultbed.detector.bench.children, where the bench's own child programs live).
_PROLOGUE = """
from faultbed.detector.bench.children import die_with_parent as _die_with_parent
_die_with_parent({parent})
"""
_EPILOGUE = """
from faultbed.detector.bench.children import report as _report
_report(dict(globals().get("RESULT", {})))
"""


def _result(proc: subprocess.CompletedProcess) -> dict[str, Any]:
    from faultbed.detector.bench.children import RESULT_PREFIX

    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-3:]
        raise RuntimeError("child process failed: " + " | ".join(tail))
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT_PREFIX):
            return json.loads(line[len(RESULT_PREFIX) :])
    raise RuntimeError("child process printed no result")


def _child_env(env: dict | None) -> dict[str, str]:
    full_env = dict(os.environ)
    full_env.setdefault("NUMBA_CACHE_DIR", os.path.join(os.getcwd(), ".cache", "numba"))
    if env:
        full_env.update(env)
    return full_env


def run_bench_child(name: str, *, timeout_s: float = 300.0, **args: Any) -> dict[str, Any]:
    """Run the program ``name`` of :mod:`faultbed.detector.bench.children` with ``args``
    (JSON-able) in a fresh Python process, and return what it reports (its result,
    ``peak_rss_mb``, ``torch_imported``, ``pandas_imported``).

    Raises
    ------
    RuntimeError
        The child failed (with its stderr tail) or printed no result.
    """
    from faultbed.detector.bench.children import PARENT_VAR

    env = _child_env({PARENT_VAR: str(os.getpid())})
    cmd = [sys.executable, "-m", "faultbed.detector.bench.children", name, json.dumps(args)]
    return _result(subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env))


def run_child(code: str, *, timeout_s: float = 300.0, env: dict | None = None) -> dict[str, Any]:
    """Run ``code`` in a fresh Python process and return what it reports.

    The child may set a global ``RESULT`` dict; to it are added ``peak_rss_mb`` (the
    child's own peak resident set size, VmHWM from /proc, MiB),
    ``torch_imported`` and ``pandas_imported``. A child that fails raises
    ``RuntimeError`` with its stderr tail. The bench's own measurements are programs
    of :mod:`faultbed.detector.bench.children` (:func:`run_bench_child`); this runs any
    code the same way.
    """
    proc = subprocess.run(
        [sys.executable, "-c", _PROLOGUE.format(parent=os.getpid()) + code + "\n" + _EPILOGUE],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=_child_env(env),
    )
    return _result(proc)
