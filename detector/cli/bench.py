"""``faultbed bench``: measure speed and memory, write BENCHMARKS.md and benchmarks.json."""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.command(name="bench")
@click.option("--quick", is_flag=True, help="Fewer sizes and repeats (under two minutes).")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("BENCHMARKS.md"),
    show_default=True,
    help="Markdown file to write; benchmarks.json goes beside it.",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the random inputs.",
)
@click.option(
    "--only",
    multiple=True,
    metavar="NAME",
    help="Measure only this row group (repeat for more): rls, student, teacher, sim, "
    "teacher-throughput, residual, replay, vus, memory, online-stream, river; or a whole job, "
    "never measured unless named: run-quick, run-default (faultbed run from an empty "
    "cache, minutes), suite (the default test suite, from a checkout), check-student "
    "(faultbed check on the tiny suite with a quick run's Student). The rows measured "
    "replace those of the same name in an existing benchmarks.json; the others are kept, "
    "and every whole job joins its history.",
)
@click.option(
    "--keep",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Keep each whole job's log here, and a run's output and cache (its report and "
    "results.json) under DIR/<job>/ (a temporary folder, deleted, otherwise).",
)
@quiet_option
def command(
    quick: bool, out: Path, seed: int, only: tuple[str, ...], keep: Path | None, quiet: bool
) -> None:
    """Measure the Student's streaming step, the RLS update against k, the Teacher,
    the simulator, VUS-PR against TSB-AD and the online process's memory."""
    from faultbed.detector.bench.run import JOBS, MEASUREMENTS, run_bench

    if out.parent and not out.parent.exists():
        raise OSError(f"{out.parent}: no such directory")
    unknown = [o for o in only if o not in MEASUREMENTS + JOBS]
    if unknown:
        raise click.BadParameter(
            f"unknown measurement {unknown[0]!r}; choose from {', '.join(MEASUREMENTS + JOBS)}",
            param_hint="--only",
        )
    res = run_bench(
        quick,
        out=out,
        progress=lambda s: echo(f"bench: {s}", quiet=quiet),
        seed=seed,
        only=only or None,
        keep=keep,
    )
    failed = [r["name"] for sec in ("table1", "table2", "other") for r in res[sec] if "error" in r]
    for c in res["checks"]:
        echo(f"{'met    ' if c['met'] else 'NOT met'} {c['what']} ({c['detail']})", quiet=quiet)
    seconds = (res.get("updates") or [res])[-1]["seconds"]  # this run's, after a merge
    click.echo(f"wrote {out} and {out.with_name('benchmarks.json')} in {seconds:.0f} s")
    if failed:
        raise ValueError(f"{len(failed)} measurement(s) failed: {', '.join(failed)}")
