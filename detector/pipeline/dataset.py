"""``faultbed dataset build``: a suite of scenarios x seeds x splits, written as a dataset.

A *suite* (TOML, docs/datasets.md) names the scenarios of each split (``train``,
``validation``, ``test``) and each split's seeds. Building it writes, under the output
folder::

    dataset.json        the suite as given, its plan's fingerprint, faultbed's version
    manifest.jsonl      one JSON object per recording (file, sha256, split, seed, ...)
    README.md           the dataset card (channels with units, faults, splits, how)
    train/ validation/ test/
        <scenario>[_<mission>]_seed<N>[_twin].parquet

Guarantees
----------
- **Disjoint splits.** The simulator seed of every mission (scenario seed + the
  mission's seed offset) is computed for every split; two splits sharing one is an
  error before anything is written.
- **Same bytes, any engine.** One function (:func:`simulate_job`) simulates a mission
  and returns the Parquet bytes; in-process, ``--jobs`` worker processes and Ray tasks
  all call it, and only the building process writes files.
- **Resumable, kill-safe.** A recording is written to a temporary file, fsynced and
  renamed; then its manifest line is appended and fsynced. On a rerun every manifest
  entry is verified (sha256 of the file); verified files are skipped, anything else
  is simulated again. A kill at any moment loses nothing already written and leaves
  nothing half-written that looks complete.
- **Prompt stop.** SIGINT and SIGTERM stop the build within a second or two: worker
  processes are stopped and die with their parent even on ``kill -9``, pending Ray
  tasks are cancelled, nothing is written after. The workers and signals are every
  verb's (:mod:`faultbed.detector.processes`).
- **One writer.** The build holds :class:`faultbed.files.FolderLock` on ``DIR/.lock``
  for its life; a second build of the same folder is refused with one line.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import signal
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from faultbed.detector.processes import pool_map, raise_terminated, terminate_on_signals

from faultbed.checks import first_shared
from faultbed.clock import SAMPLE_PERIOD_S
from faultbed.files import FolderLock, write_bytes

__all__ = [
    "SPLITS",
    "SUITES",
    "Dataset",
    "Job",
    "Suite",
    "build_dataset",
    "load_dataset",
    "load_suite",
    "simulate_job",
]

SPLITS = ("train", "validation", "test")
#: where the built-in suites live (``faultbed dataset build small``)
SUITES = Path(__file__).resolve().parent / "suites"
MANIFEST = "manifest.jsonl"
INFO = "dataset.json"
CARD = "README.md"
LOCK = ".lock"
#: the version of dataset.json and the folder's layout (CHANGELOG.md)
FORMAT_VERSION = 1
_SUITE_KEYS = ("suite", "splits")
_SUITE_TABLE_KEYS = ("name", "description", "duration_s", "twins")
_SPLIT_KEYS = ("scenarios", "seeds", "first_seed", "count", "condition", "conditions")
MAX_SEEDS = 100_000

Say = Callable[[str], None]


# ---------------------------------------------------------------------------- suites
@dataclass(frozen=True)
class SuiteScenario:
    """One scenario of a suite: how the suite names it and the validated scenario."""

    ref: str
    scenario: Any  # scenarios.schema.Scenario (with the suite's duration applied)
    #: the name of the group's nominal shift and its mission fields (None unshifted)
    condition: str | None = None
    fields: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class Suite:
    """A validated suite: per split, its scenarios and its scenario seeds."""

    name: str
    description: str
    duration_s: float | None
    twins: bool
    splits: dict[str, tuple[tuple[tuple[SuiteScenario, ...], tuple[int, ...]], ...]]
    raw: dict[str, Any]
    path: Path

    def simulator_seeds(self) -> dict[str, list[int]]:
        """Every split's simulator seeds (scenario seed + mission offset), checked
        disjoint across splits (the rule of
        :meth:`faultbed.detector.pipeline.run.Pipeline.simulator_seeds`)."""
        out = {
            split: sorted(
                {
                    m.seed(s)
                    for scens, seeds in groups
                    for sc in scens
                    for m in sc.scenario.missions
                    for s in seeds
                }
            )
            for split, groups in self.splits.items()
        }
        shared = first_shared(out)
        if shared:
            a, b, seed = shared
            raise ValueError(
                f"{self.path}: [splits] {a} and {b} missions share simulator seed "
                f"{seed} (scenario seed + mission seed_offset): move one split's "
                "seeds further away"
            )
        return out

    def jobs(self) -> list[Job]:
        """Every recording of the dataset, in plan order (split, scenario, seed, mission)."""
        out: list[Job] = []
        for split, groups in self.splits.items():
            for sc, seeds in ((sc, seeds) for scens, seeds in groups for sc in scens):
                s = sc.scenario
                multi = len(s.missions) > 1
                path = str(s.path) if s.path else None
                for seed in seeds:
                    for i, m in enumerate(s.missions):
                        name = m.name if multi else None
                        kinds = "+".join(sorted({f.kind for f in m.faults}))
                        twin_needed = self.twins and bool(m.faults)
                        base = dict(
                            split=split,
                            scenario=s.name,
                            mission=name,
                            mission_index=i,
                            seed=seed,
                            sim_seed=m.seed(seed),
                            faults=kinds,
                            doc=s.raw,
                            path=path,
                            duration_s=self.duration_s,
                            condition=sc.condition,
                        )
                        scen = s.name if sc.condition is None else f"{s.name}@{sc.condition}"
                        stem = _stem(scen, name, seed)
                        own = f"{split}/{stem}.parquet"
                        twin = f"{split}/{stem}_twin.parquet" if twin_needed else None
                        out.append(Job(file=own, twin=False, twin_file=twin, **base))
                        if twin:
                            out.append(Job(file=twin, twin=True, twin_file=own, **base))
        files = [j.file for j in out]
        if len(set(files)) != len(files):
            dup = next(f for f in files if files.count(f) > 1)
            raise ValueError(f"{self.path}: two recordings would both be {dup}")
        return out

    def fingerprint(self) -> str:
        """sha256 of the plan: every job's scenario document, seed and file."""
        # an unshifted job's plan is what it was before suites had conditions
        plan = [
            {k: v for k, v in dataclasses.asdict(j).items() if k != "condition" or v is not None}
            for j in self.jobs()
        ]
        return hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class Job:
    """One recording to simulate and write (picklable, self-contained for Ray)."""

    file: str
    split: str
    scenario: str
    mission: str | None
    mission_index: int
    seed: int
    sim_seed: int
    faults: str
    twin: bool
    twin_file: str | None
    doc: dict[str, Any]
    path: str | None
    duration_s: float | None
    condition: str | None = None


