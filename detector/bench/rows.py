"""The measurements of ``faultbed bench``: one function per row or table.

Each returns plain dicts: ``name``, our ``mean_ms``/``median_ms``/``p99_ms``/``n``, a
``baseline`` dict measured in the same run and the ``ratio`` of its median to ours,
plus the paper's figure where it has one. Inputs are random arrays from the seed, or
a short simulated mission.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.bench.tools import run_bench_child, time_calls, timing_stats

# The paper's Table 1 (Jetson Orin Nano): mean ms, p99 ms, peak MB.
PAPER_TABLE1 = {
    "student-100": (4.30, 4.50, 546.32),
    "student-512": (25.00, 25.97, 546.78),
    "teacher-512": (343.45, 530.64, 555.54),
}
# The paper's Table 2: RLS update time (ms) against k.
PAPER_TABLE2 = {100: 0.06, 500: 0.79, 1000: 3.05, 2000: 12.08, 4000: 62.00, 8000: 242.70}
PAPER_TABLE2[10000] = 330.27
TARGETS = {
    "student-100": "mean <= 0.2 ms, p99 <= 0.4 ms, >= 4x aeon",
    "rls-2000": "median <= 1.5 ms, >= 6x plain numpy",
    "sim": ">= 100x real time",
    "vus": ">= 20x TSB-AD",
    "memory": "<= 250 MB, no torch",
    "online-stream": "<= 300 MB at 10 hours",
    "explain": "median <= 1 ms per question",
}


@dataclass(frozen=True)
class BenchPlan:
    """Sizes of one benchmark run; :func:`plan` gives the full and ``--quick`` ones."""

    quick: bool
    n_channels: int
    student_windows: tuple[int, ...]
    student_kernels: int
    student_steps: int
    aeon_repeats: int
    rls_ks: tuple[int, ...]
    rls_repeats: int
    sim_seconds: float
    teacher_fit_budget_s: float
    teacher_steps: int
    teacher_repeats: int
    vus_points: int
    vus_repeats: int
    memory_steps: int
    #: Two stream lengths of the long-stream memory row (steps of `faultbed online`).
    stream_steps: tuple[int, int] = (10_000, 40_000)
    #: The stream that row extrapolates to (10 hours at 50 Hz).
    stream_target_steps: int = 1_800_000


def plan(quick: bool) -> BenchPlan:
    """The full benchmark, or the ``--quick`` one (under two minutes on 2 cores)."""
    if quick:
        return BenchPlan(
            quick=True,
            n_channels=0,
            student_windows=(100, 512),
            student_kernels=2000,
            student_steps=300,
            aeon_repeats=20,
            rls_ks=(100, 500, 1000, 2000, 4000),
            rls_repeats=30,
            sim_seconds=60.0,
            teacher_fit_budget_s=8.0,
            teacher_steps=1024,
            teacher_repeats=3,
            vus_points=50_000,
            vus_repeats=1,
            memory_steps=500,
            stream_steps=(3_000, 9_000),
        )
    return BenchPlan(
        quick=False,
        n_channels=0,
        student_windows=(100, 512),
        student_kernels=2000,
        student_steps=3000,
        aeon_repeats=100,
        rls_ks=tuple(PAPER_TABLE2),
        rls_repeats=200,
        sim_seconds=60.0,
        teacher_fit_budget_s=60.0,
        teacher_steps=4096,
        teacher_repeats=10,
        vus_points=50_000,
        vus_repeats=3,
        memory_steps=5000,
    )


def make_row(name: str, ours: dict, **extra: Any) -> dict[str, Any]:
    row = {"name": name, **ours, **extra}
    base = extra.get("baseline")
    if base is not None and ours.get("median_ms"):
        row["ratio"] = base["median_ms"] / ours["median_ms"]
    return row


def bench_rls(p: BenchPlan, seed: int = 0) -> list[dict[str, Any]]:
    """Table 2: one RLS update, our head against the plain numpy formula, per k."""
    from faultbed.models.rls import RLSHead, rls_update_numpy

    rng = np.random.default_rng(seed)
    rows = []
    for k in p.rls_ks:
        xs = rng.random((64, k)) / np.sqrt(k)
        ys = rng.standard_normal(64)
        head = RLSHead.from_prior(k, lam=0.99)
        i = [0]

        def fast(head=head, xs=xs, ys=ys, i=i) -> None:
            j = i[0] = (i[0] + 1) % 64
            head.update(xs[j], ys[j])

        ours = timing_stats(time_calls(fast, repeats=p.rls_repeats, warmup=3, max_seconds=5))
        w, P = np.zeros(k), np.eye(k)

        def plain(w=w, P=P, xs=xs, ys=ys, i=i) -> None:
            j = i[0] = (i[0] + 1) % 64
            rls_update_numpy(w, P, xs[j], ys[j], 0.99)

        base_reps = max(5, p.rls_repeats // (1 if k <= 2000 else 4))
        base = timing_stats(time_calls(plain, repeats=base_reps, warmup=2, max_seconds=8))
        rows.append(
            make_row(
                f"RLS update, k = {k:,}",
                ours,
                k=k,
                baseline={"name": "plain numpy", **base},
                paper_ms=PAPER_TABLE2.get(k),
            )
        )
    return rows


def bench_vus(p: BenchPlan, seed: int = 0) -> dict[str, Any]:
    """VUS-PR on ``vus_points`` points: ours against TSB-AD 1.5's generate_curve."""
    from faultbed.detector.evaluation.vus import vus_pr, vus_pr_reference

    rng = np.random.default_rng(seed)
    n = p.vus_points
    label = np.zeros(n)
    for start in rng.choice(n - 2000, size=6, replace=False):
        label[start : start + rng.integers(50, 1500)] = 1
    score = rng.random(n) + 0.7 * label
    window = 100
    ours_v = vus_pr(label, score, window)
    ours = timing_stats(
        time_calls(lambda: vus_pr(label, score, window), repeats=5, warmup=1, max_seconds=10)
    )
    t_ref = []
    ref_v = None
    for _ in range(p.vus_repeats):
        t0 = time.perf_counter()
        ref_v = vus_pr_reference(label, score, window)
        t_ref.append(time.perf_counter() - t0)
    base = timing_stats(np.array(t_ref))
    row = make_row(
        f"VUS-PR, {n:,} points (window {window}, 250 thresholds)",
        ours,
        baseline={"name": "TSB-AD 1.5 generate_curve", **base},
        value=ours_v,
        reference_value=ref_v,
        abs_diff=abs(ours_v - ref_v) if ref_v is not None else None,
        target=TARGETS["vus"],
    )
    row["summary"] = f"{row['median_ms']:.1f} ms (|ours - TSB-AD| = {row['abs_diff']:.1e})"
    row["met"] = row["ratio"] >= 20
    return row


