"""Figures of a recording (`faultbed plot FILE`): channel groups over time, each
fault shaded in its own colour.

One panel per channel group and unit (``cmd`` becomes ``cmd.v [m/s]`` and
``cmd.w [rad/s]``), every line labelled with its channel and unit, each fault window
shaded in a colour of its own (overlaps show both, and a fault timeline on top tells
them apart), optionally the fault-free twin in grey under each channel (``--twin``)
and a trajectory map with the fault segments coloured (``--map``).
"""

from __future__ import annotations

import fnmatch
import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from faultbed.files import atomic_path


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


def panels(names: list[str], units: dict[str, str]) -> list[tuple[str, str, list[str]]]:
    """Panels as (title, unit, channels): :func:`channel_groups` split by unit.

    Examples
    --------
    >>> panels(["cmd.v", "cmd.w", "gnss.fix", "gnss.sats"],
    ...        {"cmd.v": "m/s", "cmd.w": "rad/s", "gnss.fix": "1", "gnss.sats": "1"})
    [('cmd.v', 'm/s', ['cmd.v']), ('cmd.w', 'rad/s', ['cmd.w']), ('gnss fix, sats', '1', \
['gnss.fix', 'gnss.sats'])]
    """
    out = []
    for title, members in channel_groups(names).items():
        by_unit: OrderedDict[str, list[str]] = OrderedDict()
        for n in members:
            by_unit.setdefault(units.get(n, ""), []).append(n)
        for unit, chans in by_unit.items():
            name = title if len(by_unit) == 1 or len(chans) > 1 else chans[0]
            out.append((name, unit, chans))
    return out


def fault_name_spans(
    fault: list[str], t: np.ndarray, dt: float, order: list[str] | None = None
) -> OrderedDict[str, list[tuple[float, float]]]:
    """Each fault's active spans, from the per-sample ``fault`` column (names joined by +).

    ``order`` (the metadata's fault windows) fixes the order, so colours follow it.

    Examples
    --------
    >>> dict(fault_name_spans(["", "a", "a+b", "b"], np.arange(4) * 0.5, 0.5))
    {'a': [(0.5, 1.5)], 'b': [(1.0, 2.0)]}
    """
    names = list(order or [])
    sets = [set(f.split("+")) - {""} for f in fault]
    for s in sets:
        names += sorted(n for n in s if n not in names)
    out: OrderedDict[str, list[tuple[float, float]]] = OrderedDict()
    for name in names:
        spans = fault_spans(np.array([name in s for s in sets], np.int8), t, dt)
        if spans:
            out[name] = spans
    return out


# Fault colours: distinct from each other and from the first line colours of a panel.
FAULT_COLOURS = (
    "tab:red",
    "tab:purple",
    "tab:olive",
    "tab:cyan",
    "tab:brown",
    "tab:pink",
    "gold",
    "navy",
    "lime",
    "teal",
)
TWIN_COLOUR = "0.62"


def fault_colours(names: list[str]) -> dict[str, str]:
    """A colour per fault name, in order (cycling after ten faults)."""
    return {n: FAULT_COLOURS[i % len(FAULT_COLOURS)] for i, n in enumerate(names)}


#: Samples larger than this in magnitude are drawn as markers at their panel's edge:
#: matplotlib's tick arithmetic overflows on an axis that spans ~1e308, and a value
#: this far out would squash every other line of its panel flat anyway.
OFF_SCALE = 1e100


def off_scale(rec: Any, names: list[str]) -> list[str]:
    """One line per channel of ``names`` with finite samples beyond :data:`OFF_SCALE`.

    Examples
    --------
    >>> class Rec:
    ...     def channel(self, n):
    ...         return np.array([0.0, 1e308, -1e200, 2.0])
    >>> off_scale(Rec(), ["imu.accel.x"])
    ['imu.accel.x: 2 samples beyond ±1e+100 (largest 1e+308), drawn as markers at the panel edge']
    """
    notes = []
    for n in names:
        y = np.asarray(rec.channel(n), dtype=np.float64)
        big = np.isfinite(y) & (np.abs(y) > OFF_SCALE)
        if big.any():
            k = int(big.sum())
            peak = float(y[big][np.argmax(np.abs(y[big]))])
            notes.append(
                f"{n}: {k} sample{'s' if k > 1 else ''} beyond ±{OFF_SCALE:g} "
                f"(largest {peak:g}), drawn as marker{'s' if k > 1 else ''} at the panel edge"
            )
    return notes


