"""``faultbed generate``: parse the options, run the generation engine
(:mod:`faultbed.detector.pipeline.generate`), print the files written."""

from __future__ import annotations

import math

import click
from faultbed.detector.cli.common import output_folder, quiet_option
from faultbed.detector.console import echo
from faultbed.detector.pipeline.generate import MAX_COUNT, generate_recordings

from faultbed.checks import check_int
from faultbed.clock import SAMPLE_PERIOD_S


def _parse_int(name: str, text: str, low: int, high: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        check_int(f"--{name}", text, low, high)  # a str: always refused, naming the range
    return value


def _parse_duration(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= SAMPLE_PERIOD_S):
        raise ValueError(
            f"--duration: expected a number of seconds >= {SAMPLE_PERIOD_S:g}, got {text!r}"
        )
    return value


@click.command("generate")
@click.option(
    "--scenario",
    "-s",
    "source",
    required=True,
    metavar="NAME|FILE",
    help="Built-in scenario name (`faultbed scenarios list`) or a .toml file.",
)
@click.option("--seed", required=True, metavar="N", help="First seed (integer >= 0).")
@click.option(
    "--duration",
    metavar="S",
    default=None,
    help="Override every mission's duration (s); fault windows are rescaled.",
)
@click.option(
    "--count",
    default="1",
    metavar="K",
    show_default=True,
    help=f"Number of seeds: N, N+1, ..., N+K-1 (at most {MAX_COUNT:,}).",
)
@click.option("--jobs", "-j", default="1", metavar="J", show_default=True, help="Worker processes.")
@click.option(
    "--fault",
    "faults",
    multiple=True,
    metavar="KIND:K=V,...",
    help="Add a fault on one line, e.g. 'overload:start=60,duration=30,mass_kg=25' "
    "(repeat for more; docs/scenario-format.md, 'One-line faults').",
)
@click.option(
    "--twin",
    is_flag=True,
    help="Also write each faulty mission's fault-free twin, and the ground truth the two "
    "give (SCENARIO_seedN.truth.json: the channels each fault moved, when it is observable).",
)
@click.option("--overwrite", is_flag=True, help="Replace existing recordings.")
@click.option(
    "--out",
    "-o",
    required=True,
    type=click.Path(file_okay=False),
    help="Output folder (created if needed).",
)
@quiet_option
def command(
    source: str,
    seed: str,
    duration: str | None,
    count: str,
    jobs: str,
    faults: tuple[str, ...],
    twin: bool,
    overwrite: bool,
    out: str,
    quiet: bool,
) -> None:
    """Simulate missions of a scenario and write one Parquet recording each.

    Files are named SCENARIO[_MISSION]_seedN[_twin].parquet (SCENARIO+KIND... with
    --fault); the paths written are printed on stdout.
    """
    folder = output_folder(out)
    paths = generate_recordings(
        source,
        folder,
        _parse_int("seed", seed, 0),
        count=_parse_int("count", count, 1, MAX_COUNT),
        duration_s=_parse_duration(duration),
        twin=twin,
        jobs=_parse_int("jobs", jobs, 1),
        overwrite=overwrite,
        quiet=quiet,
        faults=faults,
    )
    for p in paths:
        click.echo(str(p))
    echo(f"wrote {len(paths)} recording(s) to {folder}", quiet=quiet)
