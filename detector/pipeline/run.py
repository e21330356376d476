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
from collections.abc import Callable, Iterator, Mapping, Sequence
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
        #: "test", "shift" (what the protocol test reads)
        self.access: dict[str, set[str]] = {
            k: set() for k in ("fit", "calibrate", "select", "test", "shift")
        }
        self._workers: Any = None  # processes.Workers, started by the first _map

    def close(self) -> None:
        """Stop the worker processes (:meth:`run` does it; stages called one by one
        keep theirs until this, or until the interpreter exits)."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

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

    def _map(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any], ordered: bool = True
    ) -> Iterator[Any]:
        """``fn`` over ``tasks`` in ``[run] jobs`` worker processes when there are
        several (in this process otherwise); results in task order, or as they come
        without ``ordered``. ``fn`` is a module-level function that pins BLAS to one
        thread itself, so its result does not depend on where it ran."""
        tasks = list(tasks)
        n = min(self.cfg.run.jobs, len(tasks))
        if n <= 1:
            return map(fn, tasks)
        from faultbed.detector.processes import Workers

        # One set of workers for every stage: each start costs about a second of
        # imports. They stop at once with a Ctrl-C or SIGTERM, and die with the parent.
        if self._workers is None:
            self._workers = Workers(self.cfg.run.jobs, context="spawn")
        return self._workers.map(fn, tasks, ordered=ordered)

    def _scratch_npz(self, name: str, **arrays: np.ndarray) -> Path:
        """``arrays`` into ``<cache>/tmp-teacher/<name>.npz``, for worker processes."""
        path = self.cache.root / "tmp-teacher" / f"{name}.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        _save_npz(path, **arrays)
        return path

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
        shifted = self._shift_scenario()[0]
        out = {
            "train": [m.seed(s) for s in seeds["train"] for m in train.missions],
            "calibration": [m.seed(s) for s in seeds["calibration"] for m in train.missions],
            "validation": [m.seed(s) for s in seeds["validation"] for m in test.missions],
            "test": [m.seed(s) for s in seeds["test"] for m in test.missions],
            "shift": [m.seed(s) for s in seeds["shift"] for m in shifted.missions],
        }
        shared = first_shared(out)
        if shared:
            a, b, seed = shared
            raise ValueError(
                f"[splits] {a} and {b} missions share simulator seed {seed}: "
                "move one split's first seed further away"
            )
        return out

    def _shift_scenario(self) -> tuple[Any, list[int]]:
        """The test scenario cut to its first ``[shift] per_kind`` missions of each fault
        kind, at ``[shift] duration_s``, and those missions' indices in the whole
        scenario (the simulation job reloads it and picks its mission by index)."""
        import dataclasses

        from faultbed.scenarios.schema import load_scenario

        sh = self.cfg.shift
        scen = load_scenario(self.cfg.test.scenario)
        if sh.duration_s > 0:
            scen = scen.with_duration(sh.duration_s)
        index = list(range(len(scen.missions)))
        if sh.per_kind:
            seen: dict[str, int] = {}
            index = []
            for i, m in enumerate(scen.missions):
                kind = "+".join(sorted({f.kind for f in m.faults}))
                seen[kind] = seen.get(kind, 0) + 1
                if seen[kind] <= sh.per_kind:
                    index.append(i)
            scen = dataclasses.replace(scen, missions=tuple(scen.missions[i] for i in index))
        return scen, index

    def shift_missions(
        self, condition: str, fields: Mapping[str, Any], seed: int
    ) -> tuple[Missions, Missions]:
        """The ``[shift]`` missions and their twins at ``seed`` under ``condition``."""
        c = self.cfg
        scen, index = self._shift_scenario()
        scen = scen.with_conditions(fields, f"[shift] conditions.{condition}")
        names = tuple(m.name or f"mission-{i}" for i, m in enumerate(scen.missions))
        kinds = tuple("+".join(sorted({f.kind for f in m.faults})) for m in scen.missions)
        inputs = {
            "scenario": scen.raw,
            "missions": index,
            "duration_s": c.shift.duration_s,
            "seed": seed,
            "src": self.src("sim", "scenarios"),
        }
        label = f"shift {condition} missions, seed {seed}"
        return self._mission_pairs(
            "shift-missions", label, inputs, names, kinds, c.shift.duration_s, index, fields
        )

    def shift_axis(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        student: tuple[str, Path],
        thresholds: Mapping[str, float],
        adaptive: Mapping[str, Any] | None = None,
    ) -> dict[str, Any] | None:
        """The Teacher, its static Student and (with ``adaptive``: the RLS ``variant``,
        its ``tau``, the ``operator`` and the run's ``seed``) its adaptive Student under
        uncertainty feedback on every ``[shift]`` condition and seed
        (:mod:`faultbed.detector.evaluation.shift`); None without conditions."""
        from faultbed.detector.evaluation.shift import summarise_shift

        c = self.cfg
        conditions = c.shift.fields()
        if not conditions:
            return None
        seeds = c.split_seeds()["shift"]
        jobs, inputs_rows = [], []
        for seed in seeds:
            for cond, fields in conditions.items():
                faulty, twins = self.shift_missions(cond, fields, seed)
                tf = self.teacher_scores(kind, teacher_key, teacher_dir, faulty, "shift")
                tt = self.teacher_scores(kind, teacher_key, teacher_dir, twins, "shift")
                npz = self._scratch_npz(f"{teacher_key[:16]}-{faulty.key[:16]}", faulty=tf, twin=tt)
                jobs.append(
                    (
                        (seed, cond),
                        str(student[1] / "student.npz"),
                        _stream_files(faulty, twins),
                        str(npz),
                        dict(thresholds),
                        None if adaptive is None else dict(adaptive),
                    )
                )
                inputs_rows.append([seed, cond, faulty.key, hash_array(np.r_[tf, tt])])
                self.access["shift"].update(str(p) for p in (*faulty.paths, *twins.paths))
        inputs = {
            "student": student[0],
            "rows": inputs_rows,
            "thresholds": dict(thresholds),
            "adaptive": None if adaptive is None else dict(adaptive),
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            done = dict(self._map(_shift_job, jobs))
            per_seed = [{cond: done[(s, cond)] for cond in conditions} for s in seeds]
            (tmp / "shift.json").write_text(json.dumps(per_seed))

        _, path = self.stage(
            "shift-axis",
            f"nominal shift ({kind} Teacher): {len(conditions)} conditions x {len(seeds)} seeds",
            inputs,
            build,
        )
        per_seed = json.loads((path / "shift.json").read_text())
        return {
            "conditions": conditions,
            "missions": [m.name or c.test.scenario for m in self._shift_scenario()[0].missions],
            "seeds": seeds,
            "per_seed": per_seed,
            "summary": summarise_shift(per_seed),
        }

    def explanations(
        self,
        kind: str,
        teacher_key: str,
        teacher_dir: Path,
        student: tuple[str, Path],
        tests: Sequence[tuple[int, Missions, Missions]],
    ) -> dict[str, Any]:
        """Which channels the Student's head route, the largest z and the Teacher's own
        attribution name in each test seed's fault windows, scored against the twins'
        truth (:mod:`faultbed.detector.evaluation.explain`): hit rates per fault kind,
        per seed and with intervals over the seeds."""
        from faultbed.detector.evaluation.explain import summarise_seeds

        every = EXPLAIN_EVERY_S
        jobs = []
        for s, f, t in tests:
            # the Teacher's ranks are read by the worker from its cached scores
            scores = self.teacher_scores_file(teacher_key, f)
            with np.load(scores, allow_pickle=False) as z:
                rank_npz = str(scores) if "rank" in z.files else None
            jobs.append(
                (s, str(student[1] / "student.npz"), rank_npz,
                 [str(q) for q in f.paths], [str(q) for q in t.paths], every)
            )  # fmt: skip
        inputs = {
            "student": student[0],
            "teacher": teacher_key,
            "missions": [f.key for _, f, _ in tests],
            "routes": list(EXPLAIN_ROUTES),
            "every_s": every,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            done = dict(self._map(_explain_job, jobs))
            (tmp / "explain.json").write_text(json.dumps([done[s] for s, _, _ in tests]))

        _, path = self.stage(
            "explain", f"explanations ({kind} Teacher): {len(tests)} test seeds", inputs, build
        )
        for _, f, t in tests:
            self.access["test"].update(str(q) for q in (*f.paths, *t.paths))
        per_seed = json.loads((path / "explain.json").read_text())
        return {
            "routes": list(EXPLAIN_ROUTES),
            "every_s": every,
            "top": EXPLAIN_TOP,
            "per_seed": per_seed,
            "summary": summarise_seeds(per_seed),
        }

    def fault_missions(self, seed: int, split: str) -> tuple[Missions, Missions]:
        """The test scenario's missions and their twins at ``seed``."""
        c = self.cfg
        scen = self._test_scenario()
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
        label = f"{split} missions, seed {seed}"
        return self._mission_pairs(
            "fault-missions", label, inputs, names, kinds, c.test.duration_s, range(len(names))
        )

    def _mission_pairs(
        self,
        stage: str,
        label: str,
        inputs: dict[str, Any],
        names: tuple[str, ...],
        kinds: tuple[str, ...],
        duration_s: float,
        indices: Sequence[int],
        fields: Mapping[str, Any] | None = None,
    ) -> tuple[Missions, Missions]:
        """One cached stage simulating the test scenario's missions ``indices`` (under
        the mission ``fields`` of a shift) and their twins at ``inputs["seed"]``."""
        c = self.cfg
        seed = inputs["seed"]

        def build(tmp: Path) -> None:
            self.say(f"  simulating {len(names)} missions and their twins (seed {seed})")
            tasks = [
                (
                    c.test.scenario,
                    duration_s,
                    twin,
                    seed,
                    index,
                    str(tmp / f"{which}-{i:02d}.parquet"),
                    dict(fields or {}),
                )
                for i, index in enumerate(indices)
                for which, twin in (("test", False), ("twin", True))
            ]
            list(self._map(_simulate_job, tasks))

        key, path = self.stage(stage, label, inputs, build)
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
        from faultbed.detector.evaluation.protocol import static_scores

        def score(x: np.ndarray) -> np.ndarray:
            return static_scores(student, student.stream_features(x))

        for (_, faulty, twins), tsc in zip(vals, teacher_scores, strict=True):
            st = self.seed_stream(faulty, twins, "select")
            sc = st.scored(student.config.window)
            # mission by mission: the stream's features at once are 0.4 GB (default)
            yield st, sc, st.per_mission(score), tsc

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

        # The test missions' explanations need the Teacher's channel ranking at each
        # step: taken right after the score, while a TSPulse Teacher's errors are cached.
        with_ranks = use == "test" and not missions.key.endswith("-twin")
        inputs = self._teacher_scores_inputs(teacher_key, missions, with_ranks)

        def build(tmp: Path) -> None:
            from scipy.stats import rankdata

            t = load_teacher(teacher_dir / "teacher")
            scores, ranks = [], []
            for r in self._load(missions, use):
                scores.append(t.score(r.data))
                if with_ranks and hasattr(t, "channel_attribution"):
                    a = np.nan_to_num(t.channel_attribution(r.data))
                    ranks.append(rankdata(-a, method="min", axis=1).astype(np.int16))
            extra = {"rank": np.concatenate(ranks)} if ranks else {}
            _save_npz(tmp / "scores.npz", score=np.concatenate(scores), **extra)

        split = {"calibrate": "calibration", "select": "validation"}.get(use, use)
        what = f"{split} {'twins' if missions.key.endswith('-twin') else 'missions'}"
        _, path = self.stage(
            "teacher-scores", f"teacher {kind}: score {len(missions.paths)} {what}", inputs, build
        )
        self.access[use].update(str(p) for p in missions.paths)
        return _load_npz(path / "scores.npz")["score"]

    def _teacher_scores_inputs(
        self, teacher_key: str, missions: Missions, ranks: bool
    ) -> dict[str, Any]:
        """The cache inputs of a Teacher's scores of ``missions`` (``ranks``: with its
        channel ranking at every step)."""
        inputs = {"teacher": teacher_key, "missions": missions.key, "src": self.src("models")}
        return {**inputs, "ranks": "rank"} if ranks else inputs

    def teacher_scores_file(self, teacher_key: str, missions: Missions) -> Path:
        """The cached ``scores.npz`` of :meth:`teacher_scores` (built before): ``score``
        and, for test missions, ``rank``, the Teacher's rank of each channel at every
        step (1 for the most blamed; tied attributions share a rank) where the Teacher
        has a channel attribution."""
        inputs = self._teacher_scores_inputs(teacher_key, missions, True)
        path = self.cache.get("teacher-scores", self.cache.key("teacher-scores", inputs))
        if path is None:  # scored by teacher_scores(..., "test") first, always
            raise RuntimeError(f"the Teacher's scores of {missions.key} are not cached")
        return path / "scores.npz"

    # -- student, naive baseline ----------------------------------------------------------
    def physical_missions(self, train: Missions) -> Missions:
        """Simulated copies of each training mission with physical faults of kinds the
        test scenario does not hold (:mod:`faultbed.scenarios.augment`)."""
        c = self.cfg
        n = c.augment.n_physical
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
            self.say(
                f"  {n} simulated copies of each training mission (faults other than {exclude})"
            )
            tasks = [
                (
                    c.train.scenario,
                    c.train.duration_s,
                    seed,
                    n,
                    int(np.random.SeedSequence([c.run.seed, 7, i]).generate_state(1)[0]),
                    exclude,
                    [str(tmp / f"{name}-phys-{j:02d}.parquet") for j in range(n)],
                )
                for i, (name, seed) in enumerate(zip(train.names, seeds, strict=True))
            ]
            list(self._map(_physical_job, tasks))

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

    def strategy_options(self, thresholds: Mapping[str, float]) -> dict[str, float]:
        """The fixed settings of the other strategies, with the Student's alarm
        threshold (the score margin's) from the calibration."""
        return {**self.cfg.online.extra_options(), "score_threshold": thresholds["student"]}

    def validation(
        self,
        student_key: str,
        student_dir: Path,
        streams: list[tuple[int, Missions, Missions]],
        ref: float,
        thresholds: Mapping[str, float],
    ) -> dict[str, Any]:
        """Each variant's tau sweep on the validation seeds, and what it selects.

        The selection rule, fixed before any test seed is seen: for each variant and
        tau point, its *gain* is its VUS-PR minus random feedback's front (same
        variant, ``random_p_sweep``) at the same number of answers, seed by seed, in
        the mean over validation seeds. The chosen variant and tau are the point of
        greatest gain; a point whose answers fall outside random's front on some
        seed has no gain and cannot be chosen (the fewest answers when no point has
        one). ``budget`` (what random feedback at ``random_p`` is answered) is kept
        for reference.
        """
        from faultbed.detector.evaluation.protocol import gain_over_random
        from faultbed.models.rls import VARIANTS

        c = self.cfg
        grid = self.tau_grid(ref)
        extras = {name: list(c.online.extra_sweep(name)) for name in c.online.strategies}
        inputs = {
            "student": student_key,
            "seeds": [m.key for _, m, _ in streams],
            "grid": grid,
            "p_sweep": list(c.online.random_p_sweep),
            "extras": extras,
            "extra_options": self.strategy_options(thresholds),
            "tau_ref": ref,
            "operator": self.operator_spec(),
            "seed": c.run.seed,
            "src": self.src("models", "detector"),
        }

        def build(tmp: Path) -> None:
            # Per validation seed, one task for uncertainty and random feedback and one
            # for the other strategies (so that one seed keeps both cores busy): each
            # computes the stream's features and quadratic forms once, then replays
            # every variant x setting on them.
            def task(sweep, p_sweep, extra):
                return [
                    (
                        str(student_dir / "student.npz"),
                        _stream_files(faulty, twins),
                        sweep,
                        self.operator_spec(),
                        c.run.seed,
                        p_sweep,
                        extra,
                        self.strategy_options(thresholds),
                        ref,
                    )
                    for _, faulty, twins in streams
                ]

            # two tasks per seed of about equal replays: uncertainty and random
            # feedback with some strategies, the other strategies
            p_sweep = list(c.online.random_p_sweep)
            parts: list[dict[str, list[float]]] = [{}, {}]
            load = [len(grid) + len(p_sweep), 0]
            for name, settings in extras.items():
                j = int(load[1] < load[0])
                parts[j][name] = settings
                load[j] += len(settings)
            tasks = task(grid, p_sweep, parts[0])
            if parts[1]:
                tasks += task([], [], parts[1])
            self.say(
                f"  {len(streams)} validation seed(s): {len(VARIANTS)} variants x {len(grid)} tau"
                f", random feedback at {len(c.online.random_p_sweep)} p"
                + "".join(f", {n} at {len(x)} settings" for n, x in extras.items())
            )
            done = list(self._map(_validate_job, tasks))
            rows = done[: len(streams)]
            for row, more in zip(rows, done[len(streams) :], strict=False):
                row["extra"] = {**row["extra"], **more["extra"]}
            # in the configuration's order, whichever task replayed them
            for row in rows:
                row["extra"] = {name: row["extra"][name] for name in extras}
            (tmp / "validation.json").write_text(json.dumps(rows))

        _, path = self.stage("validation", "validation: RLS variants x tau sweep", inputs, build)
        for _, m, t in streams:
            self.access["select"].update(str(p) for p in (*m.paths, *t.paths))
        rows = json.loads((path / "validation.json").read_text())
        budget = float(np.mean([round(c.online.random_p * r["n_scored"]) for r in rows]))
        per_variant = gain_over_random(rows, VARIANTS, grid)
        # The other strategies: each at its variant and setting of greatest gain.
        strategies: dict[str, Any] = {}
        for name, settings in extras.items():
            g = gain_over_random(rows, VARIANTS, [(x, x) for x in settings], strategy=name)
            v = max(VARIANTS, key=lambda v, g=g: g[v]["rank"])
            strategies[name] = {
                "variant": v,
                "setting": g[v]["tau"],
                "gain_over_random": g[v]["gain_over_random"],
                "rank": g[v]["rank"],
                "sweep": settings,
                "variants": g,
            }
        if c.online.variant == "select":
            chosen = max(VARIANTS, key=lambda v: per_variant[v]["rank"])
            why = (
                "greatest mean validation gain in VUS-PR over random feedback's front at "
                "the same number of answers"
            )
        else:
            chosen, why = c.online.variant, "fixed in the configuration"
        # The strategy the headline claims test: the greatest gain of them all.
        gains = {"uncertainty": per_variant[chosen]["rank"]}
        gains |= {n: info["rank"] for n, info in strategies.items()}
        return {
            "budget": budget,
            "variants": per_variant,
            "strategies": strategies,
            "strategy": max(gains, key=lambda n: gains[n]),
            "chosen": chosen,
            "why": why,
            "static": [r["static"] for r in rows],
            "seeds": [s for s, _, _ in streams],
        }

    def seed_replays(
        self, batches: Sequence[tuple[str, Path, list[dict[str, Any]]]]
    ) -> list[list[dict[str, Any]]]:
        """Every method on each test seed, for each ``(student key, student dir, jobs)``
        batch (one per Teacher); cached per seed, and the misses of every batch run in
        one pool of ``[run] jobs`` processes, so that no process waits for the next
        Teacher's Student. Returns each batch's results in job order."""
        todo, keys = [], []
        for b, (student_key, student_dir, jobs) in enumerate(batches):
            for j, job in enumerate(jobs):
                inputs = {k: v for k, v in job.items() if k not in ("paths", "teacher_npz")}
                inputs["student"] = student_key
                inputs["src"] = self.src("models", "detector", "scenarios")
                key = self.cache.key("seed-replay", inputs)
                keys.append(((b, j), key, inputs))
                if self.cache.get("seed-replay", key) is None:
                    todo.append(((b, j), str(student_dir), job))
        by_job = {bj: inputs for bj, _, inputs in keys}

        def store(bj: tuple[int, int], res: dict[str, Any]) -> None:
            # Into the cache as soon as a seed is done: a crash loses no finished seed.
            seed = batches[bj[0]][2][bj[1]]["seed"]

            def build(tmp: Path) -> None:
                arrays = res.pop("arrays", None)
                (tmp / "seed.json").write_text(json.dumps(res, default=float))
                if arrays is not None:
                    _save_npz(tmp / "stream.npz", **arrays)

            self.stage("seed-replay", f"test seed {seed}", by_job[bj], build)

        if todo:
            n = min(self.cfg.run.jobs, len(todo))
            what = f"{len(todo)} seeds" + (
                f" of {len(batches)} Teachers" if len(batches) > 1 else ""
            )
            self.say(f"test replays: {what} on {n} process(es)")
            t0 = time.perf_counter()
            for bj, res in self._map(_seed_job, todo, ordered=False):
                store(bj, res)
            self.timer.add(
                "seed-replay", "test replays (all seeds)", time.perf_counter() - t0, False
            )
        out: list[list[dict[str, Any]]] = [[] for _ in batches]
        for (b, _), key, _ in keys:
            path = self.cache.get("seed-replay", key)
            if path is None:
                raise RuntimeError("a test seed's replay is missing from the cache")
            r = json.loads((path / "seed.json").read_text())
            if (path / "stream.npz").is_file():
                r["_stream_npz"] = str(path / "stream.npz")
            out[b].append(r)
        for _, _, jobs in batches:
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
        with the Teacher on the validation seeds' (unaugmented, held-out) windows.

        The Students are distilled first, one after the other; then the seeds of every
        n_aug not yet cached are scored in one pool of ``[run] jobs`` processes, and
        each n_aug is cached as soon as its last seed is done.
        """
        c = self.cfg
        entries = []
        for n in c.ablation.n_aug:
            key, path = self.student(kind, teacher_key, teacher_dir, train, n, naive=n == c.n_aug)
            inputs = {
                "student": key,
                "tests": [m.key for _, m, _ in tests],
                "vals": [m.key for _, m, _ in vals],
                "src": self.src("models", "detector"),
            }
            entries.append((n, path, inputs))
        missing = [
            i
            for i, (_, _, inputs) in enumerate(entries)
            if self.cache.get("ablation", self.cache.key("ablation", inputs)) is None
        ]
        if missing:
            val_npz = [
                str(self._scratch_npz(f"{teacher_key[:16]}-{faulty.key[:16]}-select", score=t))
                for (_, faulty, _), t in zip(vals, val_teacher, strict=True)
            ]
            tasks = []
            for i in missing:
                npz = str(entries[i][1] / "student.npz")
                for split, streams, teacher in (("test", tests, None), ("val", vals, val_npz)):
                    for j, (_, faulty, twins) in enumerate(streams):
                        t = None if teacher is None else teacher[j]
                        tasks.append(((i, split, j), npz, _stream_files(faulty, twins), t))
            n_jobs = min(c.run.jobs, len(tasks))
            self.say(
                f"ablation ({kind}): {len(missing)} Students on {len(tests) + len(vals)} "
                f"seeds each, {n_jobs} process(es)"
            )
            t0 = time.perf_counter()
            done: dict[int, dict[tuple[str, int], dict[str, float]]] = {i: {} for i in missing}
            for (i, split, j), res in self._map(_static_seed_job, tasks, ordered=False):
                done[i][(split, j)] = res
                if len(done[i]) == len(tests) + len(vals):
                    self._store_ablation(kind, *entries[i], done.pop(i), len(tests), len(vals))
            what = f"ablation ({kind}): static Students on every seed"
            self.timer.add("ablation", what, time.perf_counter() - t0, False)
            for _, faulty, twins in tests:
                self.access["test"].update(str(q) for q in (*faulty.paths, *twins.paths))
            for _, faulty, twins in vals:
                self.access["select"].update(str(q) for q in (*faulty.paths, *twins.paths))
        rows = []
        for n, _, inputs in entries:
            path = self.cache.get("ablation", self.cache.key("ablation", inputs))
            if path is None:
                raise RuntimeError(f"the ablation of n_aug = {n} is missing from the cache")
            rows.append({"n_aug": n, **json.loads((path / "ablation.json").read_text())})
        return rows

    def _store_ablation(
        self,
        kind: str,
        n: int,
        student_dir: Path,
        inputs: dict[str, Any],
        res: dict[tuple[str, int], dict[str, float]],
        n_tests: int,
        n_vals: int,
    ) -> None:
        """Cache one n_aug's ablation row from its seeds' results."""
        d = json.loads((student_dir / "distill.json").read_text())
        info = {
            "vus_pr": [res["test", j]["vus_pr"] for j in range(n_tests)],
            "mission_mean": [res["test", j]["mission_mean"] for j in range(n_tests)],
            "spearman_heldout": [res["val", j]["spearman"] for j in range(n_vals)],
            "spearman_augmented": d.get("heldout_spearman"),
        }

        def build(tmp: Path) -> None:
            (tmp / "ablation.json").write_text(json.dumps(info, default=float))

        self.stage("ablation", f"ablation ({kind}, n_aug = {n})", inputs, build)

    def _prepare_replays(
        self,
        kind: str,
        train: Missions,
        calib: Missions,
        vals: list[tuple[int, Missions, Missions]],
        tests: list[tuple[int, Missions, Missions]],
        channels: Sequence[str],
    ) -> dict[str, Any]:
        """One Teacher up to its test replays: fit, scores, augmentation, calibration,
        validation, and the replay job of every test seed."""
        c = self.cfg
        t_key, t_dir = self.teacher(kind, train, channels)
        t_calib = self.teacher_scores(kind, t_key, t_dir, calib, "calibrate")
        val_t = [self.teacher_scores(kind, t_key, t_dir, m, "select") for _, m, _ in vals]
        main, aug = self.augmentation(kind, t_key, t_dir, train, vals, val_t)
        cal = self.calibration(main[0], main[1], calib, t_calib)
        ref = cal["uncertainty"]["quantile"]
        val = self.validation(main[0], main[1], vals, ref, cal["thresholds"])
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
            npz = self._scratch_npz(f"{t_key[:16]}-{faulty.key[:16]}", faulty=tf, twin=tt)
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
                    "extras": {
                        n: {k: info[k] for k in ("variant", "setting")}
                        for n, info in val["strategies"].items()
                    },
                    "extra_options": self.strategy_options(cal["thresholds"]),
                    "tau_ref": ref,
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
        adaptive = {
            "variant": chosen,
            "tau": taus[chosen],
            "operator": self.operator_spec(),
            "seed": c.run.seed,
        }
        shift = self.shift_axis(kind, t_key, t_dir, main, cal["thresholds"], adaptive)
        explain = self.explanations(kind, t_key, t_dir, main, tests)
        return {
            "teacher": (t_key, t_dir),
            "val_t": val_t,
            "student": main,
            "jobs": jobs,
            "result": {
                "calibration": cal,
                "validation": val,
                "augmentation": aug,
                "variant": chosen,
                "taus": taus,
                **({"shift": shift} if shift is not None else {}),
                "explain": explain,
            },
        }

    def _publish_student(self, kind: str, student_dir: Path, res: Mapping[str, Any]) -> None:
        """``out/students/<kind>.npz``, the Teacher's Student as the replays start it, and
        ``<kind>.json`` with its validated RLS variant and tau, so ``faultbed online``,
        ``faultbed eval --online`` and ``faultbed check`` can run the run's own Student."""
        folder = self.out / "students"
        folder.mkdir(parents=True, exist_ok=True)
        npz = folder / f"{kind}.npz"
        write_bytes(npz, (student_dir / "student.npz").read_bytes())
        variant, tau = res["variant"], float(res["taus"][res["variant"]])
        info = {
            "teacher": kind,
            "student": npz.name,
            "strategy": "uncertainty",
            "variant": variant,
            "tau": tau,
            "online": "faultbed.detector.evaluation.online_adapters:StudentMethod("
            f"student={npz}, strategy=uncertainty, variant={variant}, tau={tau!r})",
            "chosen_on": "the validation seeds (results.json: teachers.<kind>.validation)",
        }
        write_bytes(folder / f"{kind}.json", (json.dumps(info, indent=1) + "\n").encode())

    # -- the whole chain ------------------------------------------------------------------
    def run(self) -> tuple[Path, dict[str, Any]]:
        """Run every stage and write the report; returns (report.md path, results)."""
        try:
            return self._run()
        finally:
            self.close()

    def _run(self) -> tuple[Path, dict[str, Any]]:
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
        prepared = [
            self._prepare_replays(kind, train, calib, vals, tests, channels) for kind in c.teachers
        ]
        replayed = self.seed_replays(
            [(p["student"][0], p["student"][1], p["jobs"]) for p in prepared]
        )
        stream_arrays = None
        for kind, p, per_seed in zip(c.teachers, prepared, replayed, strict=True):
            res: dict[str, Any] = {**p["result"], "per_seed": per_seed, "test_seeds": seeds["test"]}
            if c.ablation.n_aug and kind in (c.ablation.teachers or c.teachers):
                res["ablation"] = self.ablation(kind, *p["teacher"], train, tests, vals, p["val_t"])
            npz = per_seed[0].pop("_stream_npz", None)
            for r in per_seed:
                r.pop("_stream_npz", None)
            res["summary"] = summarise(res, c)
            results["teachers"][kind] = res
            if kind == c.teachers[0] and npz:
                stream_arrays = _load_npz(Path(npz))
        for kind, p in zip(c.teachers, prepared, strict=True):
            self._publish_student(kind, p["student"][1], results["teachers"][kind])
        results["timings"] = self.timer.entries
        results["seconds"] = round(time.perf_counter() - t_start, 1)
        self.say("writing the report")
        report = write_report(results, self.out, stream_arrays)
        return report, results


def _seed_job(arg: tuple[Any, str, dict[str, Any]]) -> tuple[Any, dict[str, Any]]:
    """One test seed's replays, returned with the tag it came with: ``(tag, student
    dir, job)`` (runs in a worker process; BLAS on one thread)."""
    from faultbed.detector.evaluation.baselines import naive_from_arrays
    from faultbed.detector.evaluation.protocol import run_seed
    from faultbed.models.student import Student
    from threadpoolctl import threadpool_limits

    tag, student_dir, job = arg
    with threadpool_limits(1, user_api="blas"):
        student = Student.load(Path(student_dir) / "student.npz")
        naive = naive_from_arrays(_load_npz(Path(student_dir) / "naive.npz"), student.channels)
        n = len(job["paths"]) // 2
        paths = job["paths"][:n], job["paths"][n:]
        stream = _read_stream((*paths, job["names"], job["kinds"]))
        teacher = _load_npz(Path(job["teacher_npz"]))
        return tag, run_seed(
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
            extras=job["extras"],
            extra_options=job["extra_options"],
            tau_ref=job["tau_ref"],
        )


def _stream_files(faulty: Missions, twins: Missions) -> tuple[list[str], ...]:
    """What a worker needs to read one seed's stream (:func:`_read_stream`): the
    faulty and twin recordings, the mission names and their fault kinds."""
    paths = [str(q) for q in faulty.paths], [str(q) for q in twins.paths]
    return (*paths, list(faulty.names), list(faulty.faults))


def _read_stream(files: Sequence[Sequence[str]]) -> Any:
    """The :class:`~detector.evaluation.streams.SeedStream` of :func:`_stream_files`."""
    from faultbed.detector.evaluation.streams import SeedStream
    from faultbed.scenarios.recording import Recording

    faulty, twins, names, kinds = files
    return SeedStream.from_recordings(
        [Recording.read(p) for p in faulty], [Recording.read(p) for p in twins], names, kinds
    )


def _validate_job(arg: tuple[Any, ...]) -> dict[str, Any]:
    """One validation seed's variant x tau replays: ``(student.npz, stream files
    (:func:`_stream_files`), sweep, operator, seed, random p sweep, the other
    strategies' settings, their options, tau reference)``
    (:func:`~faultbed.detector.evaluation.protocol.validate_seed`)."""
    from faultbed.detector.evaluation.protocol import validate_seed
    from faultbed.models.rls import VARIANTS
    from faultbed.models.student import Student
    from threadpoolctl import threadpool_limits

    student_npz, stream, sweep, operator, seed, p_sweep, extras, options, ref = arg
    with threadpool_limits(1, user_api="blas"):
        student = Student.load(Path(student_npz))
        return validate_seed(
            _read_stream(stream),
            student,
            variants=VARIANTS,
            sweep=[tuple(x) for x in sweep],
            operator=operator,
            seed=seed,
            p_sweep=p_sweep,
            extras=extras,
            extra_options=options,
            tau_ref=ref,
        )


def _simulate_job(arg: tuple[Any, ...]) -> None:
    """Simulate one mission of a scenario (or of its fault-free twin) into a file:
    ``(scenario, duration_s or 0, twin, seed, mission index, path[, mission fields])``
    (the fields of a nominal shift, :meth:`Scenario.with_conditions`)."""
    from faultbed.scenarios.schema import load_scenario

    name, duration_s, twin, seed, index, path, *rest = arg
    scen = load_scenario(name)
    if duration_s > 0:
        scen = scen.with_duration(duration_s)
    if rest and rest[0]:
        scen = scen.with_conditions(rest[0])
    (scen.twin() if twin else scen).simulate(seed, index).write(path)


def _shift_job(arg: tuple[Any, ...]) -> tuple[Any, dict[str, Any]]:
    """One shift condition and seed: ``(tag, student.npz, stream files, Teacher scores
    .npz, alarm thresholds, adaptive or None)`` -> ``(tag, shift_metrics)`` for the
    Teacher, the static Student and, with ``adaptive`` (:meth:`Pipeline.shift_axis`),
    the adaptive Student under uncertainty feedback, replayed on the shifted stream and
    on its twins as on a test seed
    (:func:`faultbed.detector.evaluation.shift.shift_metrics`)."""
    from faultbed.detector.evaluation.protocol import static_scores, student_features
    from faultbed.detector.evaluation.shift import adaptive_scores, shift_metrics
    from faultbed.models.student import Student
    from threadpoolctl import threadpool_limits

    tag, student_npz, stream, teacher_npz, thresholds, adaptive = arg
    t = _load_npz(Path(teacher_npz))
    scores = {"teacher": (t["faulty"], t["twin"])}
    thr = {"teacher": thresholds["teacher"], "static": thresholds["student"]}
    with threadpool_limits(1, user_api="blas"):
        s = Student.load(Path(student_npz))
        st = _read_stream(stream)
        scored = st.scored(s.config.window)
        feats = tuple(student_features(s, st, side) for side in ("faulty", "twin"))
        scores["static"] = tuple(static_scores(s, f) for f in feats)
        if adaptive is not None:
            scores["uncertainty"] = adaptive_scores(s, st, feats, **adaptive)
            thr["uncertainty"] = thresholds["student"]
    return tag, shift_metrics(st, scored, scores, thr)


#: The Student's routes scored on the test seeds (occlusion costs about 50x the head
#: route a probe: most of the stage's minute in the default run), and the seconds
#: between probes.
EXPLAIN_ROUTES = ("occlusion", "head", "uncertainty", "zscore")
EXPLAIN_EVERY_S = 2.0
#: Channels an explanation names (a hit: one of them moved).
EXPLAIN_TOP = 3


def _explain_job(arg: tuple[Any, ...]) -> tuple[Any, dict[str, Any]]:
    """One test seed's explanations: ``(seed, student.npz, the Teacher's cached scores
    .npz holding its channel ranking, or None, faulty files, twin files, seconds between
    probes)`` -> ``(seed, hit rates per fault kind)``."""
    from faultbed.detector.evaluation.explain import explain_recording, summarise
    from faultbed.models.student import Student
    from faultbed.scenarios.recording import Recording
    from threadpoolctl import threadpool_limits

    seed, student_npz, rank_npz, faulty, twins, every = arg
    rank = None if rank_npz is None else _load_npz(Path(rank_npz))["rank"]
    with threadpool_limits(1, user_api="blas"):
        student = Student.load(Path(student_npz))
        rows, k0 = [], 0
        for f, t in zip(faulty, twins, strict=True):
            rec = Recording.read(f)
            mission_rank = None if rank is None else rank[k0 : k0 + rec.n_samples]
            rows += explain_recording(
                student,
                rec,
                Recording.read(t),
                k=EXPLAIN_TOP,
                every_s=every,
                teacher_rank=mission_rank,
                routes=EXPLAIN_ROUTES,
            )
            k0 += rec.n_samples
    return seed, summarise(rows)


def _physical_job(arg: tuple[str, float, int, int, int, list[str], list[str]]) -> None:
    """The simulated copies of one training mission with physical faults, into files:
    ``(scenario, duration_s, mission seed, copies, draw seed, excluded kinds, paths)``."""
    from faultbed.scenarios.augment import physical_copies
    from faultbed.scenarios.schema import load_scenario

    name, duration_s, seed, n, draw, exclude, paths = arg
    scen = load_scenario(name).with_duration(duration_s)
    for r, path in zip(
        physical_copies(scen, seed, n, seed=draw, exclude_kinds=exclude), paths, strict=True
    ):
        r.write(path)


def _static_seed_job(arg: tuple[Any, ...]) -> tuple[Any, dict[str, float]]:
    """The static Student on one seed's stream, returned with the tag it came with:
    ``(tag, student.npz, stream files (:func:`_stream_files`), Teacher scores .npz or
    None)``. Gives VUS-PR pooled over the scored steps and the mean over missions, and
    with Teacher scores their Spearman correlation with the Student's on the scored
    steps.
    """
    from faultbed.detector.evaluation.protocol import spearman, static_scores, student_features
    from faultbed.detector.evaluation.vus import vus_pr
    from faultbed.models.student import Student
    from threadpoolctl import threadpool_limits

    tag, student_npz, stream, teacher_npz = arg
    with threadpool_limits(1, user_api="blas"):
        s = Student.load(Path(student_npz))
        st = _read_stream(stream)
        sc = st.scored(s.config.window)
        f = static_scores(s, student_features(s, st))
    per = []
    for sp in st.missions:
        m = np.zeros(st.n_steps, bool)
        m[sp.start : sp.end] = True
        m &= sc
        per.append(vus_pr(st.label[m], f[m], st.window, undefined="nan"))
    out = {"vus_pr": vus_pr(st.label[sc], f[sc], st.window), "mission_mean": float(np.nanmean(per))}
    if teacher_npz is not None:
        out["spearman"] = spearman(f[sc], _load_npz(Path(teacher_npz))["score"][sc])
    return tag, out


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
