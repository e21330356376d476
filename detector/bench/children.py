"""The programs ``faultbed bench`` runs in child processes, to measure them alone.

A measurement of peak memory must run in a fresh process (the bench's own imports and
arrays would be counted), so each of these runs as
``python -m faultbed.detector.bench.children NAME ARGS_JSON`` (:func:`run`, called by
:func:`faultbed.detector.bench.tools.run_bench_child`). A child dies with the bench
(``kill -9`` of ``faultbed bench`` must not leave a benchmark running for minutes),
and prints one line ``FAULTBED-RESULT {json}``: what its program returned plus its own
peak resident set size (``peak_rss_mb``, VmHWM) and whether torch or pandas got
imported. The programs use public hooks only (``run_online``'s ``on_checkpoint`` and
``on_loop_end``), so a rename shows in ruff and the tests, not as a silent wrong
figure.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

RESULT_PREFIX = "FAULTBED-RESULT "
PARENT_VAR = "FAULTBED_BENCH_PARENT"


def die_with_parent(parent: int) -> None:
    """Be killed when ``parent`` goes (Linux ``PR_SET_PDEATHSIG``), or exit now if it is
    already gone."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)


def rss_mb() -> float:
    """This process's resident set size now (MiB)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS"))


def report(result: dict[str, Any]) -> None:
    """Print ``result`` with the process's peak RSS and imports, as the parent reads it.

    VmHWM is this process's own high-water mark; getrusage's ru_maxrss survives execve
    on Linux, so a child forked from a big parent would report the parent's peak.
    """
    import resource

    out = dict(result)
    try:
        with open("/proc/self/status") as f:
            hwm = next(line for line in f if line.startswith("VmHWM:"))
        out["peak_rss_mb"] = int(hwm.split()[1]) / 1024.0
    except (OSError, StopIteration):
        out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["torch_imported"] = "torch" in sys.modules
    out["pandas_imported"] = "pandas" in sys.modules
    print(RESULT_PREFIX + json.dumps(out), flush=True)


# -- the programs ------------------------------------------------------------------------
def teacher_window(teacher: str, seed: int, channels: int, repeats: int) -> dict[str, Any]:
    """Score one 512-step window with a saved Teacher, ``repeats`` times after 2 warm-ups."""
    from faultbed.models.teacher import load_teacher

    t = load_teacher(Path(teacher))
    x = np.random.default_rng(seed).standard_normal((512, channels))
    ts = []
    for _ in range(repeats + 2):
        x += 1e-3  # defeat the Teacher's cache of (window, channel) units already seen
        t0 = time.perf_counter_ns()
        t.score(x)
        ts.append((time.perf_counter_ns() - t0) * 1e-9)
    return {"samples": ts[2:]}


def online_memory(
    student: str, window: int, channels: int, steps: int, seed: int, feedback: bool
) -> dict[str, Any]:
    """Load a saved Student and run the online loop (never imports aeon); with
    ``feedback``, every step asks and every question is answered."""
    from faultbed.detector.bench.rows import _synthetic_series
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.models.student import Student

    s = Student.load(Path(student))
    x = _synthetic_series(steps + window, channels, seed)
    det = (
        OnlineDetector(s, strategy="uncertainty", tau=0.0)
        if feedback
        else OnlineDetector(s, strategy="none")
    )
    n_upd = 0
    for i, row in enumerate(x):
        out = det.step(row)
        if feedback and out.ask:
            det.feedback(float(i % 7 == 0))
            n_upd += 1
    return {"updates": n_upd, "features": s.minirocket.n_features}


def online_stream(student: str, recording: str, tau: float, out: str, trace: bool) -> dict:
    """The session of ``faultbed online`` (per-step loop, the default) on one recording.

    With ``trace``, tracemalloc runs and the live memory (Python and numpy allocations
    plus pyarrow's pool) is recorded at every checkpoint: unlike the RSS, which moves
    with what the allocator keeps, it shows any growth with the stream exactly.
    """
    from faultbed.detector.online.session import run_online

    live: list[tuple[int, float]] = []
    after_loop: list[float] = []
    on_checkpoint: Callable[[int], None] | None = None
    if trace:
        import tracemalloc

        import pyarrow as pa

        tracemalloc.start()

        def on_checkpoint(step: int) -> None:
            used = tracemalloc.get_traced_memory()[0] + pa.total_allocated_bytes()
            live.append((step, used / 2**20))

    opts = {
        "strategy": "uncertainty",
        "tau": tau,
        "tau_scale": 1.0,
        "tau_quantile": 1.0,
        "p": 0.01,
        "operator": "oracle",
        "flip_prob": 0.1,
        "delay_s": 2.0,
        "budget": None,
        "checkpoint_every": 1000,
        "seed": 0,
        "fast": False,
    }
    s = run_online(
        Path(student),
        [Path(recording)],
        Path(out),
        opts,
        quiet=True,
        on_checkpoint=on_checkpoint,
        on_loop_end=lambda: after_loop.append(rss_mb()),
    )
    return {
        "n_steps": s["n_steps"],
        "interventions": s["interventions"],
        "head_updates": s["head_updates"],
        "live_mb": live,
        "after_loop_rss_mb": after_loop[0],
    }


class _Stream:
    """What :func:`~faultbed.detector.online.session.write_scores` reads of a stream."""

    rate = 50.0

    def __init__(self, sizes: list[int]) -> None:
        self.sizes = sizes

    def missions(self) -> list[str]:
        return [f"mission-{i}" for i in range(len(self.sizes))]


def final_stage(folder: str, n: int, missions: int, window: int, seed: int) -> dict[str, Any]:
    """The stages of the session whose inputs are as long as the stream (VUS-PR inputs
    from the step log, the two VUS-PR, scores.parquet), on a step log of ``n`` steps
    written first in blocks."""
    import pyarrow.compute
    import pyarrow.parquet  # noqa: F401
    from faultbed.detector.evaluation.vus import vus_pr
    from faultbed.detector.online.session import vus_inputs, write_scores
    from faultbed.detector.online.steplog import StepLog

    sizes = [n // missions] * (missions - 1) + [n - (n // missions) * (missions - 1)]
    log = StepLog(Path(folder) / "steps.bin")
    rng = np.random.default_rng(seed)
    for a in range(0, n, 65536):
        m = min(65536, n - a)
        lab = (((np.arange(a, a + m) // 1500) % 3) == 2).astype(np.int8)
        log.append(rng.random(m) + lab, rng.random(m), rng.random(m) < 0.001, lab)
    log.sync()
    base = rss_mb()
    lab_s, sc_s, counts = vus_inputs(log, sizes, 100)
    v = vus_pr(lab_s, sc_s, window, undefined="nan")
    del sc_s
    vus_pr(lab_s, np.zeros(lab_s.size), window, undefined="nan")
    del lab_s
    with open(Path(folder) / "scores.parquet", "wb") as f:
        write_scores(f, log, _Stream(sizes), {})
    log.close()
    return {"base_rss_mb": base, "steps": n, "scored": counts["scored"], "vus_pr": v}


PROGRAMS: dict[str, Callable[..., dict[str, Any]]] = {
    f.__name__: f for f in (teacher_window, online_memory, online_stream, final_stage)
}


def run(argv: list[str]) -> None:
    """``NAME ARGS_JSON``: run one program and report (the module's entry point)."""
    parent = os.environ.get(PARENT_VAR)
    if parent:
        die_with_parent(int(parent))
    name, args = argv[0], json.loads(argv[1])
    if name not in PROGRAMS:
        raise SystemExit(f"unknown bench child {name!r}; known: {', '.join(PROGRAMS)}")
    report(PROGRAMS[name](**args))


if __name__ == "__main__":
    run(sys.argv[1:])
