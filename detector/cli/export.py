"""``faultbed export``: recordings for other tools, a Student's arrays, a run's results.

Recordings (``docs/export.md`` has the formats, topics, fields, units and conventions):

- ``rosbag REC... --out DIR``: one ROS 2 bag folder per recording (MCAP storage, CDR,
  standard messages), for Foxglove, PlotJuggler and ``ros2 bag play``;
- ``csv REC... --out DIR``: the recording's columns as CSV, metadata in a JSON sidecar;
- ``tsb-ad REC... --out DIR``: TSB-AD's CSV layout (channels, then ``Label``).

Every output is written under a temporary name and renamed when complete; an
existing output is refused unless ``--force``.

``student FILE --out DIR`` (also ``--student FILE --out DIR``) writes what an
embedded (C, C++, Rust) implementation of the online Student needs, in formats any
of them reads without Python:

- ``manifest.json``: format, version, window L, channels in order, feature count,
  the RLS scalars, the answer mapping, and for every array its file, dtype
  (little-endian), shape and C order;
- one ``.npy`` file per array (a 128-byte-aligned text header, then the raw
  little-endian data) and the same bytes without header as ``.bin``.

``results RUN_DIR --out DIR`` (also ``--results RUN_DIR --out DIR``) writes the run's
tables as CSV: ``methods.csv`` (one row per Teacher and method) and ``curves.csv``
(cumulative VUS-PR per method and its twin, every evaluation step).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np
from faultbed.detector.cli.common import echo, ensure_writable_dir, progress, quiet_option

COMPUTATION = (
    "per sample s (C,): z = (s - scaler_mean) / scaler_scale, a non-finite z_c holds its "
    "last finite value (0 before any); the newest L rows of z feed MiniRocket "
    "(aeon layout: n_channels_per_combination, channel_indices, dilations, "
    "n_features_per_dilation, biases; kernels = the 84 combinations of 3 of 9 "
    "positions weighted 2, others -1); x = [features, 1]; score = x . w; "
    "uncertainty = sigma2 * x' P x; an operator answer v in [0, 1] gives the target "
    "y = answer_scale[0] + v * (answer_scale[1] - answer_scale[0]) and the RLS update "
    "of models/rls.py (forgetting lam, bounded P: P = (1 - eta) P + eta p0 I, "
    "eta = kappa (1 - lam) / (kappa - lam))."
)


def export_student(path: Path, out: Path) -> Path:
    """Write a Student's arrays and manifest into ``out``; returns the manifest path.

    Raises
    ------
    OSError, ValueError
        When the Student file cannot be read or is not a valid Student.
    """
    from faultbed.models.student import Student

    s = Student.load(path)
    arrays = {
        "scaler_mean": s.scaler.mean,
        "scaler_scale": s.scaler.scale,
        **{
            k.replace("minirocket.", "minirocket_"): v
            for k, v in s.minirocket.to_arrays().items()
            if k not in ("minirocket.window", "minirocket.n_channels")
        },
        "w": s.head.w,
        "P": s.head.P,
        "answer_scale": s.answer_scale,
    }
    out = ensure_writable_dir(out)
    entries = {}
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)
        (out / f"{name}.npy").write_bytes(buf.getvalue())
        (out / f"{name}.bin").write_bytes(a.tobytes(order="C"))
        entries[name] = {
            "npy": f"{name}.npy",
            "bin": f"{name}.bin",
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "order": "C",
        }
    h = s.head
    manifest = {
        "format": "faultbed.student.export",
        "version": 1,
        "source": str(path),
        "window": s.config.window,
        "channels": list(s.channels),
        "n_features": s.n_features,
        "rls": {
            "lam": h.lam,
            "sigma2": h.sigma2,
            "beta": h.beta,
            "p0": h.p0,
            "kappa": h.kappa,
            "eta": h.eta,
        },
        "config": s.config.to_dict(),
        "arrays": entries,
        "computation": COMPUTATION,
    }
    target = out / "manifest.json"
    target.write_text(json.dumps(manifest, indent=1))
    return target


def export_results(run_dir: Path, out: Path) -> list[Path]:
    """Write a run's ``results.json`` as CSV tables.

    ``methods.csv``: per Teacher and method, the mean and 95 % interval over test
    seeds of VUS-PR and of VUS-PR on the twins, and the mean answered questions;
    ``per_seed.csv``: the same figures seed by seed; ``curves.csv``: the mean
    cumulative VUS-PR of each method, every ``eval_every`` scored steps.
    """
    from faultbed.detector.pipeline.run import results_json

    res = results_json(Path(run_dir) / "results.json")
    out = ensure_writable_dir(out)
    m_path, p_path, c_path = out / "methods.csv", out / "per_seed.csv", out / "curves.csv"
    with open(m_path, "w", newline="") as f:
        wr = csv.writer(f)
        head = ["teacher", "method", "seeds", "vus_pr", "vus_pr_lo", "vus_pr_hi"]
        wr.writerow([*head, "twin_vus_pr", "twin_lo", "twin_hi", "answered", "twin_asked"])
        for kind, r in res["teachers"].items():
            for key, m in r["summary"]["methods"].items():
                v, t = m["vus_pr"], m["twin_vus_pr"]
                wr.writerow(
                    [
                        kind,
                        key,
                        v["n"],
                        v["mean"],
                        v["lo"],
                        v["hi"],
                        t["mean"],
                        t["lo"],
                        t["hi"],
                        m["answered"]["mean"],
                        m["twin_asked"]["mean"],
                    ]
                )
    with open(p_path, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(
            [
                "teacher",
                "seed",
                "method",
                "vus_pr",
                "twin_vus_pr",
                "mission_mean",
                "asked",
                "answered",
                "dropped",
                "twin_asked",
            ]
        )
        for kind, r in res["teachers"].items():
            for seed, ps in zip(r.get("test_seeds", []), r["per_seed"], strict=False):
                for key, m in ps["methods"].items():
                    wr.writerow(
                        [
                            kind,
                            seed,
                            key,
                            m["vus_pr"],
                            m["twin_vus_pr"],
                            m["mission_mean"],
                            m["asked"],
                            m["answered"],
                            m["dropped"],
                            m["twin_asked"],
                        ]
                    )
    with open(c_path, "w", newline="") as f:
        wr = csv.writer(f)
        cols, series = ["scored_steps"], []
        for kind, r in res["teachers"].items():
            for key, m in r["summary"]["methods"].items():
                if "curve_mean" in m:
                    cols.append(f"{kind}.{key}")
                    series.append(m["curve_mean"])
        wr.writerow(cols)
        every = int(res.get("eval_every", 500))
        for i in range(max((len(x) for x in series), default=0)):
            row = [(i + 1) * every]
            row += ["" if i >= len(x) or x[i] is None else x[i] for x in series]
            wr.writerow(row)
    return [m_path, p_path, c_path]


class MissingExtra(click.ClickException):
    """An optional dependency is not installed: one line naming the extra, exit 2."""

    exit_code = 2


def parse_origin(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (degrees, degrees, metres) -> a checked origin tuple.

    Examples
    --------
    >>> parse_origin("43.56, 1.47, 150")
    (43.56, 1.47, 150.0)
    """
    from faultbed.detector.export.geodesy import check_origin

    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--origin: {text!r} is not LAT,LON,ALT (three numbers)") from None
    try:
        return check_origin(values)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from None


