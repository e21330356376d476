"""``faultbed run``: missions -> Teacher -> distillation -> online replay -> report.

Each stage's outputs are cached in ``<cache>/<stage>/<key>/`` (see
:mod:`faultbed.detector.pipeline.cache`); the key hashes the stage's configuration, the keys of the
stages it reads and the source code it runs, so a rerun skips what is done and a
change anywhere upstream rebuilds exactly what depends on it. Stages:

``train-missions``  the nominal training and calibration missions (Parquet)
``fault-missions``  the test scenario's missions and their fault-free twins at one
                    seed (validation and test seeds alike)
``teacher``         one fitted Teacher per kind in ``[teacher] kinds``
``teacher-scores``  a Teacher's scores of one seed's missions and twins, mission by
                    mission (and of the calibration missions)
``physical-missions`` simulated copies of the training missions with physical faults
                    of kinds the test scenario does not hold (augmentation)
``student``         the distilled Student for one Teacher, one n_aug and, optionally,
                    the simulated copies
``augment-select``  each augmentation's static Student on the validation seeds: the
                    selection of the augmentation
``calibration``     tau's reference and the alarm thresholds, from the calibration
                    missions only
``validation``      each RLS variant's tau sweep on the validation seeds: the
                    selection of the variant and of tau
``seed-replay``     every method on one test seed's stream and its twins
``ablation``        the static Student of each n_aug on every test seed

The protocol (splits, seams, seeds and intervals, equal budgets) is described in
:mod:`faultbed.detector.evaluation.protocol` and docs/evaluation.md. Only the training missions
reach a
fit, only the calibration missions reach tau and the alarm thresholds, only the
validation seeds reach a selection; each is recorded in ``results.json``.

Teacher scores of training and augmented recordings are memoised by the content of
the scored array (``<cache>/scores/<teacher key>/``), so the augmentation ablation,
whose augmented copies are the first copies of the main run's, costs no new Teacher
pass. The report is rewritten every run (it is cheap).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.pipeline.cache import StageCache, hash_array, source_hash
from faultbed.detector.pipeline.config import RunConfig

from faultbed.checks import first_shared
from faultbed.files import write_bytes

Say = Callable[[str], None]


@dataclass
class StageTimer:
    """Seconds spent per stage, and whether it came from the cache."""

    entries: list[dict[str, Any]] = field(default_factory=list)

    def add(self, stage: str, label: str, seconds: float, cached: bool) -> None:
        """Record one stage run: its stage id, what it did, seconds, cache hit."""
        self.entries.append(
            {"stage": stage, "label": label, "seconds": round(seconds, 2), "cached": cached}
        )


@dataclass(frozen=True)
class Missions:
    """Recordings of one stage: paths in stream order, plus their names and faults."""

    key: str
    paths: tuple[Path, ...]
    names: tuple[str, ...]
    faults: tuple[str, ...]

    def load(self):
        """Read every recording (scenarios.recording.Recording)."""
        from faultbed.scenarios.recording import Recording

        return [Recording.read(p) for p in self.paths]


class Pipeline:
    """The whole chain for one :class:`~detector.pipeline.config.RunConfig`.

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
        #: which recordings reached which kind of code: "fit", "calibrate", "select",
        #: "test" (what the protocol test reads)
        self.access: dict[str, set[str]] = {
            k: set() for k in ("fit", "calibrate", "select", "test")
        }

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
            self.say(f"{label}: cached")
            self.timer.add(stage, label, time.perf_counter() - t0, True)
            return key, hit
        self.say(f"{label} ...")
        with self.cache.build(stage, key, inputs) as tmp:
            build(tmp)
        dt = time.perf_counter() - t0
        self.timer.add(stage, label, dt, False)
        self.say(f"{label}: done in {dt:.1f} s")
        return key, self.cache.path(stage, key)

    def _load(self, missions: Missions, use: str) -> list:
        self.access[use].update(str(p) for p in missions.paths)
        return missions.load()

    # -- missions -----------------------------------------------------------------------
    def train_missions(self) -> tuple[Missions, Missions]:
        """The nominal training missions and the held-out calibration ones."""
        from faultbed.scenarios.schema import load_scenario

        c = self.cfg
        scen = load_scenario(c.train.scenario).with_duration(c.train.duration_s)
        if len(scen.missions) != 1:
            raise ValueError(
                f"[train] scenario: {c.train.scenario!r} has {len(scen.missions)} missions; "
                "a training scenario has one (it is repeated with different seeds)"
            )
        seeds = c.split_seeds()
        names = tuple(f"train-{i:02d}" for i in range(c.train.missions)) + tuple(
            f"calib-{i:02d}" for i in range(c.train.calibration_missions)
        )
        all_seeds = seeds["train"] + seeds["calibration"]
        inputs = {
            "scenario": scen.raw,
            "duration_s": c.train.duration_s,
            "seeds": all_seeds,
            "src": self.src("sim", "scenarios"),
        }

        def build(tmp: Path) -> None:
            for name, seed in zip(names, all_seeds, strict=True):
                self.say(f"  simulating {name} ({c.train.duration_s:g} s, seed {seed})")
                scen.simulate(seed, progress=self.progress).write(tmp / f"{name}.parquet")

        key, path = self.stage("train-missions", "train + calibration missions", inputs, build)
        n = c.train.missions
        paths = tuple(path / f"{nm}.parquet" for nm in names)
        fit = Missions(key, paths[:n], names[:n], ("",) * n)
        cal = Missions(key + "-cal", paths[n:], names[n:], ("",) * (len(names) - n))
        return fit, cal

    def _test_scenario(self):
        from faultbed.scenarios.schema import load_scenario

        c = self.cfg
        scen = load_scenario(c.test.scenario)
        if c.test.duration_s > 0:
            scen = scen.with_duration(c.test.duration_s)
        return scen

    def simulator_seeds(self) -> dict[str, list[int]]:
        """The simulator seed of every mission of every split (checked disjoint)."""
        from faultbed.scenarios.schema import load_scenario

        c = self.cfg
        seeds = c.split_seeds()
        train = load_scenario(c.train.scenario)
        test = self._test_scenario()
        out = {
            "train": [m.seed(s) for s in seeds["train"] for m in train.missions],
            "calibration": [m.seed(s) for s in seeds["calibration"] for m in train.missions],
            "validation": [m.seed(s) for s in seeds["validation"] for m in test.missions],
            "test": [m.seed(s) for s in seeds["test"] for m in test.missions],
        }
        shared = first_shared(out)
        if shared:
            a, b, seed = shared
            raise ValueError(
                f"[splits] {a} and {b} missions share simulator seed {seed}: "
                "move one split's first seed further away"
            )
        return out

    def fault_missions(self, seed: int, split: str) -> tuple[Missions, Missions]:
        """The test scenario's missions and their twins at ``seed``."""
        c = self.cfg
        scen = self._test_scenario()
        twin = scen.twin()
        names = tuple(m.name or f"mission-{i}" for i, m in enumerate(scen.missions))
        kinds = tuple("+".join(sorted({f.kind for f in m.faults})) for m in scen.missions)
        if not any(kinds):
            raise ValueError(f"[test] scenario: {c.test.scenario!r} has no fault to detect")
        inputs = {
            "scenario": scen.raw,
            "duration_s": c.test.duration_s,
            "seed": seed,
            "src": self.src("sim", "scenarios"),
        }

        def build(tmp: Path) -> None:
            for i, name in enumerate(names):
                self.say(f"  simulating {name} and its twin (seed {seed})")
                scen.simulate(seed, i, progress=self.progress).write(tmp / f"test-{i:02d}.parquet")
                twin.simulate(seed, i, progress=self.progress).write(tmp / f"twin-{i:02d}.parquet")

        key, path = self.stage("fault-missions", f"{split} missions, seed {seed}", inputs, build)
        n = len(names)
        faulty = Missions(
            key, tuple(path / f"test-{i:02d}.parquet" for i in range(n)), names, kinds
        )
        twins = Missions(
            key + "-twin", tuple(path / f"twin-{i:02d}.parquet" for i in range(n)), names, ("",) * n
        )
        return faulty, twins

    def seed_stream(self, faulty: Missions, twins: Missions, use: str):
        """A :class:`~detector.evaluation.protocol.SeedStream` of one seed's missions."""
        from faultbed.detector.evaluation.streams import SeedStream

        return SeedStream.from_recordings(
            self._load(faulty, use), self._load(twins, use), faulty.names, faulty.faults
        )

    def _static_on_validation(self, student: Any, vals: Sequence, teacher_scores: Sequence):
        """Per validation seed: its stream, scored mask, static scores and Teacher scores."""
        from faultbed.detector.evaluation.protocol import static_scores, student_features

        for (_, faulty, twins), tsc in zip(vals, teacher_scores, strict=True):
            st = self.seed_stream(faulty, twins, "select")
            sc = st.scored(student.config.window)
            yield st, sc, static_scores(student, student_features(student, st)), tsc

    # -- teacher ------------------------------------------------------------------------
    def teacher(self, kind: str, train: Missions, channels: Sequence[str]) -> tuple[str, Path]:
        """Fit (or find) the Teacher of ``kind`` on the training missions."""
        from faultbed.models.teacher import make_teacher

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
            series = [r.data for r in self._load(train, "fit")]
            t = make_teacher(kind, channels, **opts)
            t.fit(
                series,
                seed=c.run.seed,
                time_budget_s=c.teacher.time_budget_s,
                progress=self.progress,
            )
            fit = getattr(t, "fit_summary", None) or {}
            if fit.get("stopped") == "budget":
                # a fit cut by the clock depends on the machine and its load
                self.say(
                    f"  warning: the {kind} Teacher stopped on [teacher] time_budget_s = "
                    f"{c.teacher.time_budget_s:g} s after {fit.get('steps')} steps, before its "
                    "max_steps: this run will not reproduce on a slower or busier machine"
                )
            t.save(tmp / "teacher")

        return self.stage("teacher", f"teacher {kind}: fit", inputs, build)

    def teacher_scores(
        self, kind: str, teacher_key: str, teacher_dir: Path, missions: Missions, use: str
    ) -> np.ndarray:
        """The Teacher's scores of ``missions``, mission by mission, concatenated."""
        from faultbed.models.teacher import load_teacher

        inputs = {"teacher": teacher_key, "missions": missions.key, "src": self.src("models")}

        def build(tmp: Path) -> None:
            t = load_teacher(teacher_dir / "teacher")
            s = np.concatenate([t.score(r.data) for r in self._load(missions, use)])
            _save_npz(tmp / "scores.npz", score=s)

        split = {"calibrate": "calibration", "select": "validation"}.get(use, use)
        what = f"{split} {'twins' if missions.key.endswith('-twin') else 'missions'}"
        _, path = self.stage(
            "teacher-scores", f"teacher {kind}: score {len(missions.paths)} {what}", inputs, build
        )
        self.access[use].update(str(p) for p in missions.paths)
        return _load_npz(path / "scores.npz")["score"]

    # -- student, naive baseline ----------------------------------------------------------
    def physical_missions(self, train: Missions) -> Missions:
        """Simulated copies of each training mission with physical faults of kinds the
        test scenario does not hold (:mod:`faultbed.scenarios.augment`)."""
        from faultbed.scenarios.augment import physical_copies
        from faultbed.scenarios.schema import load_scenario

        c = self.cfg
        n = c.augment.n_physical
        scen = load_scenario(c.train.scenario).with_duration(c.train.duration_s)
        test = self._test_scenario()
        exclude = sorted({f.kind for m in test.missions for f in m.faults})
        seeds = c.split_seeds()["train"]
        inputs = {
            "train": train.key,
            "n": n,
            "exclude": exclude,
            "seed": c.run.seed,
            "src": self.src("sim", "scenarios"),
        }
        names = tuple(f"{m}-phys-{j:02d}" for m in train.names for j in range(n))

        def build(tmp: Path) -> None:
            for i, (name, seed) in enumerate(zip(train.names, seeds, strict=True)):
                self.say(f"  {n} simulated copies of {name} (faults other than {exclude})")
                draw = int(np.random.SeedSequence([c.run.seed, 7, i]).generate_state(1)[0])
                recs = physical_copies(scen, seed, n, seed=draw, exclude_kinds=exclude)
                for j, r in enumerate(recs):
                    r.write(tmp / f"{name}-phys-{j:02d}.parquet")

        key, path = self.stage("physical-missions", "simulation-driven copies", inputs, build)
        return Missions(
            key, tuple(path / f"{nm}.parquet" for nm in names), names, ("",) * len(names)
        )

    def student(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        train: Missions,
        n_aug: int,
        physical: Missions | None = None,
        naive: bool = False,
    ) -> tuple[str, Path]:
        """Distil the Teacher into a Student with ``n_aug`` statistical copies and the
        ``physical`` simulated ones; with ``naive`` the naive RLS baseline is fitted on
        the same corpus and targets."""
        from faultbed.detector.evaluation.baselines import NaiveRLSStudent, naive_to_arrays
        from faultbed.models.distill import distill, pseudo_targets
        from faultbed.models.student import StudentConfig
        from faultbed.models.teacher import load_teacher

        c = self.cfg
        main = naive
        inputs = {
            "teacher": teacher_key,
            "train": train.key,
            "n_aug": n_aug,
            "physical": None if physical is None else physical.key,
            "student": dataclasses.asdict(c.student),
            "seed": c.run.seed,
            "naive": main,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            memo = ScoreMemo(
                load_teacher(teacher_dir / "teacher"), self.cache.root / "scores" / teacher_key
            )
            series = [r.data for r in self._load(train, "fit")]
            extra = [] if physical is None else [r.data for r in self._load(physical, "fit")]
            cfg = StudentConfig(
                window=c.student.window, n_kernels=c.student.n_kernels, lam=c.student.lam
            )
            student, rep = distill(
                series,
                memo,
                n_aug=n_aug,
                config=cfg,
                seed=c.run.seed,
                extra=extra,
                max_weight=math.exp(c.student.max_log_weight),
                progress=self.progress,
            )
            student.save(tmp / "student.npz")
            info = dataclasses.asdict(rep)
            info["teacher_memo"] = {"hits": memo.hits, "misses": memo.misses}
            (tmp / "distill.json").write_text(json.dumps(info, indent=1, default=float))
            self.say(f"  {rep.summary()}")
            if main:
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

        what = f"n_aug = {n_aug}" + (f", {len(physical.paths)} simulated" if physical else "")
        label = f"student ({kind} Teacher, {what}): distil"
        return self.stage("student", label, inputs, build)

    # -- calibration, validation, test ----------------------------------------------------
    def calibration(
        self, student_key: str, student_dir: Path, calib: Missions, teacher_calib: np.ndarray
    ) -> dict[str, Any]:
        """Tau's reference (the Student's uncertainty on the calibration missions) and
        every method's alarm threshold, from the calibration missions only."""
        from faultbed.detector.evaluation.baselines import naive_from_arrays
        from faultbed.detector.evaluation.protocol import (
            ALARM_QUANTILE,
            static_scores,
            training_uncertainty,
        )
        from faultbed.models.student import Student

        inputs = {
            "student": student_key,
            "calibration": calib.key,
            "teacher": hash_array(teacher_calib),
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            student = Student.load(student_dir / "student.npz")
            naive = naive_from_arrays(_load_npz(student_dir / "naive.npz"), student.channels)
            series = [r.data for r in self._load(calib, "calibrate")]
            u = training_uncertainty(student, series)
            st = np.concatenate(
                [static_scores(student, student.stream_features(x)) for x in series]
            )
            nv = np.concatenate([static_scores(naive, naive.features(x)) for x in series])
            q = ALARM_QUANTILE
            info = {
                "uncertainty": {
                    "median": float(np.median(u)),
                    "q99": float(np.quantile(u, 0.99)),
                    "max": float(u.max()),
                    "n": int(u.size),
                    "quantile": float(np.quantile(u, self.cfg.online.tau_quantile)),
                },
                "thresholds": {
                    "teacher": float(np.quantile(teacher_calib[np.isfinite(teacher_calib)], q)),
                    "student": float(np.nanquantile(st, q)),
                    "naive": float(np.nanquantile(nv, q)),
                },
                "missions": list(calib.names),
            }
            (tmp / "calibration.json").write_text(json.dumps(info))

        _, path = self.stage(
            "calibration", "calibration (tau reference, alarm thresholds)", inputs, build
        )
        self.access["calibrate"].update(str(p) for p in calib.paths)
        return json.loads((path / "calibration.json").read_text())

    def augmentation(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        train: Missions,
        vals: list[tuple[int, Missions, Missions]],
        val_teacher: list[np.ndarray],
    ) -> tuple[tuple[str, Path], dict[str, Any]]:
        """The Student of the chosen augmentation, and the comparison that chose it.

        Candidates: ``statistical`` (n_aug copies of injected spikes, cutoffs, drifts
        and noise), ``physical`` (n_physical simulated copies with physical faults of
        other kinds than the test's) and ``both``. With ``kind = "select"`` the one
        whose static Student has the best mean VUS-PR on the validation seeds is kept.
        """
        from faultbed.detector.evaluation.protocol import spearman
        from faultbed.detector.evaluation.vus import vus_pr
        from faultbed.models.distill import ranking_agreement
        from faultbed.models.student import Student

        c = self.cfg
        choice = c.augment.kind
        physical = self.physical_missions(train) if c.augment.n_physical else None
        want = ["statistical", "physical", "both"] if choice == "select" else [choice]
        if physical is None:
            if choice in ("physical", "both"):
                raise ValueError(f"[augment] kind = {choice!r} needs n_physical >= 1")
            want = ["statistical"]
        spec = {
            "statistical": (c.n_aug, None),
            "physical": (0, physical),
            "both": (c.n_aug, physical),
        }
        students = {
            a: self.student(kind, teacher_key, teacher_dir, train, *spec[a], naive=True)
            for a in want
        }
        table: dict[str, Any] = {}
        if len(want) > 1:
            for a, (key, path) in students.items():
                inputs = {
                    "student": key,
                    "vals": [m.key for _, m, _ in vals],
                    "teacher": [hash_array(t) for t in val_teacher],
                }

                def build(tmp: Path, path: Path = path) -> None:
                    s = Student.load(path / "student.npz")
                    vus, rho, rank = [], [], []
                    for st, sc, f, tsc in self._static_on_validation(s, vals, val_teacher):
                        vus.append(vus_pr(st.label[sc], f[sc], st.window))
                        rho.append(spearman(f[sc], tsc[sc]))
                        rank.append(ranking_agreement(f[sc], tsc[sc], st.label[sc]))
                    d = json.loads((path / "distill.json").read_text())
                    out = {
                        "vus_pr": vus,
                        "spearman_heldout": rho,
                        "ranking": rank,
                        "spearman_augmented": d.get("heldout_spearman"),
                    }
                    (tmp / "augment.json").write_text(json.dumps(out, default=float))

                _, p = self.stage("augment-select", f"augmentation {a}: validation", inputs, build)
                table[a] = json.loads((p / "augment.json").read_text())
                table[a]["mean"] = float(np.mean(table[a]["vus_pr"]))
            chosen = max(want, key=lambda a: table[a]["mean"])
            why = "best mean static-Student VUS-PR on the validation seeds"
        else:
            chosen, why = want[0], "fixed in the configuration"
        return students[chosen], {"chosen": chosen, "why": why, "candidates": table}

    def operator_spec(self) -> dict[str, Any]:
        """The simulated operator of every replay."""
        on = self.cfg.online
        op: dict[str, Any] = {"name": on.operator}
        if on.operator == "late":
            op["delay_s"] = on.operator_delay_s
        if on.operator == "noisy":
            op["flip_prob"] = on.operator_flip_prob
        return op

    def tau_grid(self, ref: float) -> list[tuple[float, float]]:
        """(scale, tau) of the sweep: absolute taus (scale NaN) or scales x ``ref``."""
        on = self.cfg.online
        if on.tau_sweep:
            return [(float("nan"), float(t)) for t in on.tau_sweep]
        return [(float(q), float(q) * ref) for q in on.tau_sweep_scales]

    def validation(
        self,
        student_key: str,
        student_dir: Path,
        streams: list[tuple[int, Missions, Missions]],
        ref: float,
    ) -> dict[str, Any]:
        """Each variant's tau sweep on the validation seeds, and what it selects.

        The selection rule, fixed before any test seed is seen: the budget ``B`` is
        what random feedback at ``random_p`` is answered on a validation stream; the
        variant is the one with the best VUS-PR reachable with at most ``B`` answers
        along its front (mean over validation seeds), and each variant's tau scale is
        the sweep point with the best mean VUS-PR among those whose mean answers stay
        within ``B`` (the fewest answers when none does).
        """
        from faultbed.detector.evaluation.protocol import best_within, validate_seed
        from faultbed.models.rls import VARIANTS
        from faultbed.models.student import Student

        c = self.cfg
        grid = self.tau_grid(ref)
        inputs = {
            "student": student_key,
            "seeds": [m.key for _, m, _ in streams],
            "grid": grid,
            "operator": self.operator_spec(),
            "seed": c.run.seed,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            from threadpoolctl import threadpool_limits

            student = Student.load(student_dir / "student.npz")
            rows = []
            with threadpool_limits(1, user_api="blas"):
                for seed, faulty, twins in streams:
                    self.say(
                        f"  validation seed {seed}: {len(VARIANTS)} variants x {len(grid)} tau"
                    )
                    st = self.seed_stream(faulty, twins, "select")
                    rows.append(
                        validate_seed(
                            st,
                            student,
                            variants=VARIANTS,
                            sweep=grid,
                            operator=self.operator_spec(),
                            seed=c.run.seed,
                        )
                    )
            (tmp / "validation.json").write_text(json.dumps(rows))

        _, path = self.stage("validation", "validation: RLS variants x tau sweep", inputs, build)
        for _, m, t in streams:
            self.access["select"].update(str(p) for p in (*m.paths, *t.paths))
        rows = json.loads((path / "validation.json").read_text())
        budget = float(np.mean([round(c.online.random_p * r["n_scored"]) for r in rows]))
        per_variant: dict[str, Any] = {}
        for v in VARIANTS:
            pts = np.array([[p[1] for p in r["fronts"][v]] for r in rows], float)  # answers
            vus = np.array([[p[2] for p in r["fronts"][v]] for r in rows], float)
            scales = [p[0] for p in rows[0]["fronts"][v]]
            best = [
                best_within([(0, r["static"]), *[(p[1], p[2]) for p in r["fronts"][v]]], budget)
                for r in rows
            ]
            mean_n, mean_v = pts.mean(axis=0), vus.mean(axis=0)
            within = np.flatnonzero(mean_n <= budget)
            pick = int(within[np.argmax(mean_v[within])]) if within.size else int(np.argmin(mean_n))
            per_variant[v] = {
                "score_at_budget": float(np.mean(best)),
                "tau_index": pick,
                "scale": scales[pick],
                "tau": grid[pick][1],
                "front": [
                    {"scale": scales[i], "answered": float(mean_n[i]), "vus_pr": float(mean_v[i])}
                    for i in range(len(scales))
                ],
            }
        if c.online.variant == "select":
            chosen = max(VARIANTS, key=lambda v: per_variant[v]["score_at_budget"])
            why = (
                f"best validation VUS-PR reachable with at most {budget:.0f} answers "
                f"(random feedback's at p = {c.online.random_p:g})"
            )
        else:
            chosen, why = c.online.variant, "fixed in the configuration"
        return {
            "budget": budget,
            "variants": per_variant,
            "chosen": chosen,
            "why": why,
            "static": [r["static"] for r in rows],
            "seeds": [s for s, _, _ in streams],
        }

    def seed_replays(
        self,
        student_key: str,
        student_dir: Path,
        jobs: list[dict[str, Any]],
    ) -> list[dict[str, Any]]:
        """Every method on each test seed (cached per seed; misses run in parallel)."""
        todo, keys = [], []
        for job in jobs:
            inputs = {k: v for k, v in job.items() if k not in ("paths", "teacher_npz")}
            inputs["student"] = student_key
            inputs["src"] = self.src("models", "detector", "scenarios")
            key = self.cache.key("seed-replay", inputs)
            keys.append((key, inputs))
            if self.cache.get("seed-replay", key) is None:
                todo.append(job)
        by_seed = {job["seed"]: (job, inputs) for job, (_, inputs) in zip(jobs, keys, strict=True)}

        def store(seed: int, res: dict[str, Any]) -> None:
            # Into the cache as soon as a seed is done: a crash loses no finished seed.
            _, inputs = by_seed[seed]

            def build(tmp: Path) -> None:
                arrays = res.pop("arrays", None)
                (tmp / "seed.json").write_text(json.dumps(res, default=float))
                if arrays is not None:
                    _save_npz(tmp / "stream.npz", **arrays)

            self.stage("seed-replay", f"test seed {seed}", inputs, build)

        if todo:
            n = min(self.cfg.run.jobs, len(todo))
            self.say(f"test replays: {len(todo)} seeds on {n} process(es)")
            t0 = time.perf_counter()
            args = [(str(student_dir), job) for job in todo]
            if n > 1:
                from faultbed.detector.processes import pool_map

                # Workers stop at once with a Ctrl-C or SIGTERM, and die with the parent.
                for seed, res in pool_map(_seed_job, args, n, context="spawn"):
                    store(seed, res)
            else:
                for a in args:
                    store(*_seed_job(a))
            self.timer.add(
                "seed-replay", "test replays (all seeds)", time.perf_counter() - t0, False
            )
        out = []
        for _, inputs in by_seed.values():
            path = self.cache.get("seed-replay", self.cache.key("seed-replay", inputs))
            if path is None:
                raise RuntimeError("a test seed's replay is missing from the cache")
            r = json.loads((path / "seed.json").read_text())
            if (path / "stream.npz").is_file():
                r["_stream_npz"] = str(path / "stream.npz")
            out.append(r)
        for job in jobs:
            self.access["test"].update(job["paths"])
        return out

    def ablation(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        train: Missions,
        tests: list[tuple[int, Missions, Missions]],
        vals: list[tuple[int, Missions, Missions]],
        val_teacher: list[np.ndarray],
    ) -> list[dict[str, Any]]:
        """Static Student of each n_aug on every test seed, and its rank correlation
        with the Teacher on the validation seeds' (unaugmented, held-out) windows."""
        from faultbed.detector.evaluation.protocol import spearman, static_scores, student_features
        from faultbed.models.student import Student

        rows = []
        for n in self.cfg.ablation.n_aug:
            key, path = self.student(
                kind, teacher_key, teacher_dir, train, n, naive=n == self.cfg.n_aug
            )
            inputs = {
                "student": key,
                "tests": [m.key for _, m, _ in tests],
                "vals": [m.key for _, m, _ in vals],
                "src": self.src("models", "detector"),
            }

            def build(tmp: Path, path: Path = path) -> None:
                from faultbed.detector.evaluation.vus import vus_pr

                s = Student.load(path / "student.npz")
                vus, vus_m, rho = [], [], []
                for _, faulty, twins in tests:
                    st = self.seed_stream(faulty, twins, "test")
                    sc = st.scored(s.config.window)
                    f = static_scores(s, student_features(s, st))
                    vus.append(vus_pr(st.label[sc], f[sc], st.window))
                    per = []
                    for sp in st.missions:
                        m = np.zeros(st.n_steps, bool)
                        m[sp.start : sp.end] = True
                        m &= sc
                        per.append(vus_pr(st.label[m], f[m], st.window, undefined="nan"))
                    vus_m.append(float(np.nanmean(per)))
                for _, sc, f, tsc in self._static_on_validation(s, vals, val_teacher):
                    rho.append(spearman(f[sc], tsc[sc]))
                d = json.loads((path / "distill.json").read_text())
                info = {
                    "vus_pr": vus,
                    "mission_mean": vus_m,
                    "spearman_heldout": rho,
                    "spearman_augmented": d.get("heldout_spearman"),
                }
                (tmp / "ablation.json").write_text(json.dumps(info, default=float))

            _, p = self.stage("ablation", f"ablation ({kind}, n_aug = {n})", inputs, build)
            info = json.loads((p / "ablation.json").read_text())
            rows.append({"n_aug": n, **info})
        return rows

    # -- the whole chain ------------------------------------------------------------------
    def run(self) -> tuple[Path, dict[str, Any]]:
        """Run every stage and write the report; returns (report.md path, results)."""
        from faultbed.detector.evaluation.report import write_report
        from faultbed.detector.evaluation.summary import summarise

        t_start = time.perf_counter()
        c = self.cfg
        sim_seeds = self.simulator_seeds()
        train, calib = self.train_missions()
        if not calib.paths:
            raise ValueError(
                "[train] calibration_missions: at least one is needed (tau and alarms)"
            )
        seeds = c.split_seeds()
        vals = [(s, *self.fault_missions(s, "validation")) for s in seeds["validation"]]
        tests = [(s, *self.fault_missions(s, "test")) for s in seeds["test"]]
        channels = tuple(train.load()[0].channels)
        results: dict[str, Any] = {
            "name": c.name,
            "seed": c.run.seed,
            "config": c.to_dict(),
            "splits": {"seeds": seeds, "simulator_seeds": sim_seeds},
            "primary": c.teachers[0],
            "eval_every": c.eval.every,
            "operator": self.operator_spec(),
            "teachers": {},
        }
        stream_arrays = None
        for kind in c.teachers:
            t_key, t_dir = self.teacher(kind, train, channels)
            t_calib = self.teacher_scores(kind, t_key, t_dir, calib, "calibrate")
            val_t = [self.teacher_scores(kind, t_key, t_dir, m, "select") for _, m, _ in vals]
            main, aug = self.augmentation(kind, t_key, t_dir, train, vals, val_t)
            cal = self.calibration(main[0], main[1], calib, t_calib)
            ref = cal["uncertainty"]["quantile"]
            val = self.validation(main[0], main[1], vals, ref)
            chosen = val["chosen"]
            taus = {
                v: (c.online.tau if c.online.tau is not None else info["tau"])
                for v, info in val["variants"].items()
            }
            sweep = self.tau_grid(ref)
            jobs = []
            for i, (s, faulty, twins) in enumerate(tests):
                tf = self.teacher_scores(kind, t_key, t_dir, faulty, "test")
                tt = self.teacher_scores(kind, t_key, t_dir, twins, "test")
                npz = self.cache.root / "tmp-teacher" / f"{t_key[:16]}-{faulty.key[:16]}.npz"
                npz.parent.mkdir(parents=True, exist_ok=True)
                _save_npz(npz, faulty=tf, twin=tt)
                jobs.append(
                    {
                        "seed": s,
                        "missions": faulty.key,
                        "teacher": hash_array(np.r_[tf, tt]),
                        "variant": chosen,
                        "taus": taus,
                        "sweep": sweep,
                        "random_p": c.online.random_p,
                        "p_sweep": list(c.online.random_p_sweep),
                        "operator": self.operator_spec(),
                        "thresholds": cal["thresholds"],
                        "run_seed": c.run.seed,
                        "every": c.eval.every,
                        "keep_arrays": i == 0 and kind == c.teachers[0],
                        "paths": [str(p) for p in (*faulty.paths, *twins.paths)],
                        "names": list(faulty.names),
                        "kinds": list(faulty.faults),
                        "teacher_npz": str(npz),
                    }
                )
            per_seed = self.seed_replays(main[0], main[1], jobs)
            res: dict[str, Any] = {
                "calibration": cal,
                "validation": val,
                "augmentation": aug,
                "variant": chosen,
                "taus": taus,
                "per_seed": per_seed,
                "test_seeds": seeds["test"],
            }
            if c.ablation.n_aug and kind in (c.ablation.teachers or c.teachers):
                res["ablation"] = self.ablation(kind, t_key, t_dir, train, tests, vals, val_t)
            npz = per_seed[0].pop("_stream_npz", None)
            for r in per_seed:
                r.pop("_stream_npz", None)
            res["summary"] = summarise(res, c)
            results["teachers"][kind] = res
            if kind == c.teachers[0] and npz:
                stream_arrays = _load_npz(Path(npz))
        results["timings"] = self.timer.entries
        results["seconds"] = round(time.perf_counter() - t_start, 1)
        self.say("writing the report")
        report = write_report(results, self.out, stream_arrays)
        return report, results


def _seed_job(arg: tuple[str, dict[str, Any]]) -> tuple[int, dict[str, Any]]:
    """One test seed's replays, with its seed (runs in a worker process; BLAS on one
    thread)."""
    from faultbed.detector.evaluation.baselines import naive_from_arrays
    from faultbed.detector.evaluation.protocol import run_seed
    from faultbed.detector.evaluation.streams import SeedStream
    from faultbed.models.student import Student
    from faultbed.scenarios.recording import Recording
    from threadpoolctl import threadpool_limits

    student_dir, job = arg
    with threadpool_limits(1, user_api="blas"):
        student = Student.load(Path(student_dir) / "student.npz")
        naive = naive_from_arrays(_load_npz(Path(student_dir) / "naive.npz"), student.channels)
        recs = [Recording.read(p) for p in job["paths"]]
        n = len(recs) // 2
        stream = SeedStream.from_recordings(recs[:n], recs[n:], job["names"], job["kinds"])
        teacher = _load_npz(Path(job["teacher_npz"]))
        return job["seed"], run_seed(
            stream,
            student,
            naive,
            teacher,
            variant=job["variant"],
            taus=job["taus"],
            sweep=[tuple(x) for x in job["sweep"]],
            random_p=job["random_p"],
            p_sweep=job["p_sweep"],
            operator=job["operator"],
            thresholds=job["thresholds"],
            seed=job["run_seed"],
            every=job["every"],
            keep_arrays=job["keep_arrays"],
        )


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes(path, buf.getvalue())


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
            write_bytes(path, buf.getvalue())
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