def _plottable(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The values to draw as a line (off-scale ones removed) and the off-scale mask."""
    y = np.asarray(y, dtype=np.float64)
    big = np.isfinite(y) & (np.abs(y) > OFF_SCALE)
    return (np.where(big, np.nan, y) if big.any() else y), big


def _mark_off_scale(ax: Any, t: np.ndarray, ys: list[np.ndarray]) -> None:
    """Off-scale samples as red triangles on the edge their sign points to."""
    marks = [(np.asarray(t)[big], y[big]) for y, big in ys if big.any()]
    if not marks:
        return
    lo, hi = ax.get_ylim()
    for tt, yy in marks:
        for sign, edge, marker in ((1, hi, "^"), (-1, lo, "v")):
            m = np.sign(yy) == sign
            if m.any():
                ax.plot(tt[m], np.full(m.sum(), edge), marker, color="red", ms=6, clip_on=False)
                ax.annotate(
                    f"{yy[m][0]:.3g} (off scale)",
                    (tt[m][0], edge),
                    fontsize=6,
                    color="red",
                    xytext=(4, -8 * sign),
                    textcoords="offset points",
                )
    ax.set_ylim(lo, hi)


def _select(names: list[str], channels: str | None, path: Path) -> list[str]:
    if channels is None:
        return names
    patterns = [p.strip() for p in channels.split(",") if p.strip()]
    if not patterns:
        raise ValueError(
            f"--channels: the pattern list {channels!r} is empty; "
            "give glob patterns such as 'wheel.*.current,imu.*'"
        )
    chosen: list[str] = []
    for pat in patterns:
        hits = fnmatch.filter(names, pat)
        if not hits:
            raise ValueError(f"--channels: {pat!r} matches no channel of {path}")
        chosen += [h for h in hits if h not in chosen]
    return [n for n in names if n in chosen]


def moved_channels(rec: Any, twin: Any) -> dict[str, list[str]]:
    """Per channel, the fault windows of ``rec`` that moved it, by the ground truth's
    rule against its twin (:func:`faultbed.scenarios.truth.ground_truth`: a mean
    deviation of at least one nominal spread over the window); channels no fault moved
    are left out.

    Raises
    ------
    ValueError
        When ``twin`` is not this recording's fault-free twin (the ground truth's
        message).
    """
    from faultbed.scenarios.truth import ground_truth

    out: dict[str, list[str]] = {}
    for w in ground_truth(rec, twin)["windows"]:
        for c in w["affected"]:
            out.setdefault(c, []).append(str(w["name"]))
    return out


def build_figure(
    rec: Any,
    *,
    channels: str | None = None,
    twin: Any = None,
    show_map: bool = False,
    title: str = "",
    source: Path | None = None,
    moved: Mapping[str, Sequence[str]] | None = None,
) -> Any:
    """The matplotlib Figure ``faultbed plot`` draws for a recording.

    Parameters
    ----------
    rec : Recording
        The recording.
    channels : str, optional
        Comma-separated glob patterns of the channels to draw.
    twin : Recording, optional
        Its fault-free twin, drawn in grey under each channel (and on the map).
    show_map : bool
        Add a trajectory map (GNSS east / north) with the fault segments coloured.
    title : str
        The figure title's first part (the file name).
    source : Path, optional
        Named in error messages.
    moved : mapping channel -> fault names, optional
        The channels each fault moved (:func:`moved_channels`): drawn thicker, their
        legend entry naming the faults.

    Raises
    ------
    ValueError
        A pattern matches no channel; the twin lacks a drawn channel or has another
        sample rate; ``show_map`` without GNSS east / north channels.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    where = source if source is not None else Path("recording")
    names = _select(list(rec.channels), channels, where)
    units = {c["name"]: c.get("unit", "") for c in rec.channel_specs()}
    dt = 1.0 / rec.sample_rate_hz
    if twin is not None:
        if twin.sample_rate_hz != rec.sample_rate_hz:
            raise ValueError(
                f"--twin: sample rate {twin.sample_rate_hz:g} Hz differs from "
                f"{rec.sample_rate_hz:g} Hz of {where}"
            )
        missing = [n for n in names if n not in twin.channels]
        if missing:
            raise ValueError(f"--twin: the twin has no channel {missing[0]!r}")
    if show_map and not {"gnss.east", "gnss.north"} <= set(rec.channels):
        raise ValueError(f"--map: {where} has no gnss.east / gnss.north channels")

    order = [str(f.get("name")) for f in rec.fault_windows if isinstance(f, dict)]
    spans = fault_name_spans(list(rec.fault), rec.t, dt, order)
    colours = fault_colours(list(spans))
    kinds = {
        str(f.get("name")): f.get("kind", "?") for f in rec.fault_windows if isinstance(f, dict)
    }
    plist = panels(names, units)
    ncols = 2 if len(plist) > 8 else 1
    nrows = math.ceil(len(plist) / ncols)
    top = (1 if spans else 0) + (1 if show_map else 0)
    ratios = ([0.35 + 0.22 * len(spans)] if spans else []) + ([3.5] if show_map else [])
    ratios += [1.0] * nrows
    height = 0.9 + 1.3 * nrows + (0.25 + 0.3 * len(spans) if spans else 0)
    height += 4.6 if show_map else 0
    fig = plt.figure(figsize=(7.0 * ncols if ncols > 1 else 11.0, height))
    grid = fig.add_gridspec(top + nrows, ncols, height_ratios=ratios)

    # One fault timeline atop each column, on the panels' time axis: overlapping
    # windows sit on separate rows, so they are told apart even where shades mix.
    timelines = []
    for col in range(ncols if spans else 0):
        tl = fig.add_subplot(grid[0, col], sharex=timelines[0] if timelines else None)
        tl.set_label("faults")
        for i, (name, ss) in enumerate(spans.items()):
            tl.broken_barh(
                [(a, b - a) for a, b in ss], (i - 0.4, 0.8), color=colours[name], label=name
            )
        tl.set_yticks(range(len(spans)), list(spans), fontsize=7)
        tl.set_ylim(len(spans) - 0.5, -0.5)
        tl.set_xlim(float(rec.t[0]) if rec.n_samples else 0.0, _t_end(rec, dt))
        tl.tick_params(labelsize=7, labelbottom=False)
        tl.set_ylabel("faults", fontsize=8)
        timelines.append(tl)

    if show_map:
        ax = fig.add_subplot(grid[1 if spans else 0, :])
        ax.set_label("map")
        _draw_map(ax, rec, twin, spans, colours)

    axes = []
    share = None
    for i, (name, unit, members) in enumerate(plist):
        row, col = top + i % nrows, i // nrows
        ax = fig.add_subplot(grid[row, col], sharex=share or (timelines[0] if timelines else None))
        share = share or ax
        ax.set_label(f"panel:{name}")
        marks, twin_marks = [], []
        for n in members:
            if twin is not None:
                y, big = _plottable(twin.channel(n))
                twin_marks.append((np.asarray(twin.channel(n), dtype=np.float64), big))
                ax.plot(twin.t, y, lw=0.9, color=TWIN_COLOUR, zorder=1)
        for n in members:
            u = units.get(n, "")
            y, big = _plottable(rec.channel(n))
            marks.append((np.asarray(rec.channel(n), dtype=np.float64), big))
            label = f"{n} [{u}]" if u else n
            by = list((moved or {}).get(n, ()))
            if by:
                label += f", moved by {', '.join(by)}"
            ax.plot(rec.t, y, lw=1.4 if by else 0.7, label=label, zorder=2)
        _mark_off_scale(ax, rec.t, marks)
        if twin is not None:
            _mark_off_scale(ax, twin.t, twin_marks)
        for fname, ss in spans.items():
            for a, b in ss:
                ax.axvspan(a, b, color=colours[fname], alpha=0.16, lw=0, zorder=0)
        ax.set_ylabel(f"{name}\n[{unit}]" if unit else name, fontsize=8)
        ax.tick_params(labelsize=7)
        handles, labels = ax.get_legend_handles_labels()
        if twin is not None:
            handles.append(plt.Line2D([], [], color=TWIN_COLOUR, lw=0.9))
            labels.append("fault-free twin")
        ax.legend(
            handles, labels, fontsize=6, loc="upper right", ncol=min(len(labels), 3), framealpha=0.7
        )
        if i % nrows == nrows - 1 or i == len(plist) - 1:
            ax.set_xlabel("time [s]", fontsize=8)
        else:
            ax.tick_params(labelbottom=False)
        axes.append(ax)

    seed = rec.meta.get("seed", "?")
    fault_text = ", ".join(spans) or "none"
    fig.suptitle(f"{title}  (seed {seed}; faults: {fault_text})", fontsize=9)
    if spans:
        fig.legend(
            [Patch(color=colours[n], alpha=0.5) for n in spans],
            [f"{n} ({kinds.get(n, '?')})" for n in spans],
            loc="upper right",
            fontsize=7,
            ncol=min(len(spans), 4),
            title="fault windows",
            title_fontsize=7,
        )
    fig.tight_layout(rect=(0, 0, 1, 0.985 - (0.03 if spans else 0)))
    return fig