def _stem(scenario: str, mission: str | None, seed: int) -> str:
    return "_".join([scenario, *([mission] if mission else []), f"seed{seed}"])


def suite_path(name_or_path: str | Path) -> Path:
    """A built-in suite name (``tiny``, ``small``, ``large``) or a suite file path."""
    text = str(name_or_path)
    if "/" not in text and not text.endswith(".toml"):
        p = SUITES / f"{text}.toml"
        if p.is_file():
            return p
        known = ", ".join(sorted(q.stem for q in SUITES.glob("*.toml")))
        raise ValueError(f"unknown suite {text!r}; built-in suites: {known} (or a .toml path)")
    p = Path(text)
    if not p.is_file():
        raise OSError(f"{p}: no such suite file")
    return p


def load_suite(name_or_path: str | Path) -> Suite:
    """Read and validate a suite (every error names the file and the field).

    Raises
    ------
    ValueError
        Bad TOML, unknown or missing field, bad seeds, a bad scenario, or splits
        that share a simulator seed.
    OSError
        A missing or unreadable file.
    """
    path = suite_path(name_or_path)
    try:
        doc = tomllib.loads(path.read_text("utf-8"))
    except OSError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: invalid TOML ({exc})") from None
    _keys(doc, _SUITE_KEYS, f"{path}", "top-level key")
    meta = doc.get("suite", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: [suite] must be a table")
    _keys(meta, _SUITE_TABLE_KEYS, f"{path}: [suite]", "key")
    name = meta.get("name", path.stem)
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"{path}: [suite] name: expected letters, digits, - and _, got {name!r}")
    description = meta.get("description", "")
    if not isinstance(description, str):
        raise ValueError(f"{path}: [suite] description: expected a string")
    duration = meta.get("duration_s")
    if duration is not None and (
        isinstance(duration, bool)
        or not isinstance(duration, int | float)
        or not math.isfinite(duration)
        or duration < SAMPLE_PERIOD_S
    ):
        raise ValueError(
            f"{path}: [suite] duration_s: expected seconds >= {SAMPLE_PERIOD_S:g}, got {duration!r}"
        )
    twins = meta.get("twins", True)
    if not isinstance(twins, bool):
        raise ValueError(f"{path}: [suite] twins: expected true or false, got {twins!r}")
    splits_doc = doc.get("splits")
    if not isinstance(splits_doc, dict) or not splits_doc:
        raise ValueError(f"{path}: [splits]: expected tables [splits.train], [splits.test], ...")
    _keys(splits_doc, SPLITS, f"{path}: [splits]", "split")
    for need in ("train", "test"):
        if need not in splits_doc:
            raise ValueError(f"{path}: [splits.{need}] is missing (train and test are required)")
    cache: dict[str, Any] = {}
    splits: dict[str, tuple[tuple[tuple[SuiteScenario, ...], tuple[int, ...]], ...]] = {}
    for split in SPLITS:
        if split not in splits_doc:
            continue
        sd = splits_doc[split]
        tables = sd if isinstance(sd, list) else [sd]
        groups = []
        for k, table in enumerate(tables):
            where = f"{path}: [splits.{split}]" + (f" #{k + 1}" if isinstance(sd, list) else "")
            groups.append(_group(table, where, path, duration, cache))
        if not groups:
            raise ValueError(f"{path}: [splits.{split}]: expected at least one table")
        splits[split] = tuple(groups)
    for s in (sc for scens, _ in splits["train"] for sc in scens):
        if any(m.faults for m in s.scenario.missions):
            raise ValueError(
                f"{path}: [splits.train] scenario {s.ref!r} has faults; "
                "detectors are fitted on nominal missions only"
            )
    test = splits["test"]
    plain = {x for scens, seeds in test if scens[0].condition is None for x in seeds}
    for k, (scens, seeds) in enumerate(test):
        if scens[0].condition is not None and not set(seeds) & plain:
            where = f"{path}: [splits.test]" + (f" #{k + 1}" if len(test) > 1 else "")
            raise ValueError(
                f"{where} seeds: a shifted table needs seeds of the unshifted test "
                f"tables (its reference, the same missions unshifted); none of {list(seeds)}"
            )
    suite = Suite(name, description, duration, twins, splits, doc, path.resolve())
    suite.simulator_seeds()
    suite.jobs()
    return suite