def bench_sim(p: BenchPlan, seed: int = 0) -> dict[str, Any]:
    """Simulation speed: one nominal mission, mission seconds per wall second."""
    from faultbed.scenarios.mission import sim_speed

    sim_speed(2.0, seed)  # warm-up: imports, MuJoCo compilation of the model
    r = sim_speed(p.sim_seconds, seed)
    factor = r["realtime_factor"]
    return {
        "name": f"simulation speed ({p.sim_seconds:g} s nominal mission, build included)",
        "summary": f"{factor:,.0f}x real time with the build, "
        f"{20.0 / r['ms_per_sample']:,.0f}x for the stepping loop alone "
        f"({r['ms_per_sample']:.3f} ms per 50 Hz sample, build {r['build_s']:.2f} s)",
        "realtime_factor": factor,
        **r,
        "target": TARGETS["sim"],
        "met": factor >= 100,
    }


def _synthetic_series(n_steps: int, n_channels: int, seed: int) -> np.ndarray:
    # Smooth, correlated, robot-like channels: random walks plus a few sines.
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps)[:, None]
    freq = rng.uniform(0.001, 0.05, size=(1, n_channels))
    walk = np.cumsum(rng.standard_normal((n_steps, n_channels)), axis=0) * 0.02
    return np.sin(2 * np.pi * freq * t) + walk + 0.1 * rng.standard_normal((n_steps, n_channels))


