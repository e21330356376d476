"""``faultbed dataset build``: a suite of scenarios x seeds x splits, as a dataset folder.

The library is :mod:`faultbed.detector.pipeline.dataset`; this module only parses, calls and prints.
"""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.group("dataset")
def command() -> None:
    """Build datasets of recordings (train / validation / test) from a suite."""


@command.command("build")
@click.argument("suite", metavar="SUITE")
@click.option(
    "--out",
    "-o",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Dataset folder (created; an unfinished build there is resumed).",
)
@click.option(
    "--jobs",
    "-j",
    default=1,
    type=click.IntRange(min=1),
    show_default=True,
    help="Worker processes (with --ray local: the local Ray instance's CPUs).",
)
@click.option(
    "--ray",
    "ray_address",
    default=None,
    metavar="ADDRESS",
    help="Run one Ray task per mission: 'auto' (the running cluster), an address, "
    "or 'local' (start a local Ray instance). Needs faultbed[ray].",
)
@quiet_option
def build(suite: str, out: Path, jobs: int, ray_address: str | None, quiet: bool) -> None:
    """Build the dataset of SUITE (a built-in suite: tiny, small, large; or a .toml).

    Writes the recordings and twins, manifest.jsonl, dataset.json and the dataset card
    README.md into --out. Rerunning verifies what is there and simulates the rest.
    """
    from faultbed.detector.pipeline.dataset import build_dataset
    from faultbed.detector.processes import Terminated

    try:
        rep = build_dataset(
            suite,
            out,
            jobs=jobs,
            ray=ray_address,
            say=lambda line: echo(line, quiet=quiet),
        )
    except (KeyboardInterrupt, Terminated):
        # faultbed's main reports the signal and exits 128 + its number.
        echo("faultbed: rerun the same command to resume the build", quiet=False)
        raise
    echo(
        f"{rep.total} recording(s) in {rep.out}: {rep.written} simulated, {rep.kept} verified "
        f"and kept ({rep.seconds:.1f} s)",
        quiet=quiet,
    )
    click.echo(str(rep.out))