def _group(
    sd: Any, where: str, path: Path, duration: float | None, cache: dict[str, Any]
) -> tuple[tuple[SuiteScenario, ...], tuple[int, ...]]:
    """One table of a split: its scenarios (loaded once per suite) and its seeds."""
    from faultbed.scenarios.schema import load_scenario

    if not isinstance(sd, dict):
        raise ValueError(f"{where}: must be a table")
    _keys(sd, _SPLIT_KEYS, where, "key")
    refs = sd.get("scenarios")
    if not isinstance(refs, list) or not refs or not all(isinstance(r, str) for r in refs):
        raise ValueError(f"{where} scenarios: expected a non-empty list of scenario names")
    scens = []
    for ref in refs:
        if ref not in cache:
            target: str | Path = ref
            if "/" in ref or ref.endswith(".toml"):
                target = (path.parent / ref).resolve()
            try:
                s = load_scenario(target)
                if duration is not None:
                    s = s.with_duration(float(duration))
            except (ValueError, OSError) as exc:
                raise type(exc)(f"{where} scenario {ref!r}: {exc}") from None
            cache[ref] = s
        scens.append(SuiteScenario(ref, cache[ref]))
    condition, fields = _conditions(sd, where)
    if fields:
        label = f"{where} conditions"
        scens = [
            SuiteScenario(s.ref, s.scenario.with_conditions(fields, label), condition, fields)
            for s in scens
        ]
    return tuple(scens), _seeds(sd, where)


