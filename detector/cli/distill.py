"""``faultbed distill``: augment -> Teacher scores -> pseudo-labels -> Student file.

``faultbed distill --recordings DIR --teacher DIR --out student.npz`` reads every
nominal recording of ``DIR`` (its ``*.parquet`` files, score files excluded), takes
the Teacher's channels from each (in the Teacher's order), makes ``--n-aug``
augmented copies of each, scores all of them with the Teacher, fits the Student on
the pseudo-labels and writes it to ``--out`` (one ``.npz``, written atomically). It
prints the Student-vs-Teacher correlation on held-out windows.
"""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.command(name="distill")
@click.option(
    "--recordings",
    "recordings",
    required=True,
    multiple=True,
    type=click.Path(path_type=Path),
    help="A folder of nominal recordings (*.parquet), or recording files; repeatable.",
)
@click.option(
    "--teacher",
    "teacher_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="A fitted Teacher directory (`faultbed teacher fit`).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The Student file to write (.npz).",
)
@click.option(
    "--n-aug",
    type=click.IntRange(min=0),
    default=6,
    show_default=True,
    help="Augmented copies per recording.",
)
@click.option(
    "--window",
    type=click.IntRange(min=9),
    default=100,
    show_default=True,
    help="Student window length L (steps).",
)
@click.option(
    "--kernels",
    type=click.IntRange(min=84),
    default=2000,
    show_default=True,
    help="MiniRocket kernels (rounded down to a multiple of 84).",
)
@click.option(
    "--lam",
    type=click.FloatRange(0.0, 1.0, min_open=True),
    default=0.99,
    show_default=True,
    help="RLS forgetting factor.",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the augmentation and of the Student.",
)
@quiet_option
def command(
    recordings: tuple[Path, ...],
    teacher_dir: Path,
    out: Path,
    n_aug: int,
    window: int,
    kernels: int,
    lam: float,
    seed: int,
    quiet: bool,
) -> None:
    """Distil a Teacher into a Student on nominal recordings."""
    from faultbed.detector.pipeline.scores import (
        expand_recordings,
        read_recording,
        select_channels,
    )
    from faultbed.models.distill import distill
    from faultbed.models.student import StudentConfig
    from faultbed.models.teacher import load_teacher

    if not teacher_dir.is_dir():
        raise OSError(f"{teacher_dir}: no such Teacher directory")
    if out.exists() and out.is_dir():
        raise OSError(f"{out}: is a directory, expected a file name")
    if not out.parent.exists():
        raise OSError(f"{out.parent}: no such directory for the Student file")
    files = expand_recordings(tuple(str(r) for r in recordings))
    teacher = load_teacher(teacher_dir)
    channels = tuple(teacher.channels)
    need = max(window, int(getattr(teacher, "min_length", 1)))
    series = []
    for path in files:
        rec = read_recording(path)
        x = select_channels(rec, channels, path)
        if x.shape[0] < need:
            raise ValueError(
                f"{path}: {x.shape[0]} samples, shorter than the window ({need} samples)"
            )
        series.append(x)
    echo(
        f"{len(series)} recordings, {len(channels)} channels; Teacher {teacher.kind}; "
        f"{n_aug} augmented copies each",
        quiet=quiet,
    )
    cfg = StudentConfig(window=window, n_kernels=kernels, lam=lam, channels=channels)
    student, report = distill(
        series, teacher, n_aug=n_aug, config=cfg, seed=seed, progress=not quiet
    )
    student.save(out)
    echo(report.summary(), quiet=quiet)
    click.echo(str(out))
