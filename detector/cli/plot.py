"""``faultbed plot``: parse the options, draw the figure
(:func:`faultbed.detector.plotting.plot_recording`), print its path."""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo
from faultbed.detector.plotting import plot_recording


@click.command("plot")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--out",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Figure to write, .png, .pdf or .svg by its suffix (default: FILE with .png).",
)
@click.option(
    "--channels",
    default=None,
    metavar="GLOB[,GLOB...]",
    help="Only channels matching these glob patterns, e.g. 'wheel.*.current,imu.*'.",
)
@click.option(
    "--twin",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="The fault-free twin recording, drawn in grey under each channel.",
)
@click.option(
    "--map", "show_map", is_flag=True, help="Add a trajectory map with fault segments coloured."
)
@click.option(
    "--dpi", type=int, default=100, show_default=True, help="Resolution of the image (20..600)."
)
@quiet_option
def command(
    file: Path,
    out: Path | None,
    channels: str | None,
    twin: Path | None,
    show_map: bool,
    dpi: int,
    quiet: bool,
) -> None:
    """Plot FILE's channel groups over time, each fault shaded in its colour; write a figure.

    Each line is labelled with its channel and unit; panels hold one unit each.
    """
    notes: list[str] = []
    written = plot_recording(
        file, out, channels, twin=twin, show_map=show_map, dpi=dpi, notes=notes
    )
    for note in notes:
        click.echo(f"faultbed plot: {note}", err=True)
    echo(f"wrote {written}", quiet=quiet)
    click.echo(str(written))