def _conditions(sd: Mapping[str, Any], where: str) -> tuple[str | None, dict[str, Any]]:
    """A group's nominal shift: ``condition`` (its name, in the file stems and the
    manifest) and ``conditions`` (mission fields, as ``[shift.conditions]`` of a run)."""
    name, fields = sd.get("condition"), sd.get("conditions")
    if name is None and fields is None:
        return None, {}
    if not isinstance(fields, dict) or not fields:
        raise ValueError(
            f"{where} conditions: expected a table of mission fields, e.g. "
            '{ battery_soc = [0.35, 0.45] }, beside condition = "<name>"'
        )
    if not isinstance(name, str) or not name.replace("_", "").isalnum() or name == "reference":
        raise ValueError(
            f"{where} condition: expected a name of letters, digits and _ (not "
            f"'reference', the unshifted missions), got {name!r}"
        )
    return name, dict(fields)


def _keys(table: Mapping[str, Any], known: Sequence[str], where: str, what: str) -> None:
    bad = [k for k in table if k not in known]
    if bad:
        raise ValueError(f"{where}: unknown {what} {bad[0]!r}; expected one of {', '.join(known)}")


def _seeds(sd: Mapping[str, Any], where: str) -> tuple[int, ...]:
    def is_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    if "seeds" in sd:
        if "first_seed" in sd or "count" in sd:
            raise ValueError(f"{where}: give either seeds or first_seed and count, not both")
        seeds = sd["seeds"]
        if not isinstance(seeds, list) or not seeds or not all(is_int(s) for s in seeds):
            raise ValueError(f"{where} seeds: expected a non-empty list of integers")
    else:
        first, count = sd.get("first_seed"), sd.get("count")
        if not is_int(first) or not is_int(count) or count < 1 or count > MAX_SEEDS:
            raise ValueError(
                f"{where}: expected seeds = [...] or first_seed = N and count = K "
                f"(1 <= K <= {MAX_SEEDS}), got first_seed={first!r}, count={count!r}"
            )
        seeds = list(range(first, first + count))
    if any(s < 0 for s in seeds):
        raise ValueError(f"{where} seeds: expected integers >= 0")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{where} seeds: a seed is listed twice")
    return tuple(int(s) for s in seeds)


# ---------------------------------------------------------------------------- one job
def simulate_job(job: Job) -> dict[str, Any]:
    """Simulate one job's mission; return its Parquet bytes and label statistics.

    Runs wherever the engine puts it (this process, a worker process, a Ray task); it
    reads no file but the scenario document it is given and writes only a private
    temporary file.
    """
    import numpy as np
    from faultbed.scenarios.schema import parse_scenario

    s = parse_scenario(
        job.doc,
        name=job.scenario,
        source=job.scenario,
        path=None if job.path is None else Path(job.path),
    )
    if job.duration_s is not None:
        s = s.with_duration(job.duration_s)
    if job.twin:
        s = s.twin()
    rec = s.simulate(job.seed, job.mission_index)
    with tempfile.TemporaryDirectory(prefix="faultbed-job-") as tmp:
        p = rec.write(Path(tmp) / "rec.parquet")
        data = p.read_bytes()
    label = np.asarray(rec.label)
    starts = np.flatnonzero(np.diff(np.r_[0, label.astype(np.int8)]) == 1)
    stats = {
        "n_samples": rec.n_samples,
        "duration_s": rec.n_samples / rec.sample_rate_hz,
        "sample_rate_hz": rec.sample_rate_hz,
        "label": {
            "fault_steps": int(label.sum()),
            "ratio": float(label.mean()) if label.size else 0.0,
            "windows": int(starts.size),
            "first_onset_s": float(starts[0] / rec.sample_rate_hz) if starts.size else None,
        },
        "fault_windows": rec.fault_windows,
    }
    return {"file": job.file, "bytes": data, "stats": stats}