def _n_channels(p: BenchPlan) -> int:
    if p.n_channels:
        return p.n_channels
    from faultbed.sim.channels import CHANNELS

    return len(CHANNELS)


def _tspulse_options(context: int, fit_steps: int) -> dict[str, Any]:
    return {"context_length": context, "max_steps": fit_steps, "eval_every": 10**6}


def bench_teacher_window(p: BenchPlan, tmp: Path, seed: int = 0) -> dict[str, Any]:
    """Table 1, Teacher row: TSPulse (context 512) scoring one 512-step window on the
    CPU, timed in a child process that also reports its peak memory."""
    from faultbed.models.teacher import make_teacher

    c = _n_channels(p)
    x = _synthetic_series(4 * 512, c, seed)
    names = [f"c{i}" for i in range(c)]
    t = make_teacher("tspulse", names, **_tspulse_options(512, 2), device="cpu")
    t.fit([x], seed=seed, time_budget_s=30)
    t.save(tmp / "teacher512")
    child = run_bench_child(
        "teacher_window",
        timeout_s=300,
        teacher=str(tmp / "teacher512"),
        seed=seed,
        channels=c,
        repeats=p.teacher_repeats,
    )
    stats = timing_stats(np.array(child["samples"]))
    return {
        "name": "Teacher (TSPulse), CPU",
        "kind": "teacher",
        "window": 512,
        **stats,
        "peak_rss_mb": child["peak_rss_mb"],
        "paper": PAPER_TABLE1["teacher-512"],
        "note": f"one 512-step window x {c} channels, d_model 16, 4 layers, fitted from scratch",
    }


def bench_pretrained(p: BenchPlan, seed: int = 0) -> dict[str, Any]:
    """The shipped pretrained TSPulse (``weights = "builtin"``, zero-shot): scoring one
    512-step window of a simulated mission, and its throughput over the mission."""
    from faultbed.models.teacher import make_teacher
    from faultbed.scenarios.schema import load_scenario

    scen = load_scenario("nominal").with_duration(p.sim_seconds)
    train, test = (scen.simulate(seed + i) for i in (0, 1))
    t = make_teacher("tspulse", tuple(train.channels), weights="builtin", threads=1)
    t.fit([train.data], seed=seed)
    x = test.data[:512].copy()
    t.score(x)  # warm-up

    def one() -> None:
        x[:, :] += 1e-6  # defeat the Teacher's cache of windows already seen
        t.score(x)

    st = timing_stats(time_calls(one, repeats=p.teacher_repeats, warmup=0))
    t0 = time.perf_counter()
    t.score(test.data)
    rate = test.data.shape[0] / (time.perf_counter() - t0)
    return {
        "name": "Teacher (TSPulse, shipped pretrained weights, zero-shot), CPU, 1 thread",
        "summary": f"{st['median_ms']:.0f} ms per 512-step window (p99 {st['p99_ms']:.0f} ms); "
        f"{rate:,.0f} steps/s over a {p.sim_seconds:g} s mission",
        **st,
        "steps_per_s": rate,
    }


def bench_teacher_throughput(p: BenchPlan, seed: int = 0) -> list[dict[str, Any]]:
    """TSPulse (the default preset's size) scoring throughput and fit speed; PCA beside."""
    from faultbed.models.teacher import make_teacher

    c = _n_channels(p)
    names = [f"c{i}" for i in range(c)]
    train = _synthetic_series(8 * 256, c, seed)
    x = _synthetic_series(p.teacher_steps, c, seed + 1)
    rows = []
    for kind, opts in (("tspulse", {"device": "cpu"}), ("pca", {})):
        t = make_teacher(kind, names, **opts)
        t0 = time.perf_counter()
        t.fit([train], seed=seed, time_budget_s=p.teacher_fit_budget_s)
        fit_s = time.perf_counter() - t0
        t.score(x[:512])  # warm-up
        t0 = time.perf_counter()
        t.score(x)
        score_s = time.perf_counter() - t0
        rate = c * p.teacher_steps / score_s
        rows.append(
            {
                "name": f"Teacher {kind}: scoring throughput and fit",
                "summary": f"{rate:,.0f} channel-steps/s ({p.teacher_steps:,} steps x {c} "
                f"channels in {score_s:.2f} s); fit {fit_s:.1f} s "
                f"(budget {p.teacher_fit_budget_s:g} s, {train.shape[0]:,} steps)",
                "channel_steps_per_s": rate,
                "fit_s": fit_s,
                "score_s": score_s,
            }
        )
    return rows


