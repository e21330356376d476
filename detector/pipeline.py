"""``faultbed run``: missions -> Teacher -> distillation -> online replay -> report.

Each stage's outputs are cached in ``<cache>/<stage>/<key>/`` (see
:mod:`detector.cache`); the key hashes the stage's configuration, the keys of the
stages it reads and the source code it runs, so a rerun skips what is done and a
change anywhere upstream rebuilds exactly what depends on it. Stages:

``train-missions``  the nominal training missions (Parquet recordings)
``test-missions``   the replayed fault missions and their fault-free twins
``teacher``         one fitted Teacher per kind in ``[teacher] kinds``
``teacher-scores``  the Teacher's scores of the test and twin streams
``student``         the distilled Student for one Teacher and one n_aug
``replay``          every method on the replayed stream and on its twin, the tau
                    sweep, the naive RLS baseline (arrays + metrics)

Teacher scores of training and augmented recordings are memoised by the content of
the scored array (``<cache>/scores/<teacher key>/``), so the augmentation ablation,
whose augmented copies are the first copies of the main run's, costs no new Teacher
pass. The report is rewritten every run (it is cheap).
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from detector.cache import StageCache, atomic_write_bytes, hash_array, source_hash
from detector.experiment import Stream
from detector.runconfig import RunConfig

Say = Callable[[str], None]


@dataclass
class StageTimer:
    """Seconds spent per stage, and whether it came from the cache."""

    entries: dict[str, dict[str, Any]] = field(default_factory=dict)

    def add(self, name: str, seconds: float, cached: bool) -> None:
        """Record one stage."""
        self.entries[name] = {"seconds": round(seconds, 2), "cached": cached}


@dataclass(frozen=True)
class Missions:
    """Recordings of one stage: paths in stream order, plus their names and faults."""

    key: str
    paths: tuple[Path, ...]
    names: tuple[str, ...]
    faults: tuple[str, ...]

    def load(self):
        """Read every recording (scenarios.recording.Recording)."""
        from scenarios.recording import Recording

        return [Recording.read(p) for p in self.paths]


class Pipeline:
    """The whole chain for one :class:`~detector.runconfig.RunConfig`.

    Parameters
    ----------
    cfg : RunConfig
        The validated configuration.
    out : path, optional
        Output directory for the report (default ``cfg.run.out``).
    cache : path, optional
        Cache directory (default ``cfg.run.cache``).
    say : callable, optional
        Receives one line per stage (progress for humans).
    progress : bool
        Show the stages' own progress bars.
    """

    def __init__(
        self,
        cfg: RunConfig,
        *,
        out: str | Path | None = None,
        cache: str | Path | None = None,
        say: Say | None = None,
        progress: bool = False,
    ) -> None:
        self.cfg = cfg
        self.out = Path(out or cfg.run.out)
        self.cache = StageCache(cache or cfg.run.cache)
        self.say = say or (lambda s: None)
        self.progress = progress
        self.timer = StageTimer()
        self._src: dict[tuple[str, ...], str] = {}

    # -- helpers ------------------------------------------------------------------------
    def src(self, *packages: str) -> str:
        """Source hash of ``packages`` (memoised for the run)."""
        if packages not in self._src:
            self._src[packages] = source_hash(*packages)
        return self._src[packages]

    def stage(
        self, stage: str, label: str, inputs: dict[str, Any], build: Callable[[Path], None]
    ) -> tuple[str, Path]:
        """Return the cached entry of ``stage`` for ``inputs``, building it if missing."""
        key = self.cache.key(stage, inputs)
        t0 = time.perf_counter()
        hit = self.cache.get(stage, key)
        if hit is not None:
            self.say(f"{label}: cached ({hit})")
            self.timer.add(label, time.perf_counter() - t0, True)
            return key, hit
        self.say(f"{label} ...")
        with self.cache.build(stage, key, inputs) as tmp:
            build(tmp)
        dt = time.perf_counter() - t0
        self.timer.add(label, dt, False)
        self.say(f"{label}: done in {dt:.1f} s")
        return key, self.cache.path(stage, key)

    # -- missions -----------------------------------------------------------------------
    def train_missions(self) -> Missions:
        """The nominal training missions (seeds drawn from the run seed)."""
        from scenarios.schema import load_scenario

        c = self.cfg
        scen = load_scenario(c.train.scenario).with_duration(c.train.duration_s)
        if len(scen.missions) != 1:
            raise ValueError(
                f"[train] scenario: {c.train.scenario!r} has {len(scen.missions)} missions; "
                "a training scenario has one (it is repeated with different seeds)"
            )
        # Training seeds from their own stream, so they never equal a test mission's seed.
        n_all = c.train.missions + c.train.calibration_missions
        seeds = [
            int(s)
            for s in np.random.SeedSequence([c.run.seed, 1]).generate_state(n_all, dtype=np.uint32)
        ]
        inputs = {
            "scenario": scen.raw,
            "duration_s": c.train.duration_s,
            "seeds": seeds,
            "src": self.src("sim", "scenarios"),
        }
        names = tuple(f"train-{i:02d}" for i in range(c.train.missions)) + tuple(
            f"calib-{i:02d}" for i in range(c.train.calibration_missions)
        )

        def build(tmp: Path) -> None:
            for name, seed in zip(names, seeds, strict=True):
                self.say(f"  simulating {name} ({c.train.duration_s:g} s, seed {seed})")
                scen.simulate(seed, progress=self.progress).write(tmp / f"{name}.parquet")

        key, path = self.stage("train-missions", "train + calibration missions", inputs, build)
        paths = tuple(path / f"{n}.parquet" for n in names)
        return Missions(key, paths, names, ("",) * len(names))

    def split_train(self, train: Missions) -> tuple[Missions, Missions | None]:
        """The missions to train on, and the held-out nominal ones that calibrate tau."""
        n = self.cfg.train.missions
        fit = Missions(train.key, train.paths[:n], train.names[:n], train.faults[:n])
        if len(train.paths) == n:
            return fit, None
        cal = Missions(train.key + "-cal", train.paths[n:], train.names[n:], train.faults[n:])
        return fit, cal

    def test_missions(self) -> tuple[Missions, Missions]:
        """The replayed fault missions and their twins, in scenario order."""
        from scenarios.schema import load_scenario

        c = self.cfg
        scen = load_scenario(c.test.scenario)
        if c.test.duration_s > 0:
            scen = scen.with_duration(c.test.duration_s)
        twin = scen.twin()
        names = tuple(m.name or f"mission-{i}" for i, m in enumerate(scen.missions))
        kinds = tuple("+".join(sorted({f.kind for f in m.faults})) for m in scen.missions)
        if not any(kinds):
            raise ValueError(f"[test] scenario: {c.test.scenario!r} has no fault to detect")
        inputs = {
            "scenario": scen.raw,
            "duration_s": c.test.duration_s,
            "seed": c.run.seed,
            "src": self.src("sim", "scenarios"),
        }

        def build(tmp: Path) -> None:
            for i, name in enumerate(names):
                self.say(f"  simulating {name} and its twin")
                scen.simulate(c.run.seed, i, progress=self.progress).write(
                    tmp / f"test-{i:02d}.parquet"
                )
                twin.simulate(c.run.seed, i, progress=self.progress).write(
                    tmp / f"twin-{i:02d}.parquet"
                )

        key, path = self.stage("test-missions", "test missions + twins", inputs, build)
        n = len(names)
        paths = tuple(path / f"test-{i:02d}.parquet" for i in range(n))
        faulty = Missions(key, paths, names, kinds)
        twins = Missions(
            key, tuple(path / f"twin-{i:02d}.parquet" for i in range(n)), names, ("",) * n
        )
        return faulty, twins

    # -- teacher ------------------------------------------------------------------------
    def teacher(self, kind: str, train: Missions, channels: Sequence[str]) -> tuple[str, Path]:
        """Fit (or find) the Teacher of ``kind`` on the training missions."""
        from models.teacher import make_teacher

        c = self.cfg
        opts = c.teacher_options(kind)
        inputs = {
            "kind": kind,
            "options": opts,
            "time_budget_s": c.teacher.time_budget_s,
            "train": train.key,
            "seed": c.run.seed,
            "src": self.src("models"),
        }

        def build(tmp: Path) -> None:
            series = [r.data for r in train.load()]
            t = make_teacher(kind, channels, **opts)
            t.fit(
                series,
                seed=c.run.seed,
                time_budget_s=c.teacher.time_budget_s,
                progress=self.progress,
            )
            t.save(tmp / "teacher")

        return self.stage("teacher", f"teacher {kind}: fit", inputs, build)

    def teacher_scores(
        self, kind: str, teacher_key: str, teacher_dir: Path, test: Missions, twins: Missions
    ) -> dict[str, np.ndarray]:
        """The Teacher's scores of each test mission and each twin, concatenated."""
        from models.teacher import load_teacher

        inputs = {"teacher": teacher_key, "test": test.key, "src": self.src("models")}

        def build(tmp: Path) -> None:
            t = load_teacher(teacher_dir / "teacher")
            faulty = np.concatenate([t.score(r.data) for r in test.load()])
            twin = np.concatenate([t.score(r.data) for r in twins.load()])
            _save_npz(tmp / "scores.npz", faulty=faulty, twin=twin)

        _, path = self.stage("teacher-scores", f"teacher {kind}: score test + twins", inputs, build)
        return _load_npz(path / "scores.npz")

    # -- student, naive baseline ----------------------------------------------------------
    def student(
        self, kind: str, teacher_key: str, teacher_dir: Path, train: Missions, n_aug: int
    ) -> tuple[str, Path]:
        """Distil the Teacher into a Student with ``n_aug`` copies; with the run's own
        ``n_aug`` the naive RLS baseline is fitted on the same corpus and targets."""
        from detector.baselines import NaiveRLSStudent, naive_to_arrays
        from models.distill import distill, pseudo_targets
        from models.student import StudentConfig
        from models.teacher import load_teacher

        c = self.cfg
        main = n_aug == c.n_aug
        inputs = {
            "teacher": teacher_key,
            "train": train.key,
            "n_aug": n_aug,
            "student": dataclasses.asdict(c.student),
            "seed": c.run.seed,
            "naive": main,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            memo = ScoreMemo(
                load_teacher(teacher_dir / "teacher"), self.cache.root / "scores" / teacher_key
            )
            series = [r.data for r in train.load()]
            cfg = StudentConfig(
                window=c.student.window, n_kernels=c.student.n_kernels, lam=c.student.lam
            )
            student, rep = distill(
                series, memo, n_aug=n_aug, config=cfg, seed=c.run.seed, progress=self.progress
            )
            student.save(tmp / "student.npz")
            info = dataclasses.asdict(rep)
            info["teacher_memo"] = {"hits": memo.hits, "misses": memo.misses}
            (tmp / "distill.json").write_text(json.dumps(info, indent=1, default=float))
            self.say(f"  {rep.summary()}")
            if main:
                # The very corpus distill scored (originals + copies, in call order).
                corpus = [x for x, _ in memo.calls]
                pairs = pseudo_targets(
                    [s for _, s in memo.calls],
                    rep.smooth,
                    score_transform=rep.score_transform,
                    max_weight=rep.max_weight,
                )
                naive = NaiveRLSStudent.fit(
                    corpus,
                    [y for y, _ in pairs],
                    [g for _, g in pairs],
                    channels=student.channels,
                    answer_to_target=student.answer_to_target,
                    lam=c.student.lam,
                    alpha=student.config.alpha,
                    beta=student.config.beta,
                    kappa=student.config.kappa,
                    nominal=series,
                )
                _save_npz(tmp / "naive.npz", **naive_to_arrays(naive))

        label = f"student ({kind} Teacher, n_aug = {n_aug}): distil"
        return self.stage("student", label, inputs, build)

    # -- replay ---------------------------------------------------------------------------
    def replay(
        self,
        kind: str,
        student_key: str,
        student_dir: Path,
        calib: Missions,
        test: Missions,
        stream: Stream,
        teacher_scores: dict[str, np.ndarray],
        sweep: bool = True,
    ) -> dict[str, Any]:
        """Every method on the replayed stream and its twin, the tau sweep (when
        ``sweep``; the Pareto front is drawn for the primary Teacher), metrics."""
        from threadpoolctl import threadpool_limits

        from detector.baselines import naive_from_arrays
        from detector.experiment import (
            evaluate_methods,
            replay_methods,
            tau_sweep,
            training_uncertainty,
        )
        from models.student import Student

        c = self.cfg
        inputs = {
            "student": student_key,
            "calibration": [*calib.names, calib.key],
            "test": test.key,
            "teacher_scores": hash_array(teacher_scores["faulty"]),
            "twin_scores": hash_array(teacher_scores["twin"]),
            "online": dataclasses.asdict(c.online),
            "every": c.eval.every,
            "seed": c.run.seed,
            "sweep": sweep,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            # Per-step RLS work (symv, syr, small blocks) is too small to share between
            # BLAS threads; on a busy 2-core machine threads make it ~10x slower.
            with threadpool_limits(1, user_api="blas"):
                replay_build(tmp)

        def replay_build(tmp: Path) -> None:
            student = Student.load(student_dir / "student.npz")
            naive = naive_from_arrays(_load_npz(student_dir / "naive.npz"), student.channels)
            on = c.online
            u_train = training_uncertainty(student, [r.data for r in calib.load()])
            ref = float(np.quantile(u_train, on.tau_quantile))
            tau = on.tau if on.tau is not None else on.tau_scale * ref
            if on.tau_sweep:
                taus, qs = list(on.tau_sweep), [None] * len(on.tau_sweep)
            else:
                qs = list(on.tau_sweep_scales)
                taus = [q * ref for q in qs]
            op_spec = {"name": on.operator}
            if on.operator == "late":
                op_spec["delay_s"] = on.operator_delay_s
            if on.operator == "noisy":
                op_spec["flip_prob"] = on.operator_flip_prob
            budget = (
                int(np.ceil(on.budget_factor * on.random_p * stream.n_steps))
                if on.budget_factor > 0
                else None
            )
            self.say(
                f"  tau = {tau:.4g} (uncertainty on {', '.join(calib.names)}: median "
                f"{np.median(u_train):.3g}, max {u_train.max():.3g})"
            )
            self.say("  features of the replayed stream and its twin")
            feats = student.stream_features(stream.data)
            twin_feats = student.stream_features(stream.twin)
            self.say("  replaying every method")
            faulty, twin = replay_methods(
                student,
                naive,
                feats,
                twin_feats,
                naive.features(stream.data),
                naive.features(stream.twin),
                stream.label,
                teacher_scores,
                tau=tau,
                random_p=c.online.random_p,
                seed=c.run.seed,
                operator=op_spec,
                budget=budget,
            )
            ev = evaluate_methods(
                stream.label, faulty, twin, stream.window, c.eval.every, stream.missions
            )
            if not sweep:
                taus, qs = [tau], [None if on.tau is not None else on.tau_scale]
            self.say(f"  tau sweep over {len(taus)} values")
            ev["tau_sweep"] = tau_sweep(
                student,
                feats,
                stream.label,
                stream.window,
                taus,
                seed=c.run.seed,
                operator=op_spec,
                scales=qs,
                budget=budget,
                known={float(tau): faulty["uncertainty"]},
            )
            ev["tau"], ev["random_p"] = tau, c.online.random_p
            ev["tau_rule"] = (
                "absolute"
                if on.tau is not None
                else f"{on.tau_scale:g} x the "
                + ("maximum" if on.tau_quantile == 1 else f"{on.tau_quantile:g}-quantile")
                + f" of the Student's uncertainty on {', '.join(calib.names)}"
            )
            ev["budget"] = budget
            ev["operator"] = op_spec
            ev["calibration_uncertainty"] = {
                "median": float(np.median(u_train)),
                "q99": float(np.quantile(u_train, 0.99)),
                "max": float(u_train.max()),
                "n": int(u_train.size),
            }
            ev["distill"] = json.loads((student_dir / "distill.json").read_text())
            (tmp / "metrics.json").write_text(json.dumps(ev, default=float))
            u = faulty["uncertainty"]
            _save_npz(
                tmp / "stream.npz",
                label=stream.label,
                score=u.score,
                static_score=faulty["static"].score,
                uncertainty=np.nan_to_num(u.uncertainty, nan=0.0),
                asked=u.asked,
                teacher_score=faulty["teacher"].score,
            )

        _, path = self.stage("replay", f"replay ({kind} Teacher)", inputs, build)
        res = json.loads((path / "metrics.json").read_text())
        res["_stream_npz"] = str(path / "stream.npz")
        return res

    def ablation(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        train: Missions,
        test: Missions,
        stream: Stream,
        teacher_vus: float,
        main: tuple[str, Path],
    ) -> list[dict[str, Any]]:
        """Static Student VUS-PR on the replayed stream for each n_aug of the ablation."""
        from detector.experiment import fill_warmup
        from detector.vus import vus_pr
        from models.student import Student

        rows = []
        for n in self.cfg.ablation.n_aug:
            key, path = (
                main
                if n == self.cfg.n_aug
                else self.student(kind, teacher_key, teacher_dir, train, n)
            )
            inputs = {"student": key, "test": test.key, "src": self.src("models", "detector")}

            def build(tmp: Path, path: Path = path) -> None:
                s = Student.load(path / "student.npz")
                score = fill_warmup(s.score(stream.data))
                v = vus_pr(stream.label, score, stream.window)
                (tmp / "vus.json").write_text(json.dumps({"vus_pr": v}))

            _, p = self.stage("ablation", f"ablation ({kind}, n_aug = {n}): score", inputs, build)
            v = json.loads((p / "vus.json").read_text())["vus_pr"]
            rows.append({"n_aug": n, "student": v, "teacher": teacher_vus})
        return rows

    # -- the whole chain ------------------------------------------------------------------
    def run(self) -> tuple[Path, dict[str, Any]]:
        """Run every stage and write the report; returns (report.md path, results)."""
        from detector.report import write_report

        t_start = time.perf_counter()
        c = self.cfg
        train, calib = self.split_train(self.train_missions())
        calib = calib or train
        test, twins = self.test_missions()
        stream = Stream.from_recordings(test.load(), twins.load(), test.names, test.faults)
        channels = stream.channels
        results: dict[str, Any] = {
            "name": c.name,
            "seed": c.run.seed,
            "config": c.to_dict(),
            "primary": c.teachers[0],
            "eval_every": c.eval.every,
            "teachers": {},
            "notes": [],
        }
        stream_arrays = None
        for kind in c.teachers:
            t_key, t_dir = self.teacher(kind, train, channels)
            t_scores = self.teacher_scores(kind, t_key, t_dir, test, twins)
            main = self.student(kind, t_key, t_dir, train, c.n_aug)
            res = self.replay(
                kind,
                main[0],
                main[1],
                calib,
                test,
                stream,
                t_scores,
                sweep=kind == c.teachers[0],
            )
            npz = Path(res.pop("_stream_npz"))
            if c.ablation.n_aug and kind in (c.ablation.teachers or c.teachers):
                res["ablation"] = self.ablation(
                    kind,
                    t_key,
                    t_dir,
                    train,
                    test,
                    stream,
                    res["methods"]["teacher"]["final"],
                    main,
                )
            results["teachers"][kind] = res
            if kind == c.teachers[0]:
                stream_arrays = _load_npz(npz)
        results["stream"] = stream.summary()
        results["curve_steps"] = results["teachers"][c.teachers[0]]["curve_steps"]
        results["timings"] = self.timer.entries
        results["seconds"] = round(time.perf_counter() - t_start, 1)
        self.say("writing the report")
        report = write_report(results, self.out, stream_arrays)
        return report, results


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


class ScoreMemo:
    """A Teacher whose scores are memoised on disk by the content of the scored array.

    Distillation scores the original and augmented training recordings; the copies
    do not depend on n_aug (copy i comes from the i-th seed child), so the ablation's
    distillations find their scores here.
    """

    def __init__(self, teacher: Any, directory: Path) -> None:
        self.teacher = teacher
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.hits = 0
        self.misses = 0
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []  # (x, score) in call order

    def __getattr__(self, name: str) -> Any:
        return getattr(self.teacher, name)

    def score(self, x: np.ndarray) -> np.ndarray:
        """The wrapped Teacher's score of ``x``, from disk when seen before."""
        path = self.directory / f"{hash_array(np.asarray(x))[:32]}.npy"
        if path.is_file():
            self.hits += 1
            s = np.load(path, allow_pickle=False)
        else:
            self.misses += 1
            s = np.asarray(self.teacher.score(x), dtype=np.float64)
            buf = io.BytesIO()
            np.save(buf, s)
            atomic_write_bytes(path, buf.getvalue())
        self.calls.append((np.asarray(x), s))
        return s


def results_json(path: Path) -> dict[str, Any]:
    """Read a run's results.json (OSError / ValueError naming the file)."""
    try:
        return json.loads(Path(path).read_text("utf-8"))
    except OSError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
