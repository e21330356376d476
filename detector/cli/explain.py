"""``faultbed explain``: a Student's top channels at given steps of a recording, or,
with its fault-free twin, how often they name what the fault moved
(:mod:`faultbed.models.attribution`, :mod:`faultbed.detector.evaluation.explain`)."""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.command("explain")
@click.argument("student", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("recording", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--step", "steps", multiple=True, type=int, help="A step to explain (repeatable).")
@click.option(
    "--twin",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The recording's fault-free twin: score the routes against its truth.",
)
@click.option(
    "--teacher",
    "teacher_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="With --twin: also score this Teacher's own channel attribution.",
)
@click.option("--top", "k", type=int, default=3, show_default=True, help="Channels per step.")
@click.option("--every", type=float, default=1.0, show_default=True,
              help="With --twin: seconds between the probe steps inside each window.")  # fmt: skip
@quiet_option
def command(
    student: Path,
    recording: Path,
    steps: tuple[int, ...],
    twin: Path | None,
    teacher_dir: Path | None,
    k: int,
    every: float,
    quiet: bool,
) -> None:
    """Explain STUDENT's score on RECORDING: the top channels of each --step (occlusion,
    the head's contributions, the uncertainty's and largest z), and with --twin the hit
    rate of each route per fault window."""
    from faultbed.models.attribution import head, occlusion, top_channels, uncertainty, zscore
    from faultbed.models.student import Student
    from faultbed.scenarios.recording import Recording

    if k < 1:
        raise ValueError(f"--top: expected at least 1 channel, got {k}")
    if not every > 0:
        raise ValueError(f"--every: expected a positive number of seconds, got {every}")
    if not steps and twin is None:
        raise click.UsageError("give --step STEP (repeatable) and/or --twin TWIN")
    if teacher_dir is not None and twin is None:
        raise click.UsageError("--teacher scores the Teacher against the truth: give --twin TWIN")
    st = Student.load(student)
    rec = Recording.read(recording)
    missing = [c for c in st.channels if c not in rec.channels]
    if missing:
        raise ValueError(f"{recording}: lacks the Student's channel {missing[0]!r}")
    x = rec.data[:, [list(rec.channels).index(c) for c in st.channels]]
    for s in steps:
        routes = (("occlusion", occlusion), ("head", head), ("uncertainty", uncertainty),
                  ("largest z", zscore))  # fmt: skip
        for route, fn in routes:
            top = top_channels(fn(st, x, s), st.channels, k)
            text = ", ".join(f"{c} {share:.0%}" for c, share in top)
            click.echo(f"step {s} ({s / rec.sample_rate_hz:.2f} s), {route}: {text}")
    if twin is not None:
        from faultbed.detector.evaluation.explain import explain_recording

        teacher = None
        if teacher_dir is not None:
            from faultbed.models.teacher import load_teacher

            teacher = load_teacher(teacher_dir)
            missing = [c for c in teacher.channels if c not in rec.channels]
            if missing:
                raise ValueError(f"{recording}: lacks the Teacher's channel {missing[0]!r}")
        rows = explain_recording(st, rec, Recording.read(twin), k=k, every_s=every, teacher=teacher)
        extra = ["Teacher", "random (Teacher's channels)"] if teacher is not None else []
        cols = ["window", "kind", "probes", "occlusion", "head", "uncertainty", "largest z",
                f"random (top {k})"]  # fmt: skip
        click.echo("| " + " | ".join([*cols, *extra]) + " |")
        click.echo("|" + "---|" * (len(cols) + len(extra)))
        keys = ["occlusion", "head", "uncertainty", "zscore", "random"]
        keys += ["teacher", "teacher_random"] if teacher is not None else []
        for r in rows:
            cells = [r["window"], r["kind"], str(r["probes"])] + [f"{r[q]:.2f}" for q in keys]
            click.echo("| " + " | ".join(cells) + " |")
        if not rows:
            echo("no fault window long enough for a probe", quiet=quiet)