def _t_end(rec: Any, dt: float) -> float:
    return float(rec.t[-1]) + dt if rec.n_samples else 1.0


def _draw_map(ax: Any, rec: Any, twin: Any, spans: dict, colours: dict[str, str]) -> None:
    """East / north track; each fault's samples over it, the first fault widest."""
    e, n = rec.channel("gnss.east"), rec.channel("gnss.north")
    if twin is not None and {"gnss.east", "gnss.north"} <= set(twin.channels):
        ax.plot(
            twin.channel("gnss.east"),
            twin.channel("gnss.north"),
            color=TWIN_COLOUR,
            lw=1.0,
            label="fault-free twin",
        )
    ax.plot(e, n, color="0.15", lw=0.9, label="track")
    dt = 1.0 / rec.sample_rate_hz
    k = len(spans)
    for i, (name, ss) in enumerate(spans.items()):
        # Widest first, so an overlap shows every fault's colour as nested strokes.
        lw = 2.0 + 2.0 * (k - i)
        first = True
        for a, b in ss:
            m = (rec.t >= a - dt / 2) & (rec.t < b - dt / 2)
            ax.plot(
                e[m],
                n[m],
                color=colours[name],
                lw=lw,
                solid_capstyle="butt",
                label=name if first else None,
                zorder=2 + i,
            )
            first = False
    ok = np.flatnonzero(np.isfinite(e) & np.isfinite(n))
    if ok.size:
        ax.plot(e[ok[0]], n[ok[0]], "o", color="tab:green", ms=5, label="start", zorder=9)
        ax.plot(e[ok[-1]], n[ok[-1]], "s", color="0.15", ms=5, label="end", zorder=9)
    ax.set_xlabel("east [m]", fontsize=8)
    ax.set_ylabel("north [m]", fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, loc="best")
    ax.set_title("trajectory (GNSS)", fontsize=8)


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