def bench_residual(p: BenchPlan, seed: int = 0) -> dict[str, Any]:
    """The physics-residual Teacher: fit on one simulated nominal mission, scoring
    throughput on another (median of repeats); PCA on the same data as the baseline."""
    from faultbed.models.teacher import make_teacher
    from faultbed.scenarios.schema import load_scenario

    scen = load_scenario("nominal").with_duration(p.sim_seconds)
    train, test = (scen.simulate(seed + i) for i in (0, 1))
    out: dict[str, Any] = {}
    for kind in ("residual", "pca"):
        t = make_teacher(kind, tuple(train.channels))
        t0 = time.perf_counter()
        t.fit([train.data], seed=seed)
        fit_s = time.perf_counter() - t0
        t.score(test.data)  # warm-up
        times = time_calls(lambda t=t: t.score(test.data), repeats=p.teacher_repeats, warmup=0)
        out[kind] = {"fit_s": fit_s, **timing_stats(times)}
    n, c = test.data.shape
    ours = out["residual"]
    rate = n / (ours["median_ms"] / 1000.0)
    base = out["pca"]
    return {
        "name": f"Teacher residual: a {p.sim_seconds:g} s mission ({n:,} steps x {c} channels)",
        "summary": f"{rate:,.0f} steps/s (median {ours['median_ms']:.1f} ms per mission); "
        f"fit {ours['fit_s']:.2f} s on {n:,} steps",
        "steps_per_s": rate,
        **{k: ours[k] for k in ("mean_ms", "median_ms", "p99_ms", "n")},
        "baseline": {"name": "PCA Teacher, same mission", **base},
        "ratio": base["median_ms"] / ours["median_ms"],
    }


def bench_replay(p: BenchPlan, seed: int = 0) -> dict[str, Any]:
    """One uncertainty-feedback replay of a stream at k = 2,000 given the stream's
    start quadratic forms (what every replay after the first of a tau sweep costs),
    against the dense per-replay pass ``x^T P x`` of every row that it replaces."""
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.detector.online.operators import make_operator
    from faultbed.detector.online.replay import quadratic_forms, replay
    from faultbed.detector.online.strategies import UncertaintyFeedback

    L, k = 100, p.student_kernels
    c = _n_channels(p)
    student, _ = _bench_student(L, k, c, seed)
    x = _synthetic_series(p.student_steps * 3, c, seed + 3)
    X = student.stream_features(x)
    valid = np.isfinite(X).all(axis=1)
    P = student.head.P
    t0 = time.perf_counter()
    q0 = quadratic_forms(P, X, valid)
    dense_s = time.perf_counter() - t0
    tau = float(np.quantile(student.head.sigma2 * q0[valid], 0.98))
    labels = np.zeros(X.shape[0])

    import copy

    def fresh() -> tuple[OnlineDetector, Any]:
        s = copy.copy(student)
        s.head = student.head.copy()
        return OnlineDetector(s, UncertaintyFeedback(tau), seed=seed), make_operator("oracle")

    repeats = max(3, p.teacher_repeats)
    dets = [fresh() for _ in range(repeats + 1)]  # built before timing: the replay alone

    def one() -> Any:
        det, op = dets.pop()
        return replay(det, X, labels, op, prior_q=q0)

    answers = one().interventions
    times = time_calls(one, repeats=repeats, warmup=0)
    st = timing_stats(times)
    n = int(valid.sum())
    return {
        "name": f"Replay, uncertainty feedback, k = {student.n_features:,}, {n:,} scored steps",
        "summary": f"{st['median_ms']:.0f} ms per replay with {answers} answers "
        f"({1000 * st['median_ms'] / n:.1f} us per step) given the start's x'Px; "
        f"the dense x'Px pass it replaces costs {1000 * dense_s:.0f} ms",
        **st,
        "baseline": {
            "name": "dense x'Px of every row (once per replay before)",
            "median_ms": 1000 * dense_s,
        },
        "ratio": 1000 * dense_s / st["median_ms"],
    }


