"""``faultbed plot FILE``: channel groups over time with fault windows shaded."""

from __future__ import annotations

import fnmatch
import os
from collections import OrderedDict
from pathlib import Path

import click
import numpy as np

from detector.cli.common import echo, quiet_option


def channel_groups(names: list[str]) -> OrderedDict[str, list[str]]:
    """Group channels for subplots: ``wheel.*.<quantity>`` by quantity, else by prefix.

    Examples
    --------
    >>> g = channel_groups(["wheel.fl.speed", "wheel.fr.speed", "imu.accel.x", "cmd.v"])
    >>> list(g), g["wheel speed"]
    (['wheel speed', 'imu accel', 'cmd'], ['wheel.fl.speed', 'wheel.fr.speed'])
    """
    groups: OrderedDict[str, list[str]] = OrderedDict()
    for n in names:
        parts = n.split(".")
        if parts[0] == "wheel" and len(parts) == 3:
            key = f"wheel {parts[2]}"
        elif len(parts) == 3:
            key = f"{parts[0]} {parts[1]}"
        elif parts[0] == "gnss" and parts[-1] in ("east", "north", "up"):
            key = "gnss position"
        elif parts[0] == "gnss" and parts[-1] in ("fix", "sats"):
            key = "gnss fix, sats"
        elif parts[0] in ("battery", "gnss"):
            key = f"{parts[0]} {parts[-1]}"
        else:
            key = parts[0]
        groups.setdefault(key, []).append(n)
    return groups


def fault_spans(label: np.ndarray, t: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """Contiguous runs of ``label == 1`` as (start, end) times.

    Examples
    --------
    >>> fault_spans(np.array([0, 1, 1, 0, 1]), np.arange(5) * 0.02, 0.02)
    [(0.02, 0.06), (0.08, 0.1)]
    """
    spans = []
    x = np.concatenate([[0], (np.asarray(label) > 0).astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(x))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        spans.append((round(float(t[a]), 9), round(float(t[b - 1]) + dt, 9)))
    return spans


#: Figure formats ``plot`` writes, by the suffix of ``--out``.
FORMATS = ("png", "pdf", "svg")


def figure_format(out: Path) -> str:
    """The figure format named by ``out``'s suffix.

    Examples
    --------
    >>> figure_format(Path("fig.PDF"))
    'pdf'

    Raises
    ------
    ValueError
        For a suffix other than .png, .pdf or .svg (naming the file).
    """
    fmt = Path(out).suffix.lower().removeprefix(".")
    if fmt not in FORMATS:
        raise ValueError(
            f"{out}: unknown figure format {Path(out).suffix or '(no suffix)'!r}; "
            f"use {', '.join('.' + f for f in FORMATS)}"
        )
    return fmt


def plot_recording(path: Path, out: Path | None = None, channels: str | None = None) -> Path:
    """Draw the recording at ``path`` into a PNG; returns the PNG's path.

    ``channels`` is a comma-separated list of glob patterns (``wheel.*.current,imu.*``).
    Raises ValueError naming the pattern when it matches no channel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scenarios.recording import Recording

    rec = Recording.read(path)
    names = list(rec.channels)
    if channels:
        chosen: list[str] = []
        for pat in (p.strip() for p in channels.split(",") if p.strip()):
            hits = fnmatch.filter(names, pat)
            if not hits:
                raise ValueError(f"--channels: {pat!r} matches no channel of {path}")
            chosen += [h for h in hits if h not in chosen]
        names = [n for n in rec.channels if n in chosen]
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    fmt = figure_format(out)
    if not out.parent.is_dir():
        raise OSError(f"{out}: folder {out.parent} does not exist")
    groups = channel_groups(names)
    units = {c["name"]: c.get("unit", "") for c in rec.channel_specs()}
    spans = fault_spans(rec.label, rec.t, 1.0 / rec.sample_rate_hz)
    fig, axes = plt.subplots(
        len(groups), 1, sharex=True, squeeze=False, figsize=(11, 1.6 + 1.5 * len(groups))
    )
    for ax, (title, members) in zip(axes[:, 0], groups.items(), strict=True):
        for n in members:
            ax.plot(rec.t, rec.channel(n), lw=0.7, label=n)
        for a, b in spans:
            ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0)
        unit = units.get(members[0], "")
        ax.set_ylabel(f"{title}\n[{unit}]" if unit else title, fontsize=8)
        ax.tick_params(labelsize=7)
        if len(members) > 1:
            ax.legend(fontsize=6, loc="upper right", ncol=min(len(members), 5))
    axes[-1, 0].set_xlabel("time [s]")
    seed = rec.meta.get("seed", "?")
    faults = ", ".join(f.get("name", "?") for f in rec.fault_windows) or "none"
    fig.suptitle(
        f"{Path(path).name}  (seed {seed}; faults: {faults}; shaded = fault active)", fontsize=9
    )
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        # The format comes from --out's suffix, not from the temporary name's.
        fig.savefig(tmp, dpi=90, format=fmt)
        tmp.replace(out)
    except BaseException as exc:  # Ctrl-C and SIGTERM too: no temp file left
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OSError(f"{out}: cannot write ({exc.strerror or exc})") from None
        raise
    finally:
        plt.close(fig)
    return out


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
@quiet_option
def command(file: Path, out: Path | None, channels: str | None, quiet: bool) -> None:
    """Plot FILE's channel groups over time, fault windows shaded; write a PNG."""
    written = plot_recording(file, out, channels)
    echo(f"wrote {written}", quiet=quiet)
    click.echo(str(written))