def parse_epoch(text: str) -> int:
    """An epoch as Unix seconds or an ISO 8601 instant (UTC unless it says) -> ns.

    Examples
    --------
    >>> parse_epoch("2024-01-01T00:00:00Z") == parse_epoch("1704067200")
    True
    """
    import datetime as dt
    import math

    try:
        seconds = float(text)
    except ValueError:
        try:
            when = dt.datetime.fromisoformat(text.strip())
        except ValueError:
            raise ValueError(
                f"--epoch: {text!r} is neither Unix seconds nor an ISO 8601 time"
            ) from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=dt.UTC)
        seconds = when.timestamp()
    if not math.isfinite(seconds) or not 0 <= seconds <= 4e9:
        raise ValueError(f"--epoch: {text!r} must lie between 1970 and 2096")
    return round(seconds * 1e9)


def _export_many(
    files: tuple[Path, ...],
    out: Path,
    target: Callable[[Path], Path],
    write: Callable[[Path, Path], None],
    *,
    force: bool,
    quiet: bool,
    what: str,
) -> list[Path]:
    """Shared loop of the recording exports: check everything first, then write each."""
    from faultbed.detector.export.files import check_inputs, check_targets

    check_inputs(list(files))
    out = ensure_writable_dir(out)
    targets = [out / target(f).name for f in files]
    check_targets(targets, list(files), force)
    written = []
    for f, tgt in progress(
        zip(files, targets, strict=True), total=len(files), desc=what, quiet=quiet or len(files) < 2
    ):
        write(f, tgt)
        written.append(tgt)
        click.echo(str(tgt))
    echo(f"exported {len(written)} recording(s) -> {out}", quiet=quiet)
    return written


