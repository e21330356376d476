"""``faultbed plot``: what the figure holds (panels, units, legends, fault colours, twin, map)."""

from __future__ import annotations

import struct

import matplotlib
import numpy as np
import pytest
from faultbed.detector.plotting import TWIN_COLOUR, build_figure, fault_colours, panels
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.recording import Recording
from matplotlib.colors import to_rgb

from tests.cli_helpers import DrainWindow, run_cli

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 6 s mission with overlapping faults drain-a [2, 4) and drain-b [3, 5), and its twin."""
    d = tmp_path_factory.mktemp("plot")
    faults = [DrainWindow("drain-a", 2.0, 4.0), DrainWindow("drain-b", 3.0, 5.0)]
    rec = simulate(MissionSpec(duration_s=6.0), 7, faults=faults, scenario={"name": "p"})
    twin = simulate(MissionSpec(duration_s=6.0), 7, scenario={"name": "p"})
    return rec.write(d / "m.parquet"), twin.write(d / "twin.parquet")


@pytest.fixture(scope="module")
def recs(files):
    return Recording.read(files[0]), Recording.read(files[1])


def by_label(fig, prefix):
    return [ax for ax in fig.axes if ax.get_label().startswith(prefix)]


def test_panels_hold_one_unit_and_every_line_names_its_unit(recs):
    import matplotlib.pyplot as plt

    rec, _ = recs
    units = {c["name"]: c["unit"] for c in rec.channel_specs()}
    fig = build_figure(rec)
    try:
        axes = by_label(fig, "panel:")
        assert len(axes) == len(panels(list(rec.channels), units))
        seen = []
        for ax in axes:
            unit = ax.get_ylabel().rsplit("[", 1)[1].rstrip("]")
            texts = [t.get_text() for t in ax.get_legend().get_texts()]
            assert texts, ax.get_label()  # single-channel panels have a legend too
            for text in texts:
                name, u = text.split(" [")
                assert u.rstrip("]") == units[name] == unit
                seen.append(name)
        assert sorted(seen) == sorted(rec.channels)  # every channel drawn, once
        ylabels = {ax.get_label(): ax.get_ylabel() for ax in axes}
        assert ylabels["panel:cmd.v"] == "cmd.v\n[m/s]"
        assert ylabels["panel:cmd.w"] == "cmd.w\n[rad/s]"
        (battery,) = by_label(fig, "panel:battery voltage")
        legend = [t.get_text() for t in battery.get_legend().texts]
        assert legend == ["battery.voltage [V]"]
        # 23 panels in two columns: a figure that fits a screen at the default dpi.
        w, h = fig.get_size_inches()
        assert len(axes) > 20 and w == 14.0 and h < 20.0
    finally:
        plt.close(fig)


def test_each_fault_has_its_own_colour_timeline_row_and_legend(recs):
    import matplotlib.pyplot as plt

    rec, _ = recs
    colours = fault_colours(["drain-a", "drain-b"])
    assert colours["drain-a"] != colours["drain-b"]
    fig = build_figure(rec, channels="battery.*")
    try:
        for ax in by_label(fig, "panel:"):
            shades = {}
            for p in ax.patches:
                rgb = tuple(round(c, 6) for c in p.get_facecolor()[:3])
                span = (round(p.get_x(), 9), round(p.get_x() + p.get_width(), 9))
                shades.setdefault(rgb, []).append(span)
            assert shades == {
                tuple(round(c, 6) for c in to_rgb(colours["drain-a"])): [(2.0, 4.0)],
                tuple(round(c, 6) for c in to_rgb(colours["drain-b"])): [(3.0, 5.0)],
            }
        (timeline,) = by_label(fig, "faults")
        assert [t.get_text() for t in timeline.get_yticklabels()] == ["drain-a", "drain-b"]
        bars = timeline.collections
        assert [to_rgb(b.get_facecolor()[0]) for b in bars] == [
            to_rgb(colours["drain-a"]),
            to_rgb(colours["drain-b"]),
        ]
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == [
            "drain-a (power_drain)",
            "drain-b (power_drain)",
        ]
    finally:
        plt.close(fig)


def test_twin_is_drawn_in_grey_under_each_channel(recs):
    import matplotlib.pyplot as plt

    rec, twin = recs
    fig = build_figure(rec, channels="wheel.*.current,cmd.v", twin=twin)
    try:
        axes = by_label(fig, "panel:")
        assert [ax.get_label() for ax in axes] == ["panel:wheel current", "panel:cmd"]
        for ax in axes:
            grey = [ln for ln in ax.lines if to_rgb(ln.get_color()) == to_rgb(TWIN_COLOUR)]
            names = [t.get_text().split(" [")[0] for t in ax.get_legend().texts][:-1]
            assert len(grey) == len(names)
            for ln, name in zip(grey, names, strict=True):
                assert np.array_equal(ln.get_ydata(), twin.channel(name))
                assert ln.get_zorder() < min(x.get_zorder() for x in ax.lines if x not in grey)
            assert ax.get_legend().texts[-1].get_text() == "fault-free twin"
    finally:
        plt.close(fig)


def test_the_channels_each_fault_moved_are_drawn_thicker_and_named(recs):
    import matplotlib.pyplot as plt
    from faultbed.detector.plotting import moved_channels
    from faultbed.scenarios.truth import ground_truth

    rec, twin = recs
    moved = moved_channels(rec, twin)
    truth = ground_truth(rec, twin)["windows"]
    # the ground truth's affected lists, turned per channel
    for w in truth:
        for c in w["affected"]:
            assert w["name"] in moved[c]
    assert moved["battery.current"] == ["drain-a", "drain-b"]
    assert "cmd.v" not in moved  # the planner's command does not see the battery
    fig = build_figure(rec, channels="battery.current,cmd.v", twin=twin, moved=moved)
    try:
        lines = {
            ln.get_label(): ln
            for ax in by_label(fig, "panel:")
            for ln in ax.lines
            if ln.get_label()
        }
        hit = lines["battery.current [A], moved by drain-a, drain-b"]
        plain = lines["cmd.v [m/s]"]
        assert hit.get_linewidth() > plain.get_linewidth()
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="not the same mission"):
        moved_channels(rec, simulate(MissionSpec(duration_s=6.0), 8, scenario={"name": "p"}))


def test_map_shows_the_track_with_fault_segments_coloured(recs):
    import matplotlib.pyplot as plt

    rec, twin = recs
    fig = build_figure(rec, channels="cmd.*", show_map=True, twin=twin)
    try:
        (ax,) = by_label(fig, "map")
        assert ax.get_xlabel() == "east [m]" and ax.get_ylabel() == "north [m]"
        lines = {ln.get_label(): ln for ln in ax.lines}
        assert {"track", "fault-free twin", "drain-a", "drain-b", "start", "end"} <= set(lines)
        colours = fault_colours(["drain-a", "drain-b"])
        e = rec.channel("gnss.east")
        for name, (a, b) in (("drain-a", (100, 200)), ("drain-b", (150, 250))):
            ln = lines[name]
            assert to_rgb(ln.get_color()) == to_rgb(colours[name])
            assert np.array_equal(ln.get_xdata(), e[a:b], equal_nan=True)
        # the first fault's stroke is wider, so the overlap shows both colours
        assert lines["drain-a"].get_linewidth() > lines["drain-b"].get_linewidth()
        assert np.array_equal(
            lines["fault-free twin"].get_xdata(), twin.channel("gnss.east"), equal_nan=True
        )
    finally:
        plt.close(fig)


@pytest.mark.exact
def test_cli_twin_map_dpi_and_their_errors(files, tmp_path, capsys):
    path, twin = files
    png = tmp_path / "f.png"
    code, out, _ = run_cli(
        capsys, "plot", "-q", str(path), "--twin", str(twin), "--map", "--dpi", "40",
        "--channels", "cmd.*", "--out", str(png),
    )  # fmt: skip
    assert code == 0 and out.strip() == str(png)
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    width = struct.unpack(">I", head[16:20])[0]
    assert width == 11 * 40  # one column of panels: 11 in wide
    code, _, _ = run_cli(capsys, "plot", "-q", str(path), "--channels", "cmd.*", "--out", str(png))
    assert struct.unpack(">I", png.read_bytes()[16:20])[0] == 11 * 100  # default dpi

    few = Recording.read(path)
    only_cmd = Recording(
        few.t, few.data[:, :2], few.channels[:2], few.label, few.fault, {"seed": 1}
    ).write(tmp_path / "few.parquet")
    for args, needle in (
        (["--twin", str(only_cmd)], "twin has no channel"),
        (["--twin", str(tmp_path / "absent.parquet")], "absent.parquet"),
        (["--dpi", "5"], "--dpi"),
    ):
        code, _, err = run_cli(capsys, "plot", str(path), "--out", str(png), *args)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    code, _, err = run_cli(capsys, "plot", str(only_cmd), "--map", "--out", str(png))
    assert code == 2 and "--map" in err and "few.parquet" in err
    # a recording of another seed as the twin: drawn, its marks refused in one line
    other = simulate(MissionSpec(duration_s=6.0), 8, scenario={"name": "p"})
    other_path = other.write(tmp_path / "other.parquet")
    code, _, err = run_cli(
        capsys, "plot", "-q", str(path), "--twin", str(other_path), "--out", str(png)
    )
    assert code == 0 and "not the same mission" in err and "not marked" in err
    assert len(err.strip().splitlines()) == 1, err


def test_a_nominal_mission_has_no_fault_timeline_or_shading(recs):
    import matplotlib.pyplot as plt

    _, twin = recs
    fig = build_figure(twin, channels="cmd.*")
    try:
        assert by_label(fig, "faults") == [] and fig.legends == []
        assert all(not ax.patches for ax in by_label(fig, "panel:"))
        assert "faults: none" in fig._suptitle.get_text()
    finally:
        plt.close(fig)