# Scored steps before timing: past the tracker's one-time reordering (adapt_after).
_WARM_STEPS = 700


@functools.lru_cache(maxsize=4)
def _bench_student(L: int, k: int, c: int, seed: int):
    """A Student with real fitted MiniRocket parameters and a ridge-initialised head,
    on synthetic robot-like data (its accuracy is irrelevant here, its cost is not)."""
    from faultbed.models.student import Student, StudentConfig

    x = _synthetic_series(20 * L, c, seed)
    y = np.tanh(x[:, 0])
    cfg = StudentConfig(
        window=L, n_kernels=k, lam=0.99, seed=seed, channels=tuple(f"c{i}" for i in range(c))
    )
    student = Student.fit([x], [y], [np.ones_like(y)], cfg)
    return student, x


def bench_student(p: BenchPlan, L: int, tmp: Path, seed: int = 0) -> dict[str, Any]:
    """Table 1, Student rows: the online detector's per-step cost (newest sample ->
    ring buffer -> streaming features -> score and uncertainty, no feedback), against
    aeon's ``MiniRocket.transform`` on one window with the same fitted parameters.

    The detector first runs ``_WARM_STEPS`` scored steps: the uncertainty tracker
    (models/uncertainty.py) factors P once more after its first few hundred steps, in
    the order of the changes it counted (a one-time 0.1 s); the timed steps are the
    steady state after it. The factorisation itself is timed and reported beside.
    """
    from aeon.transformations.collection.convolution_based import MiniRocket
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.models.uncertainty import StreamingUncertainty

    c = _n_channels(p)
    student, x = _bench_student(L, p.student_kernels, c, seed)
    det = OnlineDetector(student, strategy="none")
    # Fresh samples, long enough for the warm-up, the warm-up calls and every timed step.
    warm = L - 1 + _WARM_STEPS
    rows = _synthetic_series(warm + p.student_steps + 20, c, seed + 7)
    for r in rows[:warm]:  # fill the window, compile, settle the tracker's order
        det.step(r)
    it = iter(rows[warm:])
    samples = time_calls(lambda: det.step(next(it)), repeats=p.student_steps, warmup=5)
    ours = timing_stats(samples)
    # Where the time goes: the feature stream alone (scaling + streaming MiniRocket),
    # then the tracker's uncertainty alone on those features.
    stream = student.stream()
    for r in rows[: warm - 1]:
        stream.push(r)
    it2 = iter(rows[warm - 1 :])
    feat_only = timing_stats(
        time_calls(lambda: stream.push(next(it2)), repeats=p.student_steps, warmup=5)
    )
    stream = student.stream()
    feats = [f.copy() for r in rows if (f := stream.push(r)) is not None]
    track = StreamingUncertainty(student.head, det._change_order())
    for f in feats[:_WARM_STEPS]:
        track(f)
    it3 = iter(feats[_WARM_STEPS:])
    unc_only = timing_stats(time_calls(lambda: track(next(it3)), repeats=p.student_steps, warmup=5))
    factor = timing_stats(time_calls(track._factor, repeats=3, warmup=1))

    # aeon with the very same parameters, on one (1, C, L) window.
    mr = MiniRocket(n_kernels=p.student_kernels, random_state=seed)
    mr.fit(np.zeros((2, c, L), dtype=np.float32) + np.arange(L, dtype=np.float32))
    mr.parameters = student.minirocket.aeon_parameters()
    win = np.ascontiguousarray(student.scaler.transform(x[:L]).T[None], dtype=np.float32)
    mr.transform(win)
    base = timing_stats(
        time_calls(lambda: mr.transform(win), repeats=p.aeon_repeats, warmup=3, max_seconds=20)
    )
    path = tmp / f"student-{L}.npz"
    student.save(path)
    mem = run_bench_child(
        "online_memory",
        student=str(path),
        window=L,
        channels=c,
        steps=p.memory_steps,
        seed=seed,
        feedback=False,
    )
    return make_row(
        f"Student (MiniRocket + RLS), streaming, L = {L}",
        ours,
        kind="student",
        window=L,
        n_features=student.minirocket.n_features,
        head_features=int(student.head.k),
        warm_steps=_WARM_STEPS,
        baseline={"name": "aeon MiniRocket.transform, one window", **base},
        peak_rss_mb=mem["peak_rss_mb"],
        torch_imported=mem["torch_imported"],
        paper=PAPER_TABLE1.get(f"student-{L}"),
        features_only=feat_only,
        uncertainty_only=unc_only,
        factorisation=factor,
    )