def export_rosbags(
    files: list[Path],
    out: Path,
    *,
    origin: tuple[float, float, float] | None = None,
    epoch_ns: int | None = None,
    force: bool = False,
    quiet: bool = True,
) -> list[Path]:
    """Export recordings as ROS 2 bag folders ``out/<stem>/``; returns their paths."""
    from faultbed.detector.export import rosbag

    try:
        rosbag.load_rosbags()
    except ImportError as exc:
        raise MissingExtra(str(exc)) from None
    from faultbed.detector.export.files import atomic_dir
    from faultbed.scenarios.recording import Recording

    origin = origin if origin is not None else rosbag.DEFAULT_ORIGIN
    epoch_ns = epoch_ns if epoch_ns is not None else rosbag.DEFAULT_EPOCH_NS

    def write(src: Path, tgt: Path) -> None:
        from tqdm.auto import tqdm

        rec = Recording.read(src)
        # One file: a bar over its samples (long missions take minutes); several: the
        # bar over files is enough.
        with (
            tqdm(
                total=rec.n_samples, desc=src.name, disable=quiet or len(files) > 1, leave=False
            ) as bar,
            atomic_dir(tgt) as tmp,
        ):
            rosbag.write_rosbag(
                rec, tmp, origin=origin, epoch_ns=epoch_ns, source=src.name, on_progress=bar.update
            )

    return _export_many(
        tuple(files), out, lambda f: Path(f.stem), write, force=force, quiet=quiet, what="rosbag"
    )


def export_csvs(
    files: list[Path], out: Path, *, force: bool = False, quiet: bool = True
) -> list[Path]:
    """Export recordings as ``out/<stem>.csv`` plus ``out/<stem>.meta.json``."""
    from faultbed.detector.export.files import check_inputs, check_targets
    from faultbed.detector.export.tables import metadata_json, write_csv
    from faultbed.scenarios.recording import Recording

    from faultbed.files import atomic_path

    check_inputs(list(files))
    sidecars = [Path(out) / f"{Path(f).stem}.meta.json" for f in files]
    check_targets(sidecars, list(files), force)

    def write(src: Path, tgt: Path) -> None:
        rec = Recording.read(src)
        # The CSV is written first and renamed last, so a CSV is never there without
        # its sidecar.
        with atomic_path(tgt) as tmp:
            write_csv(rec, tmp)
            with atomic_path(tgt.with_suffix(".meta.json")) as tmp_meta:
                tmp_meta.write_text(metadata_json(rec, src.name), encoding="utf-8")

    return _export_many(
        tuple(files),
        out,
        lambda f: Path(f"{f.stem}.csv"),
        write,
        force=force,
        quiet=quiet,
        what="csv",
    )


def export_tsb_ad(
    files: list[Path], out: Path, *, force: bool = False, quiet: bool = True
) -> list[Path]:
    """Export recordings in TSB-AD's layout as ``out/<stem>_tr_<N>_1st_<M>.csv``."""
    from faultbed.detector.export.files import check_inputs
    from faultbed.detector.export.tables import tsb_ad_name, write_tsb_ad
    from faultbed.scenarios.recording import Recording

    from faultbed.files import atomic_path

    # The name depends on the labels, so each recording is read once up front; only
    # the label vector is kept.
    check_inputs(list(files))
    names = {Path(f): tsb_ad_name(Path(f).stem, Recording.read(f).label) for f in files}

    def write(src: Path, tgt: Path) -> None:
        with atomic_path(tgt) as tmp:
            write_tsb_ad(Recording.read(src), tmp)

    return _export_many(
        tuple(files),
        out,
        lambda f: Path(names[Path(f)]),
        write,
        force=force,
        quiet=quiet,
        what="tsb-ad",
    )


# ---------------------------------------------------------------------- command line
_files_arg = click.argument(
    "files", nargs=-1, required=True, type=click.Path(path_type=Path, dir_okay=False)
)
_out_option = click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory to write into (created).",
)
_force_option = click.option(
    "--force",
    is_flag=True,
    help="Replace outputs that already exist (once the new one is complete).",
)


