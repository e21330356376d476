"""``faultbed teacher``: fit a Teacher on nominal recordings, or score recordings.

``faultbed teacher fit --recordings DIR|FILE ... --out DIR`` fits a Teacher
(``tspulse`` by default, ``pca``, ``ensemble`` or ``residual``) on every recording
given (a folder means its ``*.parquet`` files, score files excluded) and saves it to
``--out``.

``faultbed teacher pretrain --out DIR`` simulates a corpus of nominal missions
(:mod:`faultbed.detector.pipeline.corpus`, seeds 9,000,000 + i) and pretrains TSPulse on it
(:mod:`faultbed.models.teacher.pretrain`), writing ``config.json``, ``model.safetensors`` and
a ``manifest.json`` that records the corpus, the run and the command reproducing it.

``faultbed teacher score --teacher DIR RECORDING ...`` writes, for each recording
``NAME.parquet``, a file ``NAME.scores.parquet`` beside it (or into ``--out DIR``)
with columns ``t`` (float64 seconds, as in the recording) and ``score`` (float64, one
finite value per step, higher = more anomalous), and Parquet metadata ``faultbed``
naming the Teacher. Files are written atomically; an existing score file is replaced
only once the new one is complete.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo, progress
from faultbed.detector.pipeline.scores import (
    expand_recordings,
    read_recording,
    scores_path,
    select_channels,
    write_scores,
)
from faultbed.models.teacher.pretrain import pretrain_defaults

from faultbed.files import ensure_writable_dir


class _TeacherKind(click.Choice):
    """The registered Teacher kinds, read when used: a kind registered later counts."""

    def __init__(self) -> None:
        super().__init__(())

    @property
    def choices(self) -> tuple[str, ...]:  # type: ignore[override]
        from faultbed.models.teacher import teacher_kinds

        return teacher_kinds()

    @choices.setter
    def choices(self, value: object) -> None:  # click.Choice.__init__ assigns it
        pass


@click.group(name="teacher")
def command() -> None:
    """Fit a Teacher on nominal recordings, or score recordings with one."""


@command.command(name="fit")
@click.option(
    "--recordings",
    "recordings",
    multiple=True,
    required=True,
    help="Nominal recording file or folder of recordings (repeatable).",
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Teacher directory.")
@click.option(
    "--teacher",
    "kind",
    type=_TeacherKind(),
    default="tspulse",
    show_default=True,
    help="Which Teacher.",
)
@click.option(
    "--weights",
    type=click.Path(path_type=Path),
    default=None,
    help="Local Hugging Face directory with pretrained TSPulse weights.",
)
@click.option(
    "--time-budget",
    "time_budget",
    type=float,
    default=None,
    help="Training budget in seconds (TSPulse; default 240).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed.")
@quiet_option
def fit_command(
    recordings: tuple[str, ...],
    out: Path,
    kind: str,
    weights: Path | None,
    time_budget: float | None,
    seed: int,
    quiet: bool,
) -> None:
    """Fit a Teacher on nominal recordings and save it to --out."""
    from faultbed.models.teacher import make_teacher

    if weights is not None and kind not in ("tspulse", "ensemble"):
        raise ValueError(f"--weights applies to the tspulse and ensemble Teachers, not {kind}")
    if time_budget is not None and not (math.isfinite(time_budget) and time_budget > 0):
        # NaN compared false with every deadline: training never stopped.
        raise ValueError(
            f"--time-budget: expected a finite number of seconds > 0, got {time_budget}"
        )
    files = expand_recordings(recordings)
    series, channels = [], None
    for path in progress(files, desc="reading", quiet=quiet):
        rec = read_recording(path)
        if channels is None:
            channels = tuple(rec.channels)
        elif tuple(rec.channels) != channels:
            other = set(rec.channels) ^ set(channels)
            which = f"channel {sorted(other)[0]!r}" if other else "channel order"
            raise ValueError(f"{path}: {which} differs from {files[0]}")
        if int(rec.label.sum()):
            echo(
                f"warning: {path} has {int(rec.label.sum())} faulty steps; "
                "the Teacher treats its training data as nominal",
                quiet=quiet,
            )
        series.append(rec.data)
    # Checked before the long fit, created only once the inputs are known to be good.
    ensure_writable_dir(out)
    cfg = {}
    if weights is not None:
        cfg = {"weights": weights} if kind == "tspulse" else {"tspulse": {"weights": weights}}
    teacher = make_teacher(kind, channels, **cfg)
    t0 = time.perf_counter()
    teacher.fit(series, seed=seed, time_budget_s=time_budget, progress=not quiet)
    teacher.save(out)
    steps = sum(x.shape[0] for x in series)
    click.echo(
        f"{kind} Teacher fitted on {len(series)} recordings ({steps} steps x {len(channels)} "
        f"channels) in {time.perf_counter() - t0:.1f} s -> {out}"
    )


@command.command(name="score")
@click.option(
    "--teacher",
    "teacher_dir",
    type=click.Path(path_type=Path),
    required=True,
    help="Teacher directory written by `faultbed teacher fit`.",
)
@click.argument("recordings", nargs=-1, required=True)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder for the score files (default: beside each recording).",
)
@quiet_option
def score_command(
    teacher_dir: Path, recordings: tuple[str, ...], out: Path | None, quiet: bool
) -> None:
    """Score every step of each recording; write NAME.scores.parquet files."""
    from faultbed.models.teacher import load_teacher

    teacher = load_teacher(teacher_dir)
    files = expand_recordings(recordings)
    if out is not None:
        ensure_writable_dir(out)
    t0 = time.perf_counter()
    cells = 0
    written = []
    for path in progress(files, desc="scoring", quiet=quiet):
        rec = read_recording(path)
        x = select_channels(rec, tuple(teacher.channels), path)
        if x.shape[0] < teacher.min_length:
            raise ValueError(
                f"{path}: {x.shape[0]} steps is shorter than the Teacher's window of "
                f"{teacher.min_length}"
            )
        score = teacher.score(x)
        meta = {"teacher": teacher.kind, "teacher_dir": str(teacher_dir), "recording": path.name}
        written.append(write_scores(scores_path(path, out), rec.t, score, meta))
        cells += x.size
    dt = time.perf_counter() - t0
    where = out if out is not None else "beside the recordings"
    click.echo(
        f"scored {len(written)} recordings with the {teacher.kind} Teacher in {dt:.1f} s "
        f"({cells / max(dt, 1e-9):,.0f} channel-steps/s) -> {where}"
    )


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


def _positive_finite(name: str, value: float | None) -> None:
    import math

    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number of seconds, got {value}")


# One declaration of each default: pretrain_tspulse's own keywords.
_PRETRAIN = pretrain_defaults()


@command.command(name="pretrain")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Weights directory.")
@click.option("--missions", type=int, default=48, show_default=True, help="Corpus missions.")
@click.option(
    "--val-missions",
    type=int,
    default=8,
    show_default=True,
    help="Corpus missions held out for validation (early stopping).",
)
@click.option(
    "--duration", type=float, default=180.0, show_default=True, help="Mission length (s)."
)
@click.option(
    "--first-seed",
    type=int,
    default=None,
    help="Seed of the first corpus mission (default 9,000,000).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Training seed.")
@click.option(
    "--max-time",
    "max_time",
    type=float,
    default=_PRETRAIN["max_time_s"],
    show_default=True,
    help="Training time cap (s), corpus simulation excluded.",
)
@click.option("--max-steps", type=int, default=None, help="Training step cap.")
@click.option(
    "--patience",
    type=int,
    default=_PRETRAIN["patience"],
    show_default=True,
    help="Evaluations without improvement before stopping.",
)
@click.option(
    "--eval-every",
    type=int,
    default=_PRETRAIN["eval_every"],
    show_default=True,
    help="Steps between validation losses.",
)
@click.option(
    "--batch-windows",
    type=int,
    default=_PRETRAIN["batch_windows"],
    show_default=True,
    help="Windows per batch.",
)
@click.option(
    "--val-windows",
    type=int,
    default=_PRETRAIN["val_windows"],
    show_default=True,
    help="Validation windows.",
)
@click.option("--lr", type=float, default=_PRETRAIN["lr"], show_default=True, help="Learning rate.")
@click.option(
    "--context",
    "context_length",
    type=int,
    default=_PRETRAIN["context_length"],
    show_default=True,
    help="Context length (steps).",
)
@click.option(
    "--patch",
    "patch_length",
    type=int,
    default=_PRETRAIN["patch_length"],
    show_default=True,
    help="Patch length (steps).",
)
@click.option(
    "--d-model", type=int, default=_PRETRAIN["d_model"], show_default=True, help="Model width."
)
@click.option(
    "--layers",
    "num_layers",
    type=int,
    default=_PRETRAIN["num_layers"],
    show_default=True,
    help="Encoder layers.",
)
@click.option(
    "--decoder-layers",
    type=int,
    default=_PRETRAIN["decoder_num_layers"],
    show_default=True,
    help="Decoder layers.",
)
@click.option(
    "--mode",
    type=click.Choice(["mix_channel", "common_channel"]),
    default=_PRETRAIN["mode"],
    show_default=True,
    help="Channel mixing (mix_channel) or channel-independent.",
)
@click.option(
    "--revin/--no-revin", default=_PRETRAIN["revin"], show_default=True, help="Per-window RevIN."
)
@click.option(
    "--device",
    type=click.Choice(["cpu", "cuda", "auto"]),
    default=_PRETRAIN["device"],
    show_default=True,
    help="Where to train (auto: CUDA when torch sees a GPU).",
)
@click.option(
    "--threads",
    type=int,
    default=_PRETRAIN["threads"],
    show_default=True,
    help="torch CPU threads (1: the same weights on any core count, and no thread "
    "spinning on a busy machine).",
)
@quiet_option
def pretrain_command(
    out: Path,
    missions: int,
    val_missions: int,
    duration: float,
    first_seed: int | None,
    seed: int,
    max_time: float,
    max_steps: int | None,
    patience: int,
    eval_every: int,
    batch_windows: int,
    val_windows: int,
    lr: float,
    context_length: int,
    patch_length: int,
    d_model: int,
    num_layers: int,
    decoder_layers: int,
    mode: str,
    revin: bool,
    device: str,
    threads: int,
    quiet: bool,
) -> None:
    """Pretrain TSPulse on simulated nominal missions; write weights + manifest."""
    import math

    from faultbed.detector.pipeline.corpus import CORPUS_SEED, SCENARIO, build_corpus
    from faultbed.models.teacher.duplicates import independent_channels
    from faultbed.models.teacher.pretrain import pretrain_tspulse, write_pretrained

    _positive_finite("--max-time", max_time)
    _positive_finite("--duration", duration)
    if not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"--lr must be a positive finite number, got {lr}")
    for name, v, lo in (
        ("--missions", missions, 2),
        ("--val-missions", val_missions, 1),
        ("--patience", patience, 1),
        ("--eval-every", eval_every, 1),
        ("--batch-windows", batch_windows, 1),
        ("--val-windows", val_windows, 1),
        ("--max-steps", max_steps, 1),
        ("--threads", threads, 1),
    ):
        if v is not None and v < lo:
            raise ValueError(f"{name} must be at least {lo}, got {v}")
    if val_missions >= missions:
        raise ValueError(
            f"--val-missions ({val_missions}) must leave training missions of --missions "
            f"({missions})"
        )
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError("--device cuda: torch sees no GPU on this machine")
    first = CORPUS_SEED if first_seed is None else first_seed
    ensure_writable_dir(out)
    t0 = time.perf_counter()
    series, channels, specs = build_corpus(
        missions, first_seed=first, duration_s=duration, progress=not quiet
    )
    sim_s = time.perf_counter() - t0
    # Every Teacher reads only the independent channels (make_teacher drops the
    # simulator's duplicates); a channel-mixing model must be trained on exactly those.
    kept = independent_channels(channels)
    cols = [channels.index(c) for c in kept]
    dropped = [c for c in channels if c not in kept]
    series = [x[:, cols] for x in series]
    channels = kept
    n_train = missions - val_missions
    settings = {
        "seed": seed,
        "max_time_s": max_time,
        "max_steps": max_steps,
        "patience": patience,
        "eval_every": eval_every,
        "batch_windows": batch_windows,
        "val_windows": val_windows,
        "lr": lr,
        "objective": "masked reconstruction (TSPulse loss on masked patches, time + FFT)",
    }
    teacher, summary = pretrain_tspulse(
        series[:n_train],
        series[n_train:],
        channels,
        seed=seed,
        mode=mode,
        revin=revin,
        context_length=context_length,
        patch_length=patch_length,
        d_model=d_model,
        num_layers=num_layers,
        decoder_num_layers=decoder_layers,
        max_steps=max_steps,
        max_time_s=max_time,
        patience=patience,
        eval_every=eval_every,
        batch_windows=batch_windows,
        val_windows=val_windows,
        lr=lr,
        device=device,
        threads=threads,
        progress=not quiet,
    )
    wall = time.perf_counter() - t0
    command = (
        f"faultbed teacher pretrain --out {out} --missions {missions} "
        f"--val-missions {val_missions} --duration {duration:g} --first-seed {first} "
        f"--seed {seed} --max-time {max_time:g}"
        + (f" --max-steps {max_steps}" if max_steps is not None else "")
        + f" --patience {patience} --eval-every {eval_every} --batch-windows {batch_windows}"
        f" --val-windows {val_windows} --lr {lr:g} --context {context_length}"
        f" --patch {patch_length}"
        f" --d-model {d_model} --layers {num_layers} --decoder-layers {decoder_layers}"
        f" --mode {mode} {'--revin' if revin else '--no-revin'} --device {device}"
        f" --threads {threads}"
    )
    # The time cap depends on the machine's load; the step count reached does not.
    reproduce = command.replace(f"--max-time {max_time:g}", "--max-time 100000")
    if max_steps is None:
        reproduce = reproduce.replace(
            " --patience", f" --max-steps {summary['steps']} --patience", 1
        )
    settings["reproduce"] = reproduce
    corpus = {
        "scenario": SCENARIO,
        "duration_s": duration,
        "steps_per_mission": int(series[0].shape[0]),
        "train_seeds": [m["seed"] for m in specs[:n_train]],
        "val_seeds": [m["seed"] for m in specs[n_train:]],
        "missions": specs,
        "dropped_duplicate_channels": dropped,
        "simulation_s": round(sim_s, 1),
    }
    summary["wall_s_total"] = round(wall, 1)
    doc = write_pretrained(
        teacher, out, summary=summary, corpus=corpus, command=command, settings=settings
    )
    click.echo(
        f"TSPulse pretrained on {n_train}+{val_missions} nominal missions "
        f"({len(channels)} channels): {summary['steps']} steps, stopped by "
        f"{summary['stopped']}, best val loss {_fmt(summary['best_val_loss'])}, "
        f"{wall:.0f} s in all -> {out} (sha256 {doc['sha256']['model.safetensors'][:12]}...)"
    )