def plot_recording(
    path: Path,
    out: Path | None = None,
    channels: str | None = None,
    *,
    twin: Path | None = None,
    show_map: bool = False,
    dpi: int = 100,
    notes: list[str] | None = None,
) -> Path:
    """Draw the recording at ``path`` into a figure file (PNG, PDF or SVG by the suffix of
    ``out``); returns its path.

    ``channels`` is a comma-separated list of glob patterns (``wheel.*.current,imu.*``);
    ``twin`` a fault-free twin recording drawn in grey, the channels each fault moved
    (:func:`moved_channels`) drawn thicker and named so in the legend (a ``notes``
    line when the twin is not this recording's); ``show_map`` adds a trajectory
    map; ``dpi`` the resolution. Samples beyond :data:`OFF_SCALE` are drawn as
    markers at their panel's edge, and ``notes`` (when given) receives one line per
    such channel (:func:`off_scale`). Raises ValueError naming the pattern when it
    matches no channel or the list is empty, OSError / ValueError naming a missing or
    foreign file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from faultbed.scenarios.recording import Recording

    if not 20 <= dpi <= 600:
        raise ValueError(f"--dpi: {dpi} is outside 20..600")
    rec = Recording.read(path)
    twin_rec = Recording.read(twin) if twin is not None else None
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    fmt = figure_format(out)
    if not out.parent.is_dir():
        raise OSError(f"{out}: folder {out.parent} does not exist")
    moved = None
    if twin_rec is not None and rec.fault_windows:
        try:
            moved = moved_channels(rec, twin_rec)
        except ValueError as exc:
            if notes is not None:
                notes.append(f"{exc}: the channels the faults moved are not marked")
    fig = build_figure(
        rec,
        channels=channels,
        twin=twin_rec,
        show_map=show_map,
        title=Path(path).name,
        source=Path(path),
        moved=moved,
    )
    if notes is not None:
        drawn = _select(list(rec.channels), channels, Path(path))
        notes += off_scale(rec, drawn)
        if twin_rec is not None:
            notes += [f"twin {n}" for n in off_scale(twin_rec, drawn)]
    try:
        with atomic_path(out, what="the figure") as tmp:
            # The format comes from --out's suffix, not from the temporary name's.
            fig.savefig(tmp, dpi=dpi, format=fmt)
    finally:
        plt.close(fig)
    return out


class QuestionFigures:
    """The figures of ``faultbed online --explain-dir``, one per question: its top
    channels over the last seconds, each against its nominal band (``band``: per-channel
    low and high, the Student's training mean plus and minus three standard
    deviations), the share of the score it drives in its panel's title, and the
    Student's window (the last ``window`` samples, what the score reads) shaded. One
    figure is drawn over and over: ~0.14 s a question (a new figure each time: 0.2 s)."""

    def __init__(
        self,
        channels: Sequence[str],
        band: tuple[np.ndarray, np.ndarray],
        rate_hz: float,
        window: int,
    ):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self._plt = plt
        self.channels = list(channels)
        self.lo, self.hi = band
        self.rate_hz = float(rate_hz)
        self.window = int(window)
        self._figs: dict[int, Any] = {}

    def write(
        self, path: Path, recent: np.ndarray, top: Sequence[tuple[str, float]], title: str
    ) -> Path:
        """One question's figure (``recent``: (n, C) raw samples ending at the asked
        step), written atomically; returns ``path``."""
        n_p = len(top)
        if n_p not in self._figs:
            fig, axes = self._plt.subplots(n_p, 1, figsize=(6.0, 1.5 * n_p + 0.8), sharex=True)
            fig.subplots_adjust(left=0.12, right=0.97, top=0.86, bottom=0.1, hspace=0.45)
            self._figs[n_p] = (fig, np.atleast_1d(axes))
        fig, axes = self._figs[n_p]
        n = recent.shape[0]
        t = (np.arange(n) - (n - 1)) / self.rate_hz  # seconds before the question
        for ax, (name, share) in zip(axes, top, strict=True):
            ax.clear()
            c = self.channels.index(name)
            ax.axhspan(self.lo[c], self.hi[c], color="0.88", label="training mean ± 3 sd")
            w0 = -(self.window - 1) / self.rate_hz
            ax.axvspan(w0, 0.0, color="C0", alpha=0.08, label="the Student's window")
            ax.plot(t, recent[:, c], color="C3", lw=1.2)
            ax.set_title(f"{name}: {share:.0%} of the score", fontsize=9, loc="left")
            ax.tick_params(labelsize=8)
        axes[0].legend(fontsize=7, loc="upper left")
        axes[-1].set_xlabel("seconds before the question", fontsize=8)
        fig.suptitle(title, fontsize=9)
        with atomic_path(path, what="the question figure") as tmp:
            fig.savefig(tmp, format="png", dpi=90)
        return path

    def close(self) -> None:
        """Free the figures."""
        for fig, _ in self._figs.values():
            self._plt.close(fig)
        self._figs.clear()
