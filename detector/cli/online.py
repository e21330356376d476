"""``faultbed online``: parse the options, run the session
(:func:`faultbed.detector.online.session.run_online`), print the final VUS-PR."""

from __future__ import annotations

import os
from pathlib import Path

# The session runs every BLAS call on one thread (threadpoolctl), but OpenBLAS keeps
# buffers for the threads it was loaded for (~7 MB at 2): size it to one, unless the
# caller chose, before this module's imports load numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click
from faultbed.detector.cli.common import output_folder, quiet_option
from faultbed.detector.online.operators import OPERATORS
from faultbed.detector.online.session import MAX_DELAY_S, run_online
from faultbed.detector.online.strategies import strategy_names


@click.command(name="online")
@click.option(
    "--student",
    "student_file",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The Student file written by `faultbed distill`.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Output directory (scores, summary, checkpoint, answer journal).",
)
@click.option(
    "--strategy",
    default="uncertainty",
    show_default=True,
    help=f"When to ask the operator: {', '.join(strategy_names())}, or a strategy class "
    "of your own as module:Class (docs/method.md, 'Your own strategy').",
)
@click.option(
    "--calibration",
    "calibration",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="REC",
    help="Held-out nominal recording(s) that calibrate tau (repeat the option for more): "
    "tau = --tau-scale x the --tau-quantile-quantile of the Student's uncertainty on them.",
)
@click.option(
    "--tau-scale",
    type=float,
    default=1.0,
    show_default=True,
    help="Calibrated tau: multiple of the calibration quantile (> 0).",
)
@click.option(
    "--tau-quantile",
    type=float,
    default=1.0,
    show_default=True,
    help="Calibrated tau: quantile of the calibration uncertainty, in [0, 1] (1 = maximum).",
)
@click.option(
    "--tau",
    type=float,
    default=None,
    help="Explicit uncertainty threshold instead of --calibration (the uncertainty's scale "
    "depends on the Student: a tau for one Student means nothing for another).",
)
@click.option(
    "--p", "p", type=float, default=0.01, show_default=True, help="Random feedback probability."
)
@click.option(
    "--ratio",
    type=float,
    default=4.0,
    show_default=True,
    help="Relative uncertainty: ask when the uncertainty is this many times its running "
    "reference (> 0).",
)
@click.option(
    "--half-life",
    "half_life_s",
    type=float,
    default=20.0,
    show_default=True,
    help="Relative uncertainty: half-life of the running reference (s of scored steps).",
)
@click.option(
    "--share",
    type=float,
    default=0.01,
    show_default=True,
    help="variable, randomized_variable, split, margin: share of the scored steps they "
    "may ask at, in (0, 1].",
)
@click.option(
    "--threshold",
    type=float,
    default=None,
    help="The Student's alarm threshold: scores.parquet's alarm column, a hint at each "
    "alarm's first step, and the score margin's threshold (default: the 99.9 % quantile "
    "of its score on --calibration; no alarms without either).",
)
@click.option(
    "--operator",
    type=click.Choice(OPERATORS),
    default="oracle",
    show_default=True,
    help="The simulated operator answering from the recordings' labels.",
)
@click.option(
    "--flip-prob", type=float, default=0.1, show_default=True, help="Noisy operator flip rate."
)
@click.option(
    "--delay",
    type=float,
    default=2.0,
    show_default=True,
    help=f"Late operator delay (s, at most {MAX_DELAY_S:,.0f}).",
)
@click.option(
    "--budget", type=click.IntRange(min=0), default=None, help="Most answers (default: no limit)."
)
@click.option(
    "--checkpoint-every",
    type=click.IntRange(min=1),
    default=5000,
    show_default=True,
    help="Steps between checkpoints.",
)
@click.option(
    "--fast",
    is_flag=True,
    help="Batch replay between checkpoints (same questions and answers; scores equal to "
    "rounding; much faster for a large Student).",
)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its checkpoint.")
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of random feedback and of the noisy operator.",
)
@click.option(
    "--explain-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write one figure per question into this folder: its top channels over the "
    "last 5 s against their nominal band.",
)
@quiet_option
@click.argument(
    "recordings", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path)
)
def command(
    student_file: Path,
    out: str,
    strategy: str,
    calibration: tuple[Path, ...],
    tau_scale: float,
    tau_quantile: float,
    tau: float | None,
    p: float,
    ratio: float,
    half_life_s: float,
    share: float,
    threshold: float | None,
    operator: str,
    flip_prob: float,
    delay: float,
    budget: int | None,
    checkpoint_every: int,
    fast: bool,
    resume: bool,
    seed: int,
    explain_dir: Path | None,
    quiet: bool,
    recordings: tuple[Path, ...],
) -> None:
    """Replay RECORDINGS (one stream) through the Student, asking a simulated operator.

    With --strategy uncertainty or novelty (or variable, randomized_variable and split,
    whose threshold starts there), tau comes from --calibration (nominal recordings the
    Student was not trained on) or from an explicit --tau. relative asks when the
    uncertainty jumps --ratio times above its running reference; variable,
    randomized_variable, split and margin keep to --share of the scored steps; margin
    asks when the score is near --threshold. Writes scores.parquet and summary.json into
    --out; prints the final VUS-PR.
    """
    folder = output_folder(out)
    options = {
        "strategy": strategy,
        "tau": tau,
        "tau_scale": tau_scale,
        "tau_quantile": tau_quantile,
        "p": p,
        "ratio": ratio,
        "half_life_s": half_life_s,
        "share": share,
        "threshold": threshold,
        "operator": operator,
        "flip_prob": flip_prob,
        "delay_s": delay,
        "budget": budget,
        "checkpoint_every": checkpoint_every,
        "seed": seed,
        "fast": fast,
    }
    summary = run_online(
        student_file,
        list(recordings),
        folder,
        options,
        resume=resume,
        quiet=quiet,
        calibration=list(calibration),
        explain_dir=explain_dir,
    )
    click.echo(
        f"VUS-PR {summary['vus_pr']:.4f} (constant score {summary['vus_pr_constant']:.4f}), "
        f"{summary['interventions']} interventions, {summary['n_steps']} steps -> {folder}"
    )
