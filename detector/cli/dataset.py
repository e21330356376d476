"""``faultbed dataset build``: a suite of scenarios x seeds x splits, as a dataset folder.

The library is :mod:`faultbed.detector.pipeline.dataset`; this module only parses, calls and prints.
"""

from __future__ import annotations

import sys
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
    import signal

    from faultbed.detector.pipeline.dataset import build_dataset, last_signal

    try:
        rep = build_dataset(
            suite,
            out,
            jobs=jobs,
            ray=ray_address,
            say=lambda line: echo(line, quiet=quiet),
        )
    except KeyboardInterrupt as exc:  # our Interrupted, or Ray's re-raise of it
        signum = getattr(exc, "signum", None) or last_signal() or signal.SIGINT
        name = signal.Signals(signum).name
        echo(f"faultbed: stopped by {name}; rerun the same command to resume", quiet=False)
        sys.exit(128 + signum)
    echo(
        f"{rep.total} recording(s) in {rep.out}: {rep.written} simulated, {rep.kept} verified "
        f"and kept ({rep.seconds:.1f} s)",
        quiet=quiet,
    )
    click.echo(str(rep.out))
