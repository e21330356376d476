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
    "--online",
    "online",
    multiple=True,
    metavar="MODULE:CLASS[(KEY=VALUE,...)]",
    help="An online method (reset/score_one/wants_label/learn_one; repeatable), replayed "
    "with a simulated operator (docs/benchmark-your-online-method.md); options in "
    "parentheses are passed to its constructor.",
)
@click.option(
    "--operator",
    type=click.Choice(["late", "instant", "noisy"]),
    default="late",
    show_default=True,
    help="With --online: who answers the questions.",
)
@click.option(
    "--delay", type=float, default=2.0, show_default=True, help="With --online: late answers (s)."
)
@click.option(
    "--flip-prob",
    type=float,
    default=0.1,
    show_default=True,
    help="With --online --operator noisy: chance an answer is wrong.",
)
@click.option("--budget", type=int, default=None, help="With --online: most answers per stream.")
@click.option(
    "--lifelong/--no-lifelong",
    default=None,
    help="With --online: add the lifelong figures (learning, forgetting, questions and "
    "false alarms per hour; docs/lifelong.md) and lifelong.png. Default: when a test "
    "stream lasts an hour or more.",
)
@click.option(
    "--resume",
    is_flag=True,
    help="With --online: continue an interrupted evaluation from the checkpoints it "
    "left in --out (OUT/checkpoints; removed when the leaderboard is written).",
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
    dataset: Path,
    specs: tuple[str, ...],
    score_dirs: tuple[Path, ...],
    online: tuple[str, ...],
    operator: str,
    delay: float,
    flip_prob: float,
    budget: int | None,
    lifelong: bool | None,
    resume: bool,
    out: Path,
    quiet: bool,
) -> None:
    """Fit each detector on DATASET's train split, score its test split, write a leaderboard.

    DATASET is a folder written by `faultbed dataset build`. With --online, replay online
    methods instead, asking a simulated operator; every replay is kept in OUT/checkpoints
    as it goes, so --resume continues an interrupted one. The leaderboard's table is
    printed on stdout.
    """
    from faultbed.detector.evaluation.evaluate import ScoreFiles, evaluate, load_detector

    if lifelong is not None and not online:
        raise click.UsageError("--lifelong goes with --online")
    if resume and not online:
        raise click.UsageError("--resume goes with --online")
    if online:
        if specs or score_dirs:
            raise click.UsageError("--online replaces --detector and --scores: give one kind")
        from faultbed.detector.evaluation.online_eval import evaluate_online

        board = evaluate_online(
            dataset,
            list(online),
            operator=operator,
            delay_s=delay,
            flip_prob=flip_prob,
            budget=budget,
            out=out,
            say=lambda line: echo(line, quiet=quiet),
            lifelong=lifelong,
            checkpoint=out / "checkpoints",
            resume=resume,
        )
        click.echo(board.markdown(), nl=False)
        extra = ", lifelong.png" if "lifelong" in board.info else ""
        echo(
            f"wrote {out / 'leaderboard.md'}, leaderboard.json, leaderboard.png{extra}",
            quiet=quiet,
        )
        return
    if not specs and not score_dirs:
        raise click.UsageError("give at least one --detector, --scores or --online")
    dets = [load_detector(s) for s in specs] + [ScoreFiles(d) for d in score_dirs]
    board = evaluate(dataset, dets, out=out, say=lambda line: echo(line, quiet=quiet))
    click.echo(board.markdown(), nl=False)
    echo(f"wrote {out / 'leaderboard.md'}, leaderboard.json and leaderboard.png", quiet=quiet)