@click.group(name="export", invoke_without_command=True)
@click.option(
    "--student",
    "student",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Same as 'export student FILE --out DIR'.",
)
@click.option(
    "--results",
    "results",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Same as 'export results RUN_DIR --out DIR'.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="With --student / --results: directory to write into (created).",
)
@quiet_option
@click.pass_context
def command(
    ctx: click.Context, student: Path | None, results: Path | None, out: Path | None, quiet: bool
) -> None:
    """Export recordings (ROS 2 bag, CSV, TSB-AD CSV), a Student's arrays, or results.

    See docs/export.md for the formats, topics, units and conventions.
    """
    if ctx.invoked_subcommand is not None:
        if student is not None or results is not None:
            raise click.UsageError("--student / --results go without a sub-command")
        return
    if (student is None) == (results is None):
        raise click.UsageError(
            "give a sub-command (rosbag, csv, tsb-ad, student, results), or exactly one of "
            "--student FILE or --results RUN_DIR"
        )
    if out is None:
        raise click.UsageError("--out DIR is required")
    if student is not None:
        _student(student, out, quiet)
    else:
        _results(results, out)


def _student(student: Path, out: Path, quiet: bool) -> None:
    if not student.is_file():
        raise OSError(f"{student}: no such Student file")
    path = export_student(student, out)
    echo(f"exported {student} -> {out}", quiet=quiet)
    click.echo(str(path))


def _results(results: Path, out: Path) -> None:
    for p in export_results(results, out):
        click.echo(str(p))


@command.command("student")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@_out_option
@quiet_option
def student_command(file: Path, out: Path, quiet: bool) -> None:
    """A Student FILE's arrays as .npy/.bin files plus manifest.json, for C/C++/Rust."""
    _student(file, out, quiet)


@command.command("results")
@click.argument("run_dir", type=click.Path(path_type=Path, file_okay=False))
@_out_option
@quiet_option
def results_command(run_dir: Path, out: Path, quiet: bool) -> None:
    """A run directory's results.json as methods.csv, per_seed.csv and curves.csv."""
    _results(run_dir, out)


@command.command("rosbag")
@_files_arg
@_out_option
@click.option(
    "--origin",
    default=None,
    metavar="LAT,LON,ALT",
    help="WGS-84 latitude, longitude (degrees) and height (m) of the mission's ENU origin "
    "(default 43.5615,1.4677,150).",
)
@click.option(
    "--epoch",
    default=None,
    metavar="TIME",
    help="The stamp of t = 0: Unix seconds or ISO 8601 (default 2024-01-01T00:00:00Z).",
)
@_force_option
@quiet_option
def rosbag_command(
    files: tuple[Path, ...],
    out: Path,
    origin: str | None,
    epoch: str | None,
    force: bool,
    quiet: bool,
) -> None:
    """Each recording as a ROS 2 bag folder OUT/<name>/ (MCAP, standard messages).

    Opens in Foxglove and PlotJuggler and plays with 'ros2 bag play'. Needs the
    'ros' extra (pip install 'faultbed[ros]').
    """
    export_rosbags(
        list(files),
        out,
        origin=parse_origin(origin) if origin is not None else None,
        epoch_ns=parse_epoch(epoch) if epoch is not None else None,
        force=force,
        quiet=quiet,
    )


@command.command("csv")
@_files_arg
@_out_option
@_force_option
@quiet_option
def csv_command(files: tuple[Path, ...], out: Path, force: bool, quiet: bool) -> None:
    """Each recording as OUT/<name>.csv (t, channels, label, fault; NaN as 'NaN').

    The recording's metadata (units, faults, scenario) goes to OUT/<name>.meta.json.
    """
    export_csvs(list(files), out, force=force, quiet=quiet)


@command.command("tsb-ad")
@_files_arg
@_out_option
@_force_option
@quiet_option
def tsb_ad_command(files: tuple[Path, ...], out: Path, force: bool, quiet: bool) -> None:
    """Each recording in TSB-AD's CSV layout: channels, then Label.

    Written as OUT/<name>_tr_<N>_1st_<M>.csv (N fault-free lead-in samples, M the
    first faulty sample), NaN replaced by the channel's last finite value.
    """
    export_tsb_ad(list(files), out, force=force, quiet=quiet)
