"""``faultbed eval``: benchmark detectors (or stored scores) on a built dataset.

The library is :mod:`faultbed.detector.evaluation.evaluate`; this module only parses, calls and
prints.
"""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.command("eval")
@click.argument("dataset", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--detector",
    "-d",
    "specs",
    multiple=True,
    metavar="MODULE:CLASS",
    help=(
        "A detector class (fit/score/causal; repeatable), e.g. "
        "faultbed.detector.evaluation.adapters:IForest."
    ),
)
@click.option(
    "--scores",
    "score_dirs",
    multiple=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="A folder of scores computed elsewhere: <recording stem>.npy or .csv (repeatable).",
)
@click.option(
    "--out",
    "-o",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for leaderboard.md, leaderboard.json and leaderboard.png.",
)
@quiet_option
def command(
    dataset: Path, specs: tuple[str, ...], score_dirs: tuple[Path, ...], out: Path, quiet: bool
) -> None:
    """Fit each detector on DATASET's train split, score its test split, write a leaderboard.

    DATASET is a folder written by `faultbed dataset build`. The leaderboard's table is
    printed on stdout.
    """
    from faultbed.detector.evaluation.evaluate import ScoreFiles, evaluate, load_detector

    if not specs and not score_dirs:
        raise click.UsageError("give at least one --detector or --scores")
    dets = [load_detector(s) for s in specs] + [ScoreFiles(d) for d in score_dirs]
    board = evaluate(dataset, dets, out=out, say=lambda line: echo(line, quiet=quiet))
    click.echo(board.markdown(), nl=False)
    echo(f"wrote {out / 'leaderboard.md'}, leaderboard.json and leaderboard.png", quiet=quiet)
