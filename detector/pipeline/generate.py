"""The generation engine of ``faultbed generate``: simulate a scenario's missions and
write one recording each.

Files are named ``<scenario>[_<mission>]_seed<N>[_twin].parquet`` (the mission part
only for multi-mission scenarios). With ``--count K`` the seeds are N..N+K-1; every
mission of a multi-mission scenario is written for each seed. ``--twin`` also writes
each faulty mission's fault-free twin (missions without faults are their own twin).

Each file is written to a hidden temporary name (``.<file>.<pid>.<random>.tmp``) and
renamed when complete. Ctrl-C, SIGTERM or a failed mission stop every worker at once,
remove their temporary files and exit (130, 143, 2) only once the workers are gone;
workers also die with a parent killed by ``kill -9`` (see :mod:`faultbed.detector.processes`).
Complete recordings written before the signal stay.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from faultbed.detector.console import progress
from faultbed.detector.processes import pool_map

from faultbed.checks import check_int
from faultbed.files import ensure_writable_dir, remove_stale_temp_files

#: Most seeds one call generates (a larger plan is a typo, and would not fit in memory).
MAX_COUNT = 100_000


@dataclass(frozen=True)
class Task:
    """One recording to write: which scenario, mission and seed, and where."""

    source: str
    mission: int
    seed: int
    duration_s: float | None
    twin: bool
    path: Path
    #: one-line faults added to the scenario (:mod:`faultbed.scenarios.inline`)
    faults: tuple[str, ...] = ()


def recording_name(scenario: str, mission: str | None, seed: int, twin: bool = False) -> str:
    """File name of one recording.

    Examples
    --------
    >>> recording_name("paper_test_set", "overload-a", 3, twin=True)
    'paper_test_set_overload-a_seed3_twin.parquet'
    >>> recording_name("power_drain", None, 0)
    'power_drain_seed0.parquet'
    """
    parts = [scenario] + ([mission] if mission else []) + [f"seed{seed}"]
    return "_".join(parts) + ("_twin" if twin else "") + ".parquet"


def plan(
    source: str,
    out: Path,
    seed: int,
    count: int = 1,
    duration_s: float | None = None,
    twin: bool = False,
    faults: tuple[str, ...] = (),
) -> list[Task]:
    """Every recording ``generate`` would write, in order (validates the scenario and
    the one-line ``faults``, added after the duration override).

    Raises
    ------
    ValueError
        Unknown scenario, invalid file, bad seed, count or duration.
    """
    from faultbed.scenarios.schema import load_scenario, scenario_path

    check_int("seed", seed, 0)
    check_int("count", count, 1, MAX_COUNT)
    scenario = load_scenario(source)
    if duration_s is not None:
        scenario = scenario.with_duration(duration_s)
    path = scenario_path(source)
    from faultbed.scenarios.schema import LIBRARY

    # Workers re-load the scenario: a built-in by name, a file by absolute path.
    ref = scenario.name if path.parent == LIBRARY else str(path.resolve())
    faults = tuple(faults)
    scenario = scenario.with_faults(faults)
    tasks = []
    for s in range(seed, seed + count):
        for i, m in enumerate(scenario.missions):
            name = m.name if len(scenario.missions) > 1 else None
            tasks.append(
                Task(
                    ref,
                    i,
                    s,
                    duration_s,
                    False,
                    out / recording_name(scenario.name, name, s),
                    faults,
                )
            )
            if twin and m.faults:
                tasks.append(
                    Task(
                        ref,
                        i,
                        s,
                        duration_s,
                        True,
                        out / recording_name(scenario.name, name, s, twin=True),
                        faults,
                    )
                )
    return tasks


def run_task(task: Task, show_progress: bool = False) -> Path:
    """Simulate one task's mission and write its recording (atomically)."""
    from faultbed.scenarios.schema import load_scenario

    scenario = load_scenario(task.source)
    if task.duration_s is not None:
        scenario = scenario.with_duration(task.duration_s)
    scenario = scenario.with_faults(task.faults)
    if task.twin:
        scenario = scenario.twin()
    rec = scenario.simulate(task.seed, task.mission, progress=show_progress)
    return rec.write(task.path)


def generate_recordings(
    source: str,
    out: str | Path,
    seed: int,
    *,
    count: int = 1,
    duration_s: float | None = None,
    twin: bool = False,
    jobs: int = 1,
    overwrite: bool = False,
    quiet: bool = True,
    faults: tuple[str, ...] = (),
) -> list[Path]:
    """Write the recordings of a scenario for seeds ``seed .. seed + count - 1``.

    Parameters
    ----------
    source : str
        A built-in scenario name or a scenario file path.
    out : path
        Output folder (created if needed).
    jobs : int
        Worker processes (1 runs in this process).
    faults : tuple of str
        One-line faults added to a single-mission scenario
        (:mod:`faultbed.scenarios.inline`); the files are named after the scenario
        and the kinds (``nominal+overload_seed0.parquet``).
    overwrite : bool
        Replace existing files; without it an existing target is an error and
        nothing is written.

    Returns
    -------
    list of Path
        The files written, in plan order.

    Raises
    ------
    ValueError, OSError
        Bad arguments or scenario; unwritable folder; existing files without
        ``overwrite`` (checked before anything is simulated).
    """
    check_int("jobs", jobs, 1)
    out = Path(out)
    tasks = plan(source, out, seed, count, duration_s, twin, faults)
    ensure_writable_dir(out)
    existing = [t.path for t in tasks if t.path.exists()]
    if existing and not overwrite:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise FileExistsError(f"{existing[0]}: already exists{more}; pass --overwrite to replace")
    names = [t.path.name for t in tasks]
    remove_stale_temp_files(out, names)  # left by a writer killed earlier
    jobs = min(jobs, len(tasks))
    if jobs == 1:
        # Ctrl-C or SIGTERM here unwinds through Recording.write, which removes its
        # temporary file: nothing half-written is left.
        single = len(tasks) == 1 and not quiet
        for task in progress(tasks, desc="missions", quiet=quiet or single):
            run_task(task, show_progress=single)
    else:
        # Workers die with the parent; on any interruption they are stopped at once and
        # their temporary files removed before this returns (detector.processes).
        results = pool_map(
            run_task,
            tasks,
            jobs,
            on_stop=lambda pids: remove_stale_temp_files(out, names, pids),
        )
        for _ in progress(results, total=len(tasks), desc="missions", quiet=quiet):
            pass
    write_truths(tasks)
    return [t.path for t in tasks]


def write_truths(tasks: list[Task]) -> list[Path]:
    """The ground truth (:mod:`faultbed.scenarios.truth`) of every faulty recording the
    tasks wrote with its twin, as ``<stem>.truth.json`` beside it."""
    from faultbed.scenarios.truth import write_truth

    twins = {(t.mission, t.seed): t.path for t in tasks if t.twin}
    return [
        write_truth(t.path, twins[(t.mission, t.seed)])
        for t in tasks
        if not t.twin and (t.mission, t.seed) in twins
    ]
