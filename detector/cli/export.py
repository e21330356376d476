"""``faultbed export``: recordings for other tools, a Student's arrays, a run's results.

Recordings (``docs/export.md`` has the formats, topics, fields, units and conventions):

- ``rosbag REC... --out DIR``: one ROS 2 bag folder per recording (MCAP storage, CDR,
  standard messages), for Foxglove, PlotJuggler and ``ros2 bag play``;
- ``csv REC... --out DIR``: the recording's columns as CSV, metadata in a JSON sidecar;
- ``tsb-ad REC... --out DIR``: TSB-AD's CSV layout (channels, then ``Label``);
- ``format NAME|MODULE:CLASS REC... --out DIR``: any registered export format, or a
  class of one's own (:mod:`faultbed.detector.export.formats`).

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

The jobs themselves are :mod:`faultbed.detector.export.jobs`; this module parses the
options and prints the files written.

``results RUN_DIR --out DIR`` (also ``--results RUN_DIR --out DIR``) writes the run's
tables as CSV: ``methods.csv`` (one row per Teacher and method) and ``curves.csv``
(cumulative VUS-PR per method and its twin, every evaluation step).
"""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo
from faultbed.detector.export.jobs import (
    export_csvs,
    export_results,
    export_rosbags,
    export_student,
    export_tsb_ad,
)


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
    """Export recordings (ROS 2 bag, CSV, TSB-AD, a format of your own), Student arrays, results.

    See docs/export.md for the formats, topics, units and conventions.
    """
    if ctx.invoked_subcommand is not None:
        if student is not None or results is not None:
            raise click.UsageError("--student / --results go without a sub-command")
        return
    if (student is None) == (results is None):
        raise click.UsageError(
            "give a sub-command (rosbag, csv, tsb-ad, format, student, results), or exactly "
            "one of --student FILE or --results RUN_DIR"
        )
    if out is None:
        raise click.UsageError("--out DIR is required")
    if student is not None:
        _student(student, out, quiet)
    else:
        _results(results, out)


def _print(path: Path) -> None:
    click.echo(str(path))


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
        on_written=_print,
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
    export_csvs(list(files), out, force=force, quiet=quiet, on_written=_print)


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
    export_tsb_ad(list(files), out, force=force, quiet=quiet, on_written=_print)


@command.command("format")
@click.argument("name", metavar="NAME|MODULE:CLASS")
@_files_arg
@_out_option
@_force_option
@quiet_option
def format_command(name: str, files: tuple[Path, ...], out: Path, force: bool, quiet: bool) -> None:
    """Each recording in the export format registered as NAME, or in a class of your
    own ('my_pkg.formats:Lines', a RecordingFormat with a suffix and write_one).

    Built in: rosbag, csv, tsb_ad (as the sub-commands, at their default options);
    installed packages add formats through the entry point group
    faultbed.export_formats. See docs/export.md, "A format of your own".
    """
    from faultbed.detector.export.formats import export_format

    fmt = export_format(name)
    fmt.export(list(files), out, force=force, quiet=quiet, on_written=_print)