# ---------------------------------------------------------------------------- writing
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class _Manifest:
    """manifest.jsonl: one line per recording, appended and fsynced line by line."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, entry: Mapping[str, Any]) -> None:
        line = (json.dumps(entry, sort_keys=True, allow_nan=False) + "\n").encode()
        os.write(self.fd, line)
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


def read_manifest(path: Path) -> list[dict[str, Any]]:
    """The entries of a manifest; a torn last line (a kill mid-append) is left out.

    Raises
    ------
    ValueError
        A line other than the last is not a JSON object (the file is corrupt).
    """
    if not path.is_file():
        return []
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            if not isinstance(entry, dict) or "file" not in entry or "sha256" not in entry:
                raise ValueError("not a manifest entry")
        except ValueError:
            if i == len(lines) - 1:  # torn by a kill: no newline yet, redone below
                break
            raise ValueError(f"{path}: line {i + 1} is not a manifest entry") from None
        out.append(entry)
    return out


# ---------------------------------------------------------------------------- engines
def _run_local(jobs: list[Job], n: int) -> Iterator[dict[str, Any]]:
    if n <= 1:
        for j in jobs:
            yield simulate_job(j)
        return
    # The workers write nothing: stopping them (processes.pool_map) loses nothing.
    yield from pool_map(simulate_job, jobs, n, context="spawn")


def ray_module() -> Any:
    """``import ray``, or one line naming the ``faultbed[ray]`` extra."""
    from faultbed.models.extras import require

    require("ray", extra="ray", what="dataset build --ray")
    import ray

    return ray


def _run_ray(jobs: list[Job], address: str, n: int) -> Iterator[dict[str, Any]]:
    ray = ray_module()
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(
                num_cpus=max(n, 1),
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        started = True
        import threading

        if threading.current_thread() is threading.main_thread():
            # ray.init installs its own SIGTERM handler (sys.exit); ours cancels the tasks
            signal.signal(signal.SIGTERM, raise_terminated)
    task = ray.remote(num_cpus=1, max_retries=2)(simulate_job)
    pending = [task.remote(j) for j in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------- build
@dataclass
class BuildReport:
    """What a build did: files simulated now, verified and kept, and the seconds."""

    out: Path
    written: int
    kept: int
    redone: int
    seconds: float
    total: int


def build_dataset(
    suite: str | Path | Suite,
    out: str | Path,
    *,
    jobs: int = 1,
    ray: str | None = None,
    say: Say | None = None,
) -> BuildReport:
    """Build (or finish building) the dataset of ``suite`` into ``out``.

    Parameters
    ----------
    suite : str, path or Suite
        A built-in suite name, a suite file, or a loaded :class:`Suite`.
    out : path
        The dataset folder (created; a folder holding another suite's dataset or
        other files is refused).
    jobs : int
        Worker processes (with ``ray="local"``: the local Ray instance's CPUs).
    ray : str, optional
        ``"auto"`` (or a cluster address) runs one Ray task per mission on an existing
        cluster; ``"local"`` starts a local Ray instance.
    say : callable, optional
        Receives one progress line per recording.

    Raises
    ------
    ValueError, OSError
        Bad suite, a folder of another suite, a second build on the same folder.
    models.extras.MissingExtra
        ``ray`` given without Ray installed.
    KeyboardInterrupt, faultbed.detector.processes.Terminated
        SIGINT, or SIGTERM / SIGHUP (everything written until then is kept and verified).
    """
    say = say or (lambda s: None)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs!r}")
    if ray is not None:
        ray_module()
    s = suite if isinstance(suite, Suite) else load_suite(suite)
    plan = s.jobs()
    fp = s.fingerprint()
    out = Path(out)
    info_path = out / INFO
    if out.exists() and not out.is_dir():
        raise OSError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(p.name != LOCK for p in out.iterdir()):
        if not info_path.is_file():
            raise OSError(f"{out}: not empty and holds no dataset ({INFO}); use a new folder")
        try:
            old = json.loads(info_path.read_text("utf-8"))
        except (OSError, ValueError):
            raise ValueError(f"{info_path}: unreadable; use a new folder") from None
        if old.get("plan_sha256") != fp:
            raise ValueError(
                f"{out}: holds the dataset of another suite or version of it "
                f"({old.get('suite', {}).get('name', '?')!r}); use a new folder"
            )
    t0 = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"{out}: cannot create ({exc.strerror or exc})") from None
    with FolderLock(out / LOCK), terminate_on_signals():
        for split in s.splits:
            (out / split).mkdir(exist_ok=True)
        # Temporary files of an earlier, killed build (we hold the lock: they are ours).
        for tmp in out.glob("*/.*.tmp"):
            tmp.unlink(missing_ok=True)
        if not info_path.is_file():
            write_bytes(info_path, json.dumps(_info(s, fp), indent=1).encode())
        entries = {e["file"]: e for e in read_manifest(out / MANIFEST)}
        kept: dict[str, dict[str, Any]] = {}
        for j in plan:
            e = entries.get(j.file)
            p = out / j.file
            if e is not None and p.is_file() and _sha256(p) == e["sha256"]:
                kept[j.file] = e
        todo = [j for j in plan if j.file not in kept]
        redone = sum(1 for j in todo if j.file in entries or (out / j.file).exists())
        if kept:
            say(f"{len(kept)} recording(s) verified and kept, {len(todo)} to simulate")
        _rewrite_manifest(out, [kept[j.file] for j in plan if j.file in kept])
        by_file = {j.file: j for j in plan}
        man = _Manifest(out / MANIFEST)
        written, fresh = 0, set()
        try:
            results = _run_ray(todo, ray, jobs) if ray else _run_local(todo, jobs)
            for res in results:
                j = by_file[res["file"]]
                p = out / j.file
                write_bytes(p, res["bytes"])
                entry = _entry(j, res)
                man.append(entry)
                kept[j.file] = entry
                fresh.add(j.file)
                written += 1
                say(f"[{len(kept)}/{len(plan)}] {j.file}")
        finally:
            man.close()
        # Complete: the manifest in plan order, each faulty recording's ground truth
        # (when it has a twin and none is there yet), and the card.
        _rewrite_manifest(out, [kept[j.file] for j in plan])
        _write_truths(out, [kept[j.file] for j in plan], fresh)
        write_bytes(out / CARD, dataset_card(s, out, [kept[j.file] for j in plan]).encode())
    dt = time.perf_counter() - t0
    return BuildReport(out, written, len(plan) - len(todo), redone, dt, len(plan))


def _write_truths(out: Path, entries: list[dict[str, Any]], fresh: set[str]) -> None:
    """``<stem>.truth.json`` beside every faulty recording with a twin
    (:mod:`faultbed.scenarios.truth`): written when missing or when this build wrote
    the recording or its twin anew (``fresh``)."""
    from faultbed.scenarios.truth import truth_path, write_truth

    for e in entries:
        tw = e.get("twin_file")
        if tw and (e["file"] in fresh or tw in fresh or not truth_path(out / e["file"]).is_file()):
            write_truth(out / e["file"], out / tw)


def _rewrite_manifest(out: Path, entries: list[dict[str, Any]]) -> None:
    text = "".join(json.dumps(e, sort_keys=True, allow_nan=False) + "\n" for e in entries)
    write_bytes(out / MANIFEST, text.encode())


def _entry(j: Job, res: Mapping[str, Any]) -> dict[str, Any]:
    st = res["stats"]
    return {
        "file": j.file,
        "sha256": hashlib.sha256(res["bytes"]).hexdigest(),
        "bytes": len(res["bytes"]),
        "split": j.split,
        "scenario": j.scenario,
        "mission": j.mission,
        "seed": j.seed,
        "sim_seed": j.sim_seed,
        "twin": j.twin,
        "twin_of": j.twin_file if j.twin else None,
        "twin_file": None if j.twin else j.twin_file,
        "faults": "" if j.twin else j.faults,
        "duration_s": st["duration_s"],
        "n_samples": st["n_samples"],
        "sample_rate_hz": st["sample_rate_hz"],
        "label": st["label"],
        "fault_windows": st["fault_windows"],
        **({} if j.condition is None else {"condition": j.condition}),
    }


def _version() -> str:
    from faultbed.scenarios.recording import package_version

    return package_version()


def _info(s: Suite, fp: str) -> dict[str, Any]:
    return {
        "format": "faultbed-dataset",
        "format_version": FORMAT_VERSION,
        "suite": {"name": s.name, "description": s.description, "as_given": s.raw},
        "plan_sha256": fp,
        "faultbed_version": _version(),
        "splits": {
            k: [{"scenarios": [sc.ref for sc in scens], "seeds": list(seeds)} for scens, seeds in g]
            for k, g in s.splits.items()
        },
        "simulator_seeds": s.simulator_seeds(),
    }


# ---------------------------------------------------------------------------- card
def _shown(sc: SuiteScenario) -> str:
    """A scenario as the card names it: with its nominal shift's name and fields."""
    if sc.condition is None:
        return sc.scenario.name
    fields = ", ".join(f"{k} = {v}" for k, v in (sc.fields or {}).items())
    return f"{sc.scenario.name} @ {sc.condition} ({fields})"


def dataset_card(s: Suite, out: Path, entries: list[dict[str, Any]]) -> str:
    """The dataset card (README.md) of a complete build."""
    from faultbed.scenarios.recording import Recording

    first = Recording.read(out / entries[0]["file"])
    lines = [
        f"# faultbed dataset: {s.name}",
        "",
        s.description or "",
        "",
        f"Built by `faultbed dataset build` (faultbed {_version()}) from the suite "
        f"`{s.path.name}`; {len(entries)} recordings, "
        f"{sum(e['duration_s'] for e in entries) / 3600:.2f} h at "
        f"{first.sample_rate_hz:g} Hz. Every file is listed in `manifest.jsonl` with its "
        "sha256; `dataset.json` holds the suite as given. The recording format is "
        "faultbed's Parquet (units and descriptions also in each column's Arrow field "
        "metadata).",
        "",
        "## Splits",
        "",
        "Simulator seed = scenario seed + the mission's seed offset; no simulator seed is "
        "in two splits. Detectors fit on `train` (nominal only), take thresholds from "
        "`validation`'s nominal recordings, and are scored on `test`.",
        "",
        "| split | scenarios | scenario seeds | recordings | hours | fault share |",
        "|---|---|---|---|---|---|",
    ]
    for split, groups in s.splits.items():
        es = [e for e in entries if e["split"] == split]
        scens = [sc for g, _ in groups for sc in g]
        seeds = sorted({x for _, ss in groups for x in ss})
        steps = sum(e["n_samples"] for e in es)
        fault = sum(e["label"]["fault_steps"] for e in es)
        lines.append(
            f"| {split} | {', '.join(_shown(sc) for sc in scens)} | {_ranges(seeds)} | "
            f"{len(es)} | {sum(e['duration_s'] for e in es) / 3600:.2f} | "
            f"{fault / steps if steps else 0:.3f} |"
        )
    twins = sum(1 for e in entries if e["twin"])
    lines += [
        "",
        f"Twins: {twins} recordings `*_twin.parquet` are the fault-free twins of faulty "
        "missions (same seed, faults removed: identical to the byte until the first "
        "fault), for false-alarm rates and twin-scored VUS-PR.",
        "",
        "## Faults",
        "",
        "| scenario | mission | kind | profile | target | window (s) | parameters |",
        "|---|---|---|---|---|---|---|",
    ]
    seen = set()
    for e in entries:
        if e["twin"]:
            continue
        for w in e["fault_windows"]:
            key = (e["scenario"], e["mission"], w.get("name"))
            if key in seen:
                continue
            seen.add(key)
            params = ", ".join(f"{k} = {v}" for k, v in (w.get("parameters") or {}).items())
            lines.append(
                f"| {e['scenario']} | {e['mission'] or ''} | {w.get('kind')} | "
                f"{w.get('profile', '')} | {w.get('target') or ''} | "
                f"{w.get('start'):g}-{w.get('end'):g} | {params} |"
            )
    lines += [
        "",
        "## Channels",
        "",
        "Columns `t` (s), then the channels below, then `label` (1 while any fault is "
        "active) and `fault` (active fault names joined by `+`).",
        "",
        "| channel | unit | description | NaN when |",
        "|---|---|---|---|",
    ]
    for c in first.channel_specs():
        lines.append(
            f"| `{c['name']}` | {c.get('unit', '')} | {c.get('description', '')} | "
            f"{c.get('nan_when', '') or ''} |"
        )
    lines += [
        "",
        "## How it was made",
        "",
        "```",
        f"faultbed dataset build {s.path.name} --out DIR",
        "```",
        "",
        "Rebuilding the same suite with the same faultbed version gives the same bytes "
        "(whatever `--jobs` or `--ray`); `faultbed dataset build` on this folder again "
        "verifies every file against its sha256.",
        "",
    ]
    return "\n".join(lines)


def _ranges(seeds: Sequence[int]) -> str:
    seeds = sorted(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


# ---------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class Dataset:
    """A built dataset: its folder and manifest entries (plan order)."""

    root: Path
    entries: tuple[dict[str, Any], ...]
    info: dict[str, Any]

    def split(
        self, name: str, *, twins: bool | None = None, shifted: bool | None = None
    ) -> list[dict[str, Any]]:
        """Entries of one split (``twins``: only twins / only non-twins / both;
        ``shifted``: only / none / also those of a table with a ``condition``)."""
        return [
            e
            for e in self.entries
            if e["split"] == name
            and (twins is None or e["twin"] == twins)
            and (shifted is None or ("condition" in e) == shifted)
        ]

    def path(self, entry: Mapping[str, Any]) -> Path:
        """The recording file of an entry."""
        return self.root / entry["file"]


def load_dataset(root: str | Path, *, verify: bool = False) -> Dataset:
    """Open a dataset built by :func:`build_dataset` (complete: every file listed).

    Raises
    ------
    ValueError, OSError
        Not a dataset folder, an incomplete build, or (``verify``) a file whose
        sha256 differs from the manifest's.
    """
    root = Path(root)
    info_path = root / INFO
    if not info_path.is_file():
        raise OSError(f"{root}: not a faultbed dataset (no {INFO}); build one first")
    try:
        info = json.loads(info_path.read_text("utf-8"))
    except ValueError:
        raise ValueError(f"{info_path}: not valid JSON") from None
    entries = read_manifest(root / MANIFEST)
    if not (root / CARD).is_file() or not entries:
        raise ValueError(f"{root}: the build is not complete; run `faultbed dataset build` again")
    for e in entries:
        p = root / e["file"]
        if not p.is_file():
            raise OSError(f"{p}: listed in {MANIFEST} but missing")
        if verify and _sha256(p) != e["sha256"]:
            raise ValueError(f"{p}: sha256 differs from {MANIFEST}; rebuild the dataset")
    return Dataset(root, tuple(entries), info)
