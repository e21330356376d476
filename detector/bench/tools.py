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


# Prepended to a child's code: it dies with the bench (kill -9 of `faultbed bench` must
# not leave a benchmark running for minutes; SIGTERM already kills it via subprocess.run).
_PROLOGUE = """
import os as _o, signal as _sg, sys as _sy
if _sy.platform.startswith("linux"):
    import ctypes as _ct
    _ct.CDLL(None).prctl(1, _sg.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
if _o.getppid() != {parent}:
    _o._exit(1)
"""

# Appended to a child's code: report its peak RSS and whether torch got imported.
# VmHWM is this process's own high-water mark; getrusage's ru_maxrss survives execve on
# Linux, so a child forked from a big parent would report the parent's peak.
_EPILOGUE = """
import json as _j, resource as _r, sys as _s
_out = dict(globals().get("RESULT", {}))
try:
    with open("/proc/self/status") as _f:
        _hwm = [l for l in _f if l.startswith("VmHWM:")][0]
    _out["peak_rss_mb"] = int(_hwm.split()[1]) / 1024.0
except (OSError, IndexError):
    _out["peak_rss_mb"] = _r.getrusage(_r.RUSAGE_SELF).ru_maxrss / 1024.0
_out["torch_imported"] = "torch" in _s.modules
_out["pandas_imported"] = "pandas" in _s.modules
print("FAULTBED-RESULT " + _j.dumps(_out))
"""


def run_child(code: str, *, timeout_s: float = 300.0, env: dict | None = None) -> dict[str, Any]:
    """Run ``code`` in a fresh Python process and return what it reports.

    The child may set a global ``RESULT`` dict; to it are added ``peak_rss_mb`` (the
    child's own peak resident set size, VmHWM from /proc, MiB),
    ``torch_imported`` and ``pandas_imported``. A child that fails raises
    ``RuntimeError`` with its stderr tail.
    """
    full_env = dict(os.environ)
    full_env.setdefault("NUMBA_CACHE_DIR", os.path.join(os.getcwd(), ".cache", "numba"))
    if env:
        full_env.update(env)
    proc = subprocess.run(
        [sys.executable, "-c", _PROLOGUE.format(parent=os.getpid()) + code + "\n" + _EPILOGUE],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=full_env,
    )
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-3:]
        raise RuntimeError("child process failed: " + " | ".join(tail))
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("FAULTBED-RESULT "):
            return json.loads(line[len("FAULTBED-RESULT ") :])
    raise RuntimeError("child process printed no result")