def bench_memory(p: BenchPlan, tmp: Path, seed: int = 0) -> dict[str, Any]:
    """Peak resident memory of an online-detector process, k = 2,000 (a child process
    that loads a saved Student and runs the loop with an update at every step)."""
    c = _n_channels(p)
    L = 100
    student, _ = _bench_student(L, 2000, c, seed)
    path = tmp / "student.npz"
    student.save(path)
    r = run_bench_child(
        "online_memory",
        student=str(path),
        window=L,
        channels=c,
        steps=p.memory_steps,
        seed=seed,
        feedback=True,
    )
    ok = r["peak_rss_mb"] <= 250 and not r["torch_imported"]
    return {
        "name": "online detector process, k = 2,000, L = 100, updates every step",
        "summary": f"peak RSS {r['peak_rss_mb']:.0f} MB, torch imported: "
        f"{'yes' if r['torch_imported'] else 'no'} ({r['updates']} updates, "
        f"{r['features']} features)",
        **r,
        "target": TARGETS["memory"],
        "met": ok,
    }


#: The missions a 10-hour stream is cut into (five 2-hour missions, as the lifelong
#: scenario's).
TEN_HOURS_MISSIONS = 5


def _stream_recording(
    path: Path, channels: tuple[str, ...], n: int, seed: int, faulty: bool = True
) -> Path:
    """A synthetic recording of ``n`` steps (robot-like channels, a fault a third of the
    time unless not ``faulty``), written by :meth:`Recording.write` as a simulated
    mission is (one row group)."""
    from faultbed.scenarios.recording import Recording, time_base

    x = _synthetic_series(n, len(channels), seed)
    label = ((np.arange(n) // 1500) % 3 == 2).astype(np.int8) * int(faulty)
    x[label == 1, 0] += 2.0  # a bias fault on the first channel
    fault = np.where(label == 1, "bias", "").tolist()
    return Recording(time_base(n), x, channels, label, fault, {"faults": []}).write(path)


def bench_online_stream(p: BenchPlan, tmp: Path, seed: int = 0) -> dict[str, Any]:
    """Peak resident memory of `faultbed online` at k = 2,000 against the stream's length.

    The session (:func:`faultbed.detector.online.session.run_online`, per-step loop,
    uncertainty feedback, the oracle operator) runs in a child process on synthetic
    recordings of 47 robot-like channels at the two lengths of ``p.stream_steps``; tau
    is calibrated beforehand in this process (the 0.99-quantile of the Student's
    uncertainty on a nominal recording), so the children measure the stream alone.
    The per-step loop at k = 2,000 is too slow to replay 10 hours in a benchmark
    (about 0.3 ms a step: 9 minutes), so the 10-hour figure is extrapolated: the larger
    of (1) the longer run's peak RSS plus the growth of the live memory per step (least
    squares over the checkpoints of a third, traced run of the longer stream, past its
    first two; counted only when positive) times the steps left, and (2) the RSS of
    the longer run once its loop is over (the detector freed) plus what the stages
    after the loop (VUS-PR inputs, the two VUS-PR, scores.parquet) add at
    ``p.stream_target_steps``, measured in a fourth child on a step log that long.
    """
    from faultbed.detector.online.session import calibrated_tau

    target = p.stream_target_steps
    c = _n_channels(p)
    L = 100
    student, _ = _bench_student(L, 2000, c, seed)
    spath = tmp / "stream-student.npz"
    student.save(spath)
    channels = tuple(student.channels)
    nominal = _stream_recording(tmp / "stream-nominal.parquet", channels, 3000, seed + 11, False)
    tau = calibrated_tau(student, [nominal], 1.0, 0.99)[0]
    runs = []
    for i, n in enumerate(p.stream_steps):
        rec = _stream_recording(tmp / f"stream-{n}.parquet", channels, n, seed + 12 + i)
        for trace in (False, True) if i == 1 else (False,):
            out = tmp / f"stream-online-{n}-{int(trace)}"
            t0 = time.perf_counter()
            r = run_bench_child(
                "online_stream",
                student=str(spath),
                recording=str(rec),
                tau=float(tau),
                out=str(out),
                trace=trace,
            )
            r["wall_s"] = time.perf_counter() - t0
            runs.append(r)
    (n1, n2), (r1, r2, traced) = p.stream_steps, runs
    live = np.array(traced["live_mb"][2:], dtype=np.float64).reshape(-1, 2)
    slope = float(np.polyfit(live[:, 0], live[:, 1], 1)[0]) if len(live) >= 2 else 0.0
    folder = tmp / "stream-final"
    folder.mkdir(exist_ok=True)
    fin = run_bench_child(
        "final_stage",
        timeout_s=600,
        folder=str(folder),
        n=target,
        missions=TEN_HOURS_MISSIONS,
        window=125,
        seed=seed,
    )
    final_mb = max(0.0, fin["peak_rss_mb"] - fin["base_rss_mb"])
    left = target - n2
    loop_mb = r2["peak_rss_mb"] + max(0.0, slope) * left
    end_mb = r2["after_loop_rss_mb"] + final_mb
    est = max(loop_mb, end_mb)
    return {
        "name": "online, 10-hour stream, k = 2,000: peak RSS",
        "summary": f"{est:.0f} MB, extrapolated to {target:,} steps: the loop "
        f"{loop_mb:.0f} MB (peak RSS {r1['peak_rss_mb']:.0f} MB at {n1:,} steps, "
        f"{r2['peak_rss_mb']:.0f} MB at {n2:,}; live memory {1e6 * slope:+.2f} MB per "
        f"million steps over {len(live)} checkpoints), the end {end_mb:.0f} MB "
        f"({r2['after_loop_rss_mb']:.0f} MB after the loop + {final_mb:.0f} MB for the "
        f"VUS-PR and scores.parquet of {target:,} steps, measured). Per-step loop, "
        f"synthetic 47-channel recordings (one row group each), {r2['interventions']} "
        f"questions at {n2:,} steps",
        "steps": list(p.stream_steps),
        "target_steps": target,
        "peak_rss_mb_runs": [r1["peak_rss_mb"], r2["peak_rss_mb"]],
        "wall_s_runs": [r1["wall_s"], r2["wall_s"], traced["wall_s"]],
        "interventions_runs": [r1["interventions"], r2["interventions"]],
        "live_mb_at_checkpoints": traced["live_mb"],
        "slope_mb_per_step": slope,
        "final_stage_mb_at_target": final_mb,
        "after_loop_rss_mb": r2["after_loop_rss_mb"],
        "loop_mb_at_target": loop_mb,
        "end_mb_at_target": end_mb,
        "final_stage_child": fin,
        "tau": tau,
        "peak_rss_mb": est,
        "extrapolated": True,
        "torch_imported": bool(r1["torch_imported"] or r2["torch_imported"]),
        "pandas_imported": bool(r1["pandas_imported"] or r2["pandas_imported"]),
        "target": TARGETS["online-stream"],
        "met": bool(est <= 300),
    }


def bench_river(p: BenchPlan, seed: int = 0) -> list[dict[str, Any]]:
    """Per-step time of the river adapters (``faultbed eval --online``'s river rows) on
    a simulated nominal mission, one ``score_one`` (and for the classifier its
    ``wants_label`` and an answer every 50th step) per call; the baseline is a plain
    running z-score on the same samples, the cheapest online method there is."""
    from faultbed.detector.evaluation.river_adapters import HalfSpaceTrees, LogisticOnAnswers
    from faultbed.scenarios.schema import load_scenario
    from faultbed.sim.channels import CHANNELS

    rec = load_scenario("nominal").with_duration(min(p.sim_seconds, 60.0)).simulate(seed)
    x = np.asarray(rec.data, dtype=np.float64)
    units = [c.unit for c in CHANNELS]
    n = min(len(x), 300 if p.quick else 3000)

    def per_step(method: Any) -> dict[str, float]:
        method.reset(list(rec.channels), units, 50.0)
        it = iter(range(n))

        def one() -> None:
            k = next(it)
            method.score_one(x[k])
            if method.wants_label() or k % 50 == 0:
                method.learn_one(k, int(k % 100 == 0))

        return timing_stats(time_calls(one, repeats=n - 3, warmup=3))

    class _Z:
        def reset(self, *a: Any) -> None:
            self.m, self.v, self.t = np.zeros(x.shape[1]), np.ones(x.shape[1]), 0

        def score_one(self, v: np.ndarray) -> float:
            v = np.nan_to_num(v)
            self.t += 1
            a = 1.0 / min(self.t, 500)
            z = float(np.max(np.abs(v - self.m) / np.sqrt(self.v + 1e-9)))
            self.m += a * (v - self.m)
            self.v += a * ((v - self.m) ** 2 - self.v)
            return z

        def wants_label(self) -> bool:
            return False

        def learn_one(self, step: int, y: int) -> None:
            pass

    base = {"name": "running z-score, numpy, same samples", **per_step(_Z())}
    rows = []
    for cls in (HalfSpaceTrees, LogisticOnAnswers):
        ours = per_step(cls())
        rows.append(
            make_row(
                f"{cls.name} (river adapter), per step, {x.shape[1]} channels",
                ours,
                summary=f"{ours['median_ms']:.3f} ms per step median, p99 "
                f"{ours['p99_ms']:.3f} ms ({1000.0 / ours['median_ms']:,.0f} steps/s; 50 Hz "
                "needs 50)",
                baseline=base,
            )
        )
    return rows


def bench_explain(p: BenchPlan, seed: int = 0) -> list[dict[str, Any]]:
    """Per-question cost of the Student's attributions (:mod:`faultbed.models.attribution`)
    at k = 2,000, L = 100: the head's contributions (the fast route) against occlusion
    (C + 1 windows) on the same steps, in the same process; the issue's budget is 1 ms
    a question for the faster route."""
    from faultbed.models.attribution import channel_map, head, occlusion, uncertainty

    c = _n_channels(p)
    student, x = _bench_student(100, p.student_kernels, c, seed)
    channel_map(student)  # once per Student, not per question
    steps = iter(range(99, len(x)))
    n_head, n_occ = (50, 5) if p.quick else (500, 20)

    def timed(fn: Any, n: int) -> dict[str, float]:
        return timing_stats(time_calls(lambda: fn(student, x, next(steps)), repeats=n, warmup=2))

    occ = {"name": f"occlusion, {c} + 1 windows", **timed(occlusion, n_occ)}
    ours = timed(head, n_head)
    unc = timed(uncertainty, n_head)
    k = student.n_features - 1
    return [
        make_row(
            f"explanation of one question, head contributions (k = {k}, L = 100, {c} channels)",
            ours,
            summary=f"{ours['median_ms']:.3f} ms median, p99 {ours['p99_ms']:.3f} ms",
            baseline=occ,
            target=TARGETS["explain"],
            met=bool(ours["median_ms"] <= 1.0),
        ),
        make_row(
            f"explanation of one question, the uncertainty's terms (k = {k}, L = 100, "
            f"{c} channels)",
            unc,
            summary=f"{unc['median_ms']:.3f} ms median, p99 {unc['p99_ms']:.3f} ms "
            "(one P-times-vector product more than the head route)",
            baseline=occ,
        ),
    ]
